//! `cargo xtask collect --backend ros2`: the blocks of a run, one after the other, through the
//! live ROS 2 backend's rig in its collect mode (`membrane_app::ros2_rig::RigOptions::collect`).

use super::{BlockData, BlockPlan, CollectArgs, block_data, write_block};
use anyhow::{Context, Result, bail};
use indicatif::ProgressBar;
use membrane_app::ros2_rig::{RigOptions, Ros2EpisodeRig, connect_rig};
use membrane_control::run_loop::Tap;
use membrane_core::Robot;
use membrane_observation::{ObservationModel, ObservationSettings};
use membrane_scene::{GripperModel, ToolModel};
use membrane_sensors::record::dataset::DatasetWriter;
use membrane_tasks::AnyTask;
use membrane_tasks::collect::collect_block;
use membrane_tasks::rig::{Feeder, Labeller, NoLabels};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// Set by the first Ctrl-C (the run ends at the next robot call, the robot holding); a second
/// Ctrl-C quits at once (at a prompt, for example). The file keeps every block written. The
/// handler is installed once per process; each run clears the flag.
fn interrupt_flag() -> Result<Arc<AtomicBool>> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    if let Some(f) = FLAG.get() {
        f.store(false, Ordering::SeqCst);
        return Ok(Arc::clone(f));
    }
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    ctrlc::set_handler(move || {
        if s.swap(true, Ordering::SeqCst) {
            eprintln!("\ncollect: interrupted twice, quitting (resume with --resume)");
            std::process::exit(130);
        }
        eprintln!("\ncollect: interrupted: the robot holds, the unfinished block is not recorded");
    })
    .context("installing the Ctrl-C handler")?;
    Ok(Arc::clone(FLAG.get_or_init(|| stop)))
}

/// Runs the blocks `todo` in order, writing each when it is complete; returns the samples
/// written. On an error (Ctrl-C, a stream down, a block that cannot be completed) the robot
/// is told to hold and the blocks written so far stay in the file.
#[allow(clippy::too_many_arguments)]
pub fn collect(
    args: &CollectArgs,
    tasks: &AnyTask,
    tools: &[ToolModel],
    todo: &[BlockPlan],
    gripper: &GripperModel,
    settings: &ObservationSettings,
    writer: &mut DatasetWriter,
    bar: &ProgressBar,
) -> Result<usize> {
    if !(args.max_force_n.is_finite() && args.max_force_n > 0.0) {
        bail!(
            "--max-force-n {} must be a positive number of newtons",
            args.max_force_n
        );
    }
    let stop = interrupt_flag()?;
    let c = args.ros2.open("membrane_collect")?;
    let tap = Arc::new(Mutex::new(Tap::default()));
    let options = RigOptions {
        collect: true,
        max_force_n: Some(args.max_force_n),
        prompt: true,
        stop: Some(Arc::clone(&stop)),
        ..RigOptions::default()
    };
    let mut r = connect_rig(c.node, c.config, args.task, tap, &options)?;
    let bridge = r.truth.is_some();
    eprintln!(
        "ros2: {}",
        if bridge {
            "a sim bridge answers: a fresh world of each block's seed, its feeder feeds the tools, \
             its ground truth is recorded"
        } else {
            "a live robot (no ground truth): the operator feeds each tool at the prompts"
        }
    );
    let task_name = args.task.as_str();
    let mut observers: HashMap<usize, ObservationModel> = HashMap::new();
    let mut written = 0usize;
    for (j, plan) in todo.iter().enumerate() {
        let tool = &tools[plan.tool];
        let observer = super::observer_for(&mut observers, plan.tool, tool, gripper, settings)?;
        let result = run_block(
            &mut r,
            tasks,
            task_name,
            tool,
            observer,
            plan,
            j,
            todo.len(),
            bar,
        );
        match result {
            Ok(data) => {
                write_block(writer, &data, 0, false)?;
                written += data.samples.len();
            }
            Err(e) => {
                let _ = r.rig.robot().hold();
                let h = r.backend.health();
                eprintln!("{}", health_line(&h));
                let why = if r.sync.interrupted() {
                    "interrupted (Ctrl-C)".to_owned()
                } else if !h.down.is_empty() {
                    format!("stream down: {}", h.down.join(", "))
                } else {
                    "the block could not be completed".to_owned()
                };
                return Err(e.context(format!(
                    "{why}: the robot holds; block {} of tool {} is not recorded",
                    plan.block, tool.name
                )));
            }
        }
    }
    eprintln!("{}", health_line(&r.backend.health()));
    Ok(written)
}

