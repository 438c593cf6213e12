//! `cargo xtask`: project automation. Heavy logic lives in the library crates; this only parses
//! arguments and calls them.

mod bench;
mod collect;
mod compare_sensors;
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
    /// Run the criterion benches of the workspace (or of one package).
    Bench {
        /// Only this package, e.g. `membrane-mppi`.
        #[arg(long, short)]
        package: Option<String>,
    },
    /// Collect a training dataset (MCAP) for a task in the simulator.
    Collect(collect::CollectArgs),
    /// Merge collect shards into one file (equal to an unsharded run with the same seed).
    Merge {
        /// The merged file.
        out: PathBuf,
        /// The shard files.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
    },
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
    },
}

/// The workspace root, from this crate's manifest directory.
pub fn project_root() -> PathBuf {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    dir.parent().unwrap_or(dir).to_path_buf()
}

fn run() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Bench { package } => bench::run(package.as_deref()),
        Command::Collect(args) => collect::run(args),
        Command::Merge { out, inputs } => merge::run(&out, &inputs),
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
        } => train::run(train::Args {
            data,
            out,
            config,
            quick,
            synthetic,
            modelnet,
        }),
    }
}

fn main() -> ExitCode {
    membrane_cli::exit(run())
}
