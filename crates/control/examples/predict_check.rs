//! `cargo run --release -p membrane-control --example predict_check -- [TOOL] [MODELS] [SEEDS]`:
//! what the object-pose dynamics model predicts one pivoting action does to the in-hand angle,
//! against what the simulator does, over a grid of actions from the start of an episode.
//!
//! For each seed the episode starts as the evaluation's does (feed angle 0.3 rad, goal 2 rad);
//! each action of the grid is then executed from that same start (the world rebuilt from the
//! seed), and the simulator's true change of the in-hand angle is printed beside the model's.

use membrane_control::sim_rig::build_rig;
use membrane_control::tools::resolve_tools;
use membrane_control::{Method, Models, TaskName};
use membrane_core::GripperAction;
use membrane_core::math::{planar_from_pose, pose_to_vector6};
use membrane_dynamics::ToolCloud;
use membrane_observation::{ObservationModel, ObservationSettings};
use membrane_scene::GripperModel;
use membrane_tasks::pivoting::PivotingTask;
use membrane_tasks::task::Task;

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// A catalogue tool name or a tool URDF file of a pivoting tool.
    #[arg(default_value = "brush")]
    tool: String,
    /// The models directory (its `pivoting/object-pose.safetensors`).
    #[arg(default_value = "assets/models")]
    models: std::path::PathBuf,
    /// Seeds 0..SEEDS.
    #[arg(default_value_t = 3)]
    seeds: u64,
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}

fn run() -> anyhow::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let tool_name = args.tool.as_str();
    let models_dir = args.models.as_path();
    let seeds = args.seeds;
    let gripper = GripperModel::load_default()?;
    let settings = ObservationSettings::load_default()?;
    let task = PivotingTask::load_default()?;
    let tool = resolve_tools(tool_name, membrane_scene::ToolKind::Pivot)?.remove(0);
    let observer = ObservationModel::with_nominal_rest(
        &tool,
        gripper.clone(),
        settings.config_for(&tool.name),
    )?;
    let models = Models::load(models_dir, TaskName::Pivoting, &[Method::ObjectPose])?;
    let mut model = models
        .dynamics(Method::ObjectPose)?
        .ok_or_else(|| anyhow::anyhow!("no object-pose model"))?;
    model.set_tool(&ToolCloud {
        name: tool.name.clone(),
        points_tool: tool
            .points_tool
            .iter()
            .map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect(),
    })?;
    let widths_mm = [8.0, 15.0, 22.0, 30.0];
    let dzs_mm = [-10.0, -5.0, 0.0];
    let dphis_deg = [-25.0, -10.0, 10.0, 25.0];
    membrane_output::outln!(
        "tool {}; dtheta = change of the in-hand angle, deg",
        tool.name
    );
    membrane_output::outln!("seed  width  dz  dphi   true   model");
    let (mut err_model, mut err_still) = (Vec::new(), Vec::new());
    let (mut sum_mt, mut sum_tt) = (0.0, 0.0);
    let mut dropped = 0usize;
    for seed in 0..seeds {
        let start = |action: Option<GripperAction>| -> anyhow::Result<(Vec<f32>, f64, f64)> {
            let (mut rig, _l, oracle) =
                build_rig(task.surface(), task.action_bounds(), &gripper, seed)?;
            let (_, observed, est) =
                task.start_with(&mut rig, &tool, &observer, 0.3, 2.0, None, seed)?;
            let theta0 = oracle
                .ground_truth()?
                .in_hand
                .map_or(f64::NAN, |q| q.theta_rad);
            let q = planar_from_pose(&est.x_grasp_tool);
            let mut row = vec![q.y_m as f32, q.z_m as f32, q.theta_rad as f32];
            row.extend(observed.state.wrench.to_vector6().iter().map(|v| *v as f32));
            row.extend(
                pose_to_vector6(&observed.state.x_world_grasp)
                    .iter()
                    .map(|v| *v as f32),
            );
            let mut theta1 = f64::NAN;
            if let Some(a) = action {
                rig.execute(a)?;
                theta1 = oracle
                    .ground_truth()?
                    .in_hand
                    .map_or(f64::NAN, |q| q.theta_rad);
            }
            Ok((row, theta0, theta1))
        };
        let (row, _, _) = start(None)?;
        for &w in &widths_mm {
            for &dz in &dzs_mm {
                for &dphi in &dphis_deg {
                    let a = GripperAction::new(w * 1e-3, 0.0, dz * 1e-3, f64::to_radians(dphi));
                    let (_, theta0, theta1) = start(Some(a))?;
                    let action = a.to_array().map(|v| v as f32);
                    let mut next = vec![0.0f32; row.len()];
                    model.predict(&row, &action, &mut next)?;
                    let d_true = (theta1 - theta0).to_degrees();
                    let d_model = f64::from(next[2] - row[2]).to_degrees();
                    membrane_output::outln!(
                        "{seed:4} {w:6.0} {dz:4.0} {dphi:5.0} {d_true:7.1} {d_model:7.1}"
                    );
                    if !d_true.is_finite() {
                        dropped += 1;
                        continue;
                    }
                    err_model.push((d_model - d_true).abs());
                    sum_mt += d_model * d_true;
                    sum_tt += d_true * d_true;
                    err_still.push(d_true.abs());
                }
            }
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    membrane_output::outln!(
        "median |model - true| {:.1} deg; median |true| (a model of no change) {:.1} deg; \
         least-squares slope of model on true {:.2}; {dropped} actions dropped the tool",
        median(&mut err_model),
        median(&mut err_still),
        sum_mt / sum_tt
    );
    Ok(())
}
