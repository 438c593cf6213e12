//! `cargo run --release -p membrane-control --example drawing_truth -- TOOL SEED [PATH [SIZE_M]]`: one drawing
//! episode of bubble dynamics (as `membrane run --task drawing`), with the simulator's truth
//! beside the controller's measurements after every action: the force of the board on the
//! tool and on the hand, the wrist force the controller measured, the wrist's turn, the true
//! in-hand pose and the tip's height. A diagnostic of the jumbo marker (docs/control.md).

use std::sync::{Arc, Mutex};

use membrane_control::run_loop::{EpisodeTruth, Tap, TapCamera, TapWrench, run_on_rig};
use membrane_control::tools::resolve_tools;
use membrane_control::{
    ControllerConfig, EpisodeOptions, Method, Models, Runner, TaskName, default_models_dir,
};
use membrane_core::math::Vector3;
use membrane_core::{InHandPose, Side};
use membrane_scene::GripperModel;
use membrane_sim::Oracle;
use membrane_tasks::drawing::DrawingTask;
use membrane_tasks::rig::SensorRig;
use membrane_tasks::score::BoardMask;
use membrane_tasks::task::Task;

/// The oracle, printing the truth each time the loop reads the in-hand pose (once a step).
struct Printing {
    oracle: Oracle,
    tip_tool: Option<membrane_core::math::Point3>,
    step: Mutex<usize>,
}

impl EpisodeTruth for Printing {
    fn in_hand(&self) -> Option<InHandPose> {
        let gt = self.oracle.ground_truth().ok()?;
        let n = Vector3::z();
        let mut k = self.step.lock().ok()?;
        let zg = gt.x_world_grasp.rotation * Vector3::z();
        let wrist_deg = (-Vector3::x().dot(&zg)).atan2(-zg.z).to_degrees();
        let wrist_world_n = self.oracle.world().ok().map_or(f64::NAN, |w| {
            let x_wft = w.x_world_grasp() * w.gripper().x_grasp_ft;
            n.dot(&(x_wft.rotation * w.true_wrench().force_n))
        });
        let tip_mm = match (gt.x_world_tool, self.tip_tool) {
            (Some(x), Some(t)) => (x * t).coords * 1e3,
            _ => Vector3::repeat(f64::NAN),
        };
        let tip_z_mm = tip_mm.z;
        // The marker's axis (the tool's z) from the board's inward normal, degrees.
        let tilt_deg = gt.x_world_tool.map_or(f64::NAN, |x| {
            (x.rotation * Vector3::z())
                .dot(&-n)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees()
        });
        if let Some(q) = gt.in_hand {
            println!(
                "truth {:3} th {:6.1} y {:5.1} z {:5.1} mm wrist {:5.1} deg tilt {:5.1} deg tip ({:6.1}, {:6.1}, {:5.2}) mm | board on tool {:6.2} N on hand {:6.2} N | true wrist force along n {:7.3} N",
                *k,
                q.theta_rad.to_degrees(),
                q.y_m * 1e3,
                q.z_m * 1e3,
                wrist_deg,
                tilt_deg,
                tip_mm.x,
                tip_mm.y,
                tip_z_mm,
                n.dot(&gt.env_force_world_n),
                n.dot(&gt.hand_env_force_world_n),
                wrist_world_n,
            );
        }
        *k += 1;
        gt.in_hand
    }

    fn last_action_failed(&self) -> bool {
        EpisodeTruth::last_action_failed(&self.oracle)
    }

    fn ink(&self) -> membrane_control::Result<Option<BoardMask>> {
        EpisodeTruth::ink(&self.oracle)
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let tool_name = args.get(1).map_or("jumbo_marker", String::as_str);
    let seed: u64 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let tool = resolve_tools(tool_name, membrane_scene::ToolKind::Marker)?.remove(0);
    let method = Method::parse("bubble-dynamics")?;
    let models = Models::load(&default_models_dir(), TaskName::Drawing, &[method])?;
    let mut runner = Runner::new(
        TaskName::Drawing,
        models,
        ControllerConfig::load_or_default(None)?,
    );
    if let Some(spec) = args.get(3) {
        let size_m = args.get(4).map(|s| s.parse::<f64>()).transpose()?;
        runner = runner.with_path(membrane_control::tools::resolve_path(spec, None, size_m)?)?;
    }
    let task = DrawingTask::load_default()?;
    let gripper = GripperModel::load_default()?;
    let (parts, oracle) = membrane_control::sim_rig::build_parts(task.surface(), &gripper, seed)?;
    let tap = Arc::new(Mutex::new(Tap::default()));
    let [left, right] = parts.cameras;
    let mut rig = SensorRig::new(
        [
            TapCamera::new(left, Side::Left, tap.clone()),
            TapCamera::new(right, Side::Right, tap.clone()),
        ],
        TapWrench::new(parts.wrench, tap.clone()),
        parts.robot,
        parts.feeder,
        task.action_bounds(),
    );
    let truth = Printing {
        oracle,
        tip_tool: tool.marker.map(|m| m.tip_tool),
        step: Mutex::new(0),
    };
    let options = EpisodeOptions {
        seed,
        record: None,
        max_actions: None,
        log_clock: None,
    };
    let out = run_on_rig(
        &runner,
        &mut rig,
        Some(&truth),
        tap,
        &tool,
        method,
        &options,
        &mut |l| {
            println!(
                "step  {:3} measured force {:6.2} N  theta est {:6.1} true {:6.1} deg  action [{:5.1} {:5.1} {:5.1} mm {:5.2} deg]",
                l.step,
                l.force_n,
                l.measured_theta_rad.to_degrees(),
                l.true_theta_rad.map_or(f64::NAN, f64::to_degrees),
                l.action[0] * 1e3,
                l.action[1] * 1e3,
                l.action[2] * 1e3,
                l.action[3].to_degrees()
            )
        },
    )?;
    println!("coverage {:.3}", out.score);
    Ok(())
}
