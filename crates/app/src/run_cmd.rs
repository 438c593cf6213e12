//! `membrane run --task drawing|pivoting [--backend sim|ros2] [--tool NAME|FILE.urdf]
//! [--method M] [--models DIR] [--record FILE.mcap] [--seed S]`: one closed-loop episode with a
//! live line per step and the score at the end.
//!
//! `--backend ros2` runs the same controller over the live ROS 2 backend
//! ([`membrane_app::ros2_rig`], session options as `membrane ros2`): against `membrane ros2
//! sim-bridge --task T --seed S` it plays the episode of `--backend sim --seed S` and scores it
//! on the bridge's ground truth; against a live robot the operator feeds the tool and only
//! what is measured is scored (`docs/ros2.md`).

use crate::ros2_cmd::ConnectArgs;
use anyhow::Context;
use membrane_app::ros2_rig::{RigOptions, connect_rig};
use membrane_control::run_loop::{EpisodeTruth, Tap, run_on_rig};
use membrane_control::{
    ControllerConfig, EpisodeOptions, EpisodeOutcome, Method, Models, Runner, StepLine, TaskName,
};
use membrane_core::clock::MonotonicClock;
use membrane_output::outln;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

pub use membrane_app::connect::Backend;

/// Arguments of `membrane run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The task: `drawing` or `pivoting`.
    #[arg(long)]
    pub task: TaskName,
    /// The backend.
    #[arg(long, value_enum, default_value = "sim")]
    pub backend: Backend,
    /// A catalogue tool name or a tool URDF file (default: the task's first train tool).
    #[arg(long)]
    pub tool: Option<String>,
    /// The method (`bubble-dynamics`, `linear`, `object-pose`, `fixed`, `jacobian`,
    /// `pseudo-random`).
    #[arg(long, default_value = "bubble-dynamics")]
    pub method: String,
    /// Models directory (default: the shipped `assets/models`).
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Controller settings (default: `assets/config/controller.toml`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the episode log (MCAP, opens in Foxglove).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Seed of the episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop after this many actions (default: the task's budget).
    #[arg(long)]
    pub max_actions: Option<usize>,
    /// `--backend ros2` on a live robot: seconds the operator has to take the tool out of the
    /// hand and to put it in.
    #[arg(long, default_value_t = 10.0)]
    pub feed_wait: f64,
    /// Drawing: what to draw, a built-in path (`line`, the default and the paper's; `circle`,
    /// `square`, `wave`) or an SVG file.
    #[arg(long)]
    pub path: Option<String>,
    /// Drawing with an SVG `--path`: the centre of the drawing on the board, `X,Y` in metres
    /// (default the board's centre).
    #[arg(long)]
    pub path_origin: Option<String>,
    /// Drawing with an SVG `--path`: the longer side of the drawing on the board, metres
    /// (default: the SVG's units as millimetres).
    #[arg(long)]
    pub path_size: Option<f64>,
    /// `--backend ros2`: the Zenoh session and the backend's TOML.
    #[command(flatten)]
    pub ros2: ConnectArgs,
}

fn print_step(l: &StepLine) {
    let pred = l.predicted_theta_rad.map_or_else(
        || "   -   ".to_string(),
        |t| format!("{:7.2}", t.to_degrees()),
    );
    // Ground truth, where a simulated world gives it.
    let truth = match (l.true_theta_rad, l.true_tip_board_m) {
        (Some(t), Some(p)) => format!(
            "  true {:7.2} deg tip ({:6.1} {:5.1} {:5.1} mm)",
            t.to_degrees(),
            p[0] * 1e3,
            p[1] * 1e3,
            p[2] * 1e3
        ),
        (Some(t), None) => format!("  true {:7.2} deg", t.to_degrees()),
        _ => String::new(),
    };
    outln!(
        "step {:3}  cost {:10.3e}  theta pred {pred} meas {:7.2} deg{truth}  force {:6.2} N  \
         a [{:5.1} {:5.1} {:5.1} mm {:6.2} deg]  plan {:6.1} ms (dyn {:.1} dec {:.1} pose {:.1} cost {:.1})  exec {:6.1} ms",
        l.step,
        l.cost,
        l.measured_theta_rad.to_degrees(),
        l.force_n,
        l.action[0] * 1e3,
        l.action[1] * 1e3,
        l.action[2] * 1e3,
        l.action[3].to_degrees(),
        l.times.total_s * 1e3,
        l.times.dynamics_s * 1e3,
        l.times.decode_s * 1e3,
        l.times.pose_estimation_s * 1e3,
        l.times.cost_s * 1e3,
        l.times.execute_s * 1e3,
    );
}

/// Runs the command.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let method = Method::parse(&args.method)?;
    let tool_spec = match &args.tool {
        Some(t) => t.clone(),
        None => match args.task {
            TaskName::Drawing => "train".into(),
            TaskName::Pivoting => "train".into(),
        },
    };
    let tools = membrane_control::tools::resolve_tools(&tool_spec, args.task.tool_kind())?;
    let tool = tools.into_iter().next().context("no tool selected")?;
    if let Some(path) = &args.record {
        membrane_output::check_output_file("--record", path)?;
    }
    let config = ControllerConfig::load_or_default(args.config.as_deref())?;
    let dir = args
        .models
        .clone()
        .unwrap_or_else(membrane_control::default_models_dir);
    let models = Models::load(&dir, args.task, &[method])?;
    let mut runner = Runner::new(args.task, models, config);
    if let Some(spec) = &args.path {
        let path = membrane_control::tools::resolve_path(
            spec,
            args.path_origin.as_deref(),
            args.path_size,
        )?;
        runner = runner.with_path(path)?;
    } else if args.path_origin.is_some() || args.path_size.is_some() {
        anyhow::bail!("--path-origin and --path-size place a --path SVG file; no --path given");
    }
    outln!(
        "{}{} with {} by {} (models {}, seed {})",
        args.task,
        runner
            .path()
            .map_or_else(String::new, |p| format!(" ({})", p.name)),
        tool.name,
        method,
        dir.display(),
        args.seed
    );
    let options = EpisodeOptions {
        seed: args.seed,
        record: args.record.clone(),
        max_actions: args.max_actions,
        log_clock: None,
    };
    let outcome = match args.backend {
        Backend::Sim => runner.run(&tool, method, &options, &mut print_step)?,
        Backend::Ros2 => {
            let (outcome, truth) = run_ros2(args, &runner, &tool, method, &options)?;
            if !truth {
                return print_live_score(args.task, &outcome, args.record.as_deref());
            }
            outln!("scored on the sim bridge's ground truth (/membrane/sim/ground_truth)");
            outcome
        }
    };
    print_score(args.task, &outcome)?;
    if let Some(p) = &args.record {
        outln!("wrote {}", p.display());
    }
    Ok(())
}

