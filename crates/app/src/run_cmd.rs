//! `membrane run --task drawing|pivoting [--backend sim] [--tool NAME|FILE.urdf] [--method M]
//! [--models DIR] [--record FILE.mcap] [--seed S]`: one closed-loop episode with a live line
//! per step and the score at the end.

use anyhow::{Context, bail};
use membrane_app::{ControllerConfig, EpisodeOptions, Method, Models, Runner, StepLine, TaskName};
use membrane_cli::outln;
use std::path::PathBuf;

/// The backend an episode runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The simulated Soft Bubble world.
    Sim,
    /// A live robot over ROS 2 (`membrane ros2 ...`).
    Ros2,
}

/// Arguments of `membrane run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The task.
    #[arg(long, value_enum)]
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
}

fn print_step(l: &StepLine) {
    let pred = l.predicted_theta_rad.map_or_else(
        || "   -   ".to_string(),
        |t| format!("{:7.2}", t.to_degrees()),
    );
    outln!(
        "step {:3}  cost {:10.3e}  theta pred {pred} meas {:7.2} deg  force {:6.2} N  \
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
    if args.backend == Backend::Ros2 {
        bail!(
            "--backend ros2: closed-loop episodes run on the simulated backend only in this \
             build; `membrane ros2 sim-bridge` and `membrane ros2 record` serve and record a \
             live robot"
        );
    }
    let method = Method::parse(&args.method)?;
    let tool_spec = match &args.tool {
        Some(t) => t.clone(),
        None => match args.task {
            TaskName::Drawing => "train".into(),
            TaskName::Pivoting => "train".into(),
        },
    };
    let tools = membrane_app::tools::resolve_tools(&tool_spec, args.task.tool_kind())?;
    let tool = tools.into_iter().next().context("no tool selected")?;
    if let Some(path) = &args.record {
        membrane_cli::check_output_file("--record", path)?;
    }
    let config = match &args.config {
        Some(p) => ControllerConfig::load(p)?,
        None => ControllerConfig::load_default()?,
    };
    let dir = args
        .models
        .clone()
        .unwrap_or_else(membrane_app::default_models_dir);
    let models = Models::load(&dir, args.task, &[method])?;
    let runner = Runner::new(args.task, models, config);
    outln!(
        "{} with {} by {} (models {}, seed {})",
        args.task,
        tool.name,
        method,
        dir.display(),
        args.seed
    );
    let options = EpisodeOptions {
        seed: args.seed,
        record: args.record.clone(),
        max_actions: args.max_actions,
    };
    let outcome = runner.run(&tool, method, &options, &mut print_step)?;
    match args.task {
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
    if let Some(p) = &args.record {
        outln!("wrote {}", p.display());
    }
    Ok(())
}