/// The backend's counts of a run: commands, clamps, holds, refused and lost samples.
fn health_line(h: &membrane_ros2::backend::Health) -> String {
    let refused: u64 = h.streams.iter().map(|s| s.refused()).sum();
    let lost: u64 = h.streams.iter().map(|s| s.lost).sum();
    let stale: u64 = h.streams.iter().map(|s| s.stale_events).sum();
    format!(
        "ros2: {} commands ({} clamped), {} holds; {refused} samples refused, {lost} lost, {stale} stale events",
        h.commands, h.clamped_commands, h.holds
    )
}

#[allow(clippy::too_many_arguments)]
fn run_block(
    r: &mut membrane_app::ros2_rig::Ros2Rig,
    tasks: &AnyTask,
    task_name: &str,
    tool: &ToolModel,
    observer: &ObservationModel,
    plan: &BlockPlan,
    j: usize,
    n_blocks: usize,
    bar: &ProgressBar,
) -> Result<BlockData> {
    // A block starts afresh, as on a fresh simulated rig.
    r.rig.clear();
    let truth = r.truth.is_some();
    if truth {
        r.rig
            .feeder()
            .new_world(plan.seed)
            .context("the bridge's fresh world of the block")?;
    } else {
        bar.suspend(|| wait_for_tool(&mut r.rig, tasks, tool, observer, plan, j, n_blocks))?;
    }
    let mut no_labels = NoLabels;
    let labeller: &mut dyn Labeller = match r.truth.as_mut() {
        Some(t) => t,
        None => &mut no_labels,
    };
    let mut last = 0usize;
    let mut progress = |n: usize| {
        if n > last {
            bar.inc((n - last) as u64);
            last = n;
        }
    };
    let outcome = collect_block(
        tasks,
        &mut r.rig,
        &mut DynLabeller(labeller),
        tool,
        observer,
        plan.seed,
        plan.samples,
        &mut progress,
    )
    .with_context(|| format!("tool {}, block {}", tool.name, plan.block))?;
    Ok(block_data(task_name, tool, plan, outcome, truth))
}

/// A `&mut dyn Labeller` as a sized labeller.
struct DynLabeller<'a>(&'a mut dyn Labeller);

impl Labeller for DynLabeller<'_> {
    fn label(&mut self) -> Option<membrane_tasks::rig::Label> {
        self.0.label()
    }
}

/// A live robot: tells the operator which tool the block needs and how the collection feeds
/// it, and returns once the sensors see it held (its imprint at least the task's drop
/// threshold, `Observed::imprint_depth_m`); asks again otherwise.
fn wait_for_tool(
    rig: &mut Ros2EpisodeRig,
    tasks: &AnyTask,
    tool: &ToolModel,
    observer: &ObservationModel,
    plan: &BlockPlan,
    j: usize,
    n_blocks: usize,
) -> Result<()> {
    let (start, bounds, drop_m, how) = match tasks {
        AnyTask::Drawing(t) => {
            let c = t.config();
            (
                c.start,
                c.action_bounds,
                c.episode.drop_deformation_m,
                "held upright, the tip down (in-hand angle 0 deg)".to_owned(),
            )
        }
        AnyTask::Pivoting(t) => {
            let c = t.config();
            let [lo, hi] = c.feed.angle_range_rad;
            (
                c.start,
                c.action_bounds,
                c.episode.drop_deformation_m,
                format!(
                    "fed at an in-hand angle within [{:.0}, {:.0}] deg (each sequence names its angle)",
                    lo.to_degrees(),
                    hi.to_degrees()
                ),
            )
        }
    };
    eprintln!(
        "operator: block {} of {} ({} samples) needs {}, {how}",
        j + 1,
        n_blocks,
        plan.samples,
        tool.name
    );
    let width = start.feed_width_m(tool.radius_m, observer.gripper(), &bounds);
    loop {
        rig.feeder().release()?;
        rig.capture_references(start.reference_frames)?;
        rig.feeder().feed(tool, width, [0.0, 0.0, 0.0])?;
        let depth = rig.observe()?.imprint_depth_m();
        if depth >= drop_m {
            eprintln!(
                "operator: the sensors see {} held (imprint {:.2} mm); the block starts",
                tool.name,
                depth * 1e3
            );
            return Ok(());
        }
        eprintln!(
            "operator: the sensors see no tool (imprint {:.2} mm, below {:.2} mm): put {} in again",
            depth * 1e3,
            drop_m * 1e3,
            tool.name
        );
    }
}