/// One episode over ROS 2; says whether it was scored on a sim bridge's ground truth.
fn run_ros2(
    args: &RunArgs,
    runner: &Runner,
    tool: &membrane_scene::ToolModel,
    method: Method,
    options: &EpisodeOptions,
) -> anyhow::Result<(EpisodeOutcome, bool)> {
    if !(args.feed_wait.is_finite() && args.feed_wait >= 0.0) {
        anyhow::bail!(
            "--feed-wait {} must be a non-negative number of seconds",
            args.feed_wait
        );
    }
    let c = args.ros2.open("membrane")?;
    let tap = Arc::new(Mutex::new(Tap::default()));
    let rig_options = RigOptions {
        feed_wait: Duration::from_secs_f64(args.feed_wait),
        ..RigOptions::default()
    };
    let mut r = connect_rig(c.node, c.config, args.task, tap.clone(), &rig_options)?;
    eprintln!(
        "ros2: {}",
        if r.truth.is_some() {
            "a sim bridge answers (its feeder feeds the tool, its ground truth scores)"
        } else {
            "a live robot (no ground truth): the operator feeds the tool"
        }
    );
    if let Some(t) = &r.truth {
        let want = membrane_app::ros2_sim::task_label(args.task, &tool.name, args.seed);
        let latest = t.latest();
        if latest
            .as_ref()
            .is_some_and(|m| m.feeder_done > 0 || m.commands > 0)
        {
            eprintln!(
                "ros2: warning: the bridge's world has served commands already (it is not reset \
                 between episodes): restart it for the episode of --backend sim"
            );
        }
        let served = latest.and_then(|m| m.label);
        if served.as_deref() != Some(want.as_str()) {
            eprintln!(
                "ros2: warning: the bridge serves {}, this run is the {want}: the episode is not \
                 that of --backend sim (start the bridge with the same --task, --tool, --seed)",
                served.as_deref().unwrap_or("an unlabelled world")
            );
        }
    }
    let truth = r.truth.as_ref().map(|t| t as &dyn EpisodeTruth);
    // The live sensors are stamped with the host clock: the log's other records too.
    let options = EpisodeOptions {
        log_clock: Some(Arc::new(MonotonicClock::new())),
        ..options.clone()
    };
    let outcome = run_on_rig(
        runner,
        &mut r.rig,
        truth,
        tap,
        tool,
        method,
        &options,
        &mut print_step,
    );
    let h = r.backend.health();
    let refused: u64 = h.streams.iter().map(|s| s.refused()).sum();
    let lost: u64 = h.streams.iter().map(|s| s.lost).sum();
    let stale: u64 = h.streams.iter().map(|s| s.stale_events).sum();
    eprintln!(
        "ros2: {} commands ({} clamped), {} holds; {} samples refused, {} lost, {} stale events",
        h.commands, h.clamped_commands, h.holds, refused, lost, stale
    );
    Ok((outcome?, r.truth.is_some()))
}

