//! `cargo xtask`: project automation. Heavy logic lives in the library crates; this only parses
//! arguments and calls them.

mod bench;
mod check_dynamics;
mod collect;
mod compare_sensors;
mod demo;
mod eval;
mod eval_plot;
mod merge;
mod plot;
mod train;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Project automation for membrane.
#[derive(Parser)]
#[command(name = "xtask")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Time the control step of `membrane run` stage by stage, and its scaling in K and T
    /// (`--criterion`: run the criterion benches of the workspace or of one package).
    Bench(bench::BenchArgs),
    /// How well each method's dynamics predicts the in-hand turn, against the simulator's
    /// truth, on a dataset's transitions (one step per method and tool; multi-step rollouts).
    CheckDynamics(check_dynamics::CheckArgs),
    /// Collect a training dataset (MCAP) for a task in the simulator.
    Collect(collect::CollectArgs),
    /// Merge shards into what an unsharded run with the same seed writes: collect shards
    /// (`OUT.mcap IN.mcap...`) or evaluation shards (`OUT_DIR IN.json...`: `TASK.json`, the
    /// table and the figures in `OUT_DIR`).
    Merge {
        /// The merged file (collect), or the output directory (evaluation).
        out: PathBuf,
        /// The shard files.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
    },
    /// Evaluate the drawing controllers (the drawing half of Table 1, Figs. 7 and 9).
    EvalDrawing(eval::EvalArgs),
    /// Evaluate the pivoting controllers (the pivoting half of Table 1, Fig. 8).
    EvalPivoting(eval::EvalArgs),
    /// The whole pipeline at reduced size (collect, train, evaluate both tasks; ~15 min).
    Demo(demo::PipelineArgs),
    /// The whole pipeline at the paper's size (4000 samples per task, 10 trials per tool).
    Reproduce(demo::PipelineArgs),
    /// Re-run the paper's Sec. 4.1 sensor comparison (Soft Bubble vs GelSlim) in the simulator.
    CompareSensors {
        /// Output directory (default `out/compare-sensors` under the workspace root).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Train the tool embedding and the dynamics models (and baselines' evaluation) of every task.
    Train {
        /// Dataset files (MCAP) written by `collect`.
        #[arg(long, num_args = 1..)]
        data: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Training configuration (TOML: `[pointnet]`, `[dynamics]`, `[dynamics.loss]`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Few epochs and small sets: a smoke run.
        #[arg(long)]
        quick: bool,
        /// Train on two seeded synthetic linear tasks instead of `--data`.
        #[arg(long)]
        synthetic: bool,
        /// Pre-train the PointNet on ModelNet40 from this OFF directory (default: procedural shapes).
        #[arg(long)]
        modelnet: Option<PathBuf>,
        /// Fine-tune the models of this directory (e.g. `assets/models`) on the data instead of
        /// training from scratch: the latent and each task's learned dynamics start from their
        /// weights and keep their normalisation; the PointNet embedding is kept as it is.
        #[arg(long)]
        init: Option<PathBuf>,
    },
}

/// The workspace root, from this crate's manifest directory.
pub fn project_root() -> PathBuf {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    dir.parent().unwrap_or(dir).to_path_buf()
}

fn run() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Bench(args) => bench::run(&args),
        Command::Collect(args) => collect::run(args),
        Command::CheckDynamics(args) => check_dynamics::run(&args),
        Command::Merge { out, inputs } => {
            let is_json = |p: &PathBuf| p.extension().is_some_and(|e| e == "json");
            if inputs.iter().all(is_json) {
                eval::merge(&out, &inputs).map(|_| ())
            } else if inputs.iter().any(is_json) {
                anyhow::bail!(
                    "merge: the inputs mix evaluation results (.json) and dataset shards; give one kind"
                )
            } else {
                merge::run(&out, &inputs)
            }
        }
        Command::EvalDrawing(args) => eval::run(eval::TaskName::Drawing, &args).map(|_| ()),
        Command::EvalPivoting(args) => eval::run(eval::TaskName::Pivoting, &args).map(|_| ()),
        Command::Demo(args) => demo::run(&args, demo::Size::Demo),
        Command::Reproduce(args) => demo::run(&args, demo::Size::Paper),
        Command::CompareSensors { out } => compare_sensors::run(
            out.unwrap_or_else(|| project_root().join("out").join("compare-sensors")),
        ),
        Command::Train {
            data,
            out,
            config,
            quick,
            synthetic,
            modelnet,
            init,
        } => train::run(train::Args {
            data,
            out,
            config,
            quick,
            synthetic,
            modelnet,
            init,
        }),
    }
}

fn main() -> ExitCode {
    membrane_output::exit(run())
}
