//! `cargo run --release -p membrane-control --example observe_check -- [TASK] [TOOL] [MODELS]`: how
//! well the controller sees the tool, at the start of an episode: the in-hand angle estimated
//! from the full-resolution maps, from the pooled maps, and from the pooled maps after the
//! latent round trip (encode, decode), against the simulator's ground truth, over several seeds.

use membrane_control::TaskName;
use membrane_control::sim_rig::build_rig;
use membrane_control::tools::resolve_tools;
use membrane_core::DeformationMap;
use membrane_core::math::planar_from_pose;
use membrane_core::state::{POOLED_HEIGHT, POOLED_WIDTH};
use membrane_observation::{Deformation, ObservationInput, ObservationModel, ObservationSettings};
use membrane_scene::GripperModel;
use membrane_tasks::drawing::DrawingTask;
use membrane_tasks::pivoting::PivotingTask;
use membrane_tasks::task::{Task, surface_plane};

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// The task: `drawing` or `pivoting`.
    #[arg(default_value = "drawing")]
    task: TaskName,
    /// A catalogue tool name or a tool URDF file of the task's kind.
    #[arg(default_value = "bullet_marker")]
    tool: String,
    /// The models directory (its `latent.safetensors`).
    #[arg(default_value = "assets/models")]
    models: std::path::PathBuf,
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}

fn run() -> anyhow::Result<()> {
    let args = <Args as clap::Parser>::parse();
    let task = args.task;
    let tool_name = args.tool.as_str();
    let models = args.models.as_path();
    let gripper = GripperModel::load_default()?;
    let settings = ObservationSettings::load_default()?;
    let (ae, cfg) = membrane_latent::checkpoint::load(
        &models.join("latent.safetensors"),
        &candle_core::Device::Cpu,
    )?;
    let codec = membrane_latent::Codec::new(&ae, cfg.normalisation)?;
    let mut ws = membrane_latent::Workspace::new();
    let tool = resolve_tools(tool_name, task.tool_kind())?.remove(0);
    let observer = ObservationModel::with_nominal_rest(
        &tool,
        gripper.clone(),
        settings.config_for(&tool.name),
    )?;
    membrane_output::outln!(
        "seed  true  full  pooled  roundtrip  (in-hand angle, deg; {task}, {})",
        tool.name
    );
    for seed in 0..8u64 {
        let (surface, bounds) = if task == TaskName::Drawing {
            let t = DrawingTask::load_default()?;
            (t.surface().clone(), t.action_bounds())
        } else {
            let t = PivotingTask::load_default()?;
            (t.surface().clone(), t.action_bounds())
        };
        let (mut rig, _l, oracle) = build_rig(&surface, bounds, &gripper, seed)?;
        let (observed, _est) = if task == TaskName::Drawing {
            let t = DrawingTask::load_default()?;
            let (_, o, e) = t.start(&mut rig, &tool, &observer, seed)?;
            (o, e)
        } else {
            let t = PivotingTask::load_default()?;
            let (_, o, e) = t.start_with(&mut rig, &tool, &observer, 0.3, 1.0, None, seed)?;
            (o, e)
        };
        let plane = surface_plane(&surface)?;
        let truth = oracle
            .ground_truth()?
            .in_hand
            .map_or(f64::NAN, |q| q.theta_rad);
        let full = ObservationInput::from_state(&observed.state, Some(&plane));
        let e_full = observer.estimate(&full, seed)?;
        let mut pooled_in = full;
        let clean: Vec<DeformationMap> = observed
            .pooled
            .iter()
            .map(|m| DeformationMap {
                width: m.width,
                height: m.height,
                data_m: m
                    .data_m
                    .iter()
                    .map(|v| if v.is_finite() { *v } else { 0.0 })
                    .collect(),
            })
            .collect();
        pooled_in.deformation = Deformation::Pooled([&clean[0], &clean[1]]);
        pooled_in.warm_start = Some(e_full.x_grasp_tool);
        let e_pooled = observer.estimate(&pooled_in, seed);
        let maps: Vec<f32> = clean
            .iter()
            .flat_map(|m| m.data_m.iter().copied())
            .collect();
        let mut z = vec![0.0f32; 15];
        codec.encode_into(&maps, &mut z, &mut ws)?;
        let mut back = vec![0.0f32; maps.len()];
        codec.decode_into(&z, &mut back, &mut ws)?;
        let side = POOLED_WIDTH * POOLED_HEIGHT;
        let dl = DeformationMap {
            width: POOLED_WIDTH,
            height: POOLED_HEIGHT,
            data_m: back[..side].to_vec(),
        };
        let dr = DeformationMap {
            width: POOLED_WIDTH,
            height: POOLED_HEIGHT,
            data_m: back[side..].to_vec(),
        };
        let mut rt_in = pooled_in;
        rt_in.deformation = Deformation::Pooled([&dl, &dr]);
        let e_rt = observer.estimate(&rt_in, seed);
        let deg = |r: &membrane_observation::Result<membrane_observation::Estimate>| {
            r.as_ref().map_or("  fail".to_string(), |e| {
                format!(
                    "{:6.1}",
                    planar_from_pose(&e.x_grasp_tool).theta_rad.to_degrees()
                )
            })
        };
        let max = |v: &[f32]| v.iter().fold(0.0f32, |a, b| a.max(*b)) * 1e3;
        membrane_output::outln!(
            "{seed:4} {:6.1} {:6.1} {} {}   max def pooled {:.1} mm, roundtrip {:.1} mm",
            truth.to_degrees(),
            planar_from_pose(&e_full.x_grasp_tool)
                .theta_rad
                .to_degrees(),
            deg(&e_pooled),
            deg(&e_rt),
            max(&maps),
            max(&back)
        );
    }
    Ok(())
}