/// The score of a live episode: what is measured.
fn print_live_score(
    task: TaskName,
    outcome: &EpisodeOutcome,
    record: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    match task {
        TaskName::Drawing => outln!(
            "score: coverage unavailable on a live robot (no measurement of the ink; {} actions, ended: {}, {:.1} s)",
            outcome.actions,
            outcome.end,
            outcome.wall_s
        ),
        TaskName::Pivoting => {
            let p = outcome
                .pivoting
                .context("pivoting outcome without its trace")?;
            outln!(
                "score: angle error {:.2} deg of the estimated angle, no ground truth (goal {:.1} deg, estimated {:.1} deg; {} actions, ended: {}, {:.1} s)",
                outcome.score,
                p.goal_rad.to_degrees(),
                p.achieved_rad.to_degrees(),
                outcome.actions,
                outcome.end,
                outcome.wall_s
            )
        }
    }
    if let Some(p) = record {
        outln!("wrote {}", p.display());
    }
    Ok(())
}

fn print_score(task: TaskName, outcome: &EpisodeOutcome) -> anyhow::Result<()> {
    match task {
        TaskName::Drawing => outln!(
            "score: coverage {:.3}, precision {:.3} ({} actions, {} failed in the world, ended: {}, {:.1} s)",
            outcome.score,
            outcome.precision.unwrap_or(f64::NAN),
            outcome.actions,
            outcome.failed_actions,
            outcome.end,
            outcome.wall_s
        ),
        TaskName::Pivoting => {
            let p = outcome
                .pivoting
                .context("pivoting outcome without its trace")?;
            outln!(
                "score: angle error {:.2} deg (goal {:.1} deg, achieved {:.1} deg, true {}; {} actions, ended: {}, {:.1} s)",
                outcome.score,
                p.goal_rad.to_degrees(),
                p.achieved_rad.to_degrees(),
                p.true_rad
                    .map_or("-".into(), |t| format!("{:.1} deg", t.to_degrees())),
                outcome.actions,
                outcome.end,
                outcome.wall_s
            )
        }
    }
    Ok(())
}
