//! The `membrane` command-line tool.

use clap::{Parser, Subcommand};
use membrane_output::out;
use std::process::ExitCode;

mod inspect_cmd;
mod netft_cmd;
mod record_cmd;
mod ros2_check;
mod ros2_cmd;
mod run_cmd;

/// Tactile manipulation with Soft Bubble sensors.
#[derive(Parser)]
#[command(name = "membrane", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the version and the workspace crates this build links.
    Version,
    /// One closed-loop episode of a task: MPPI through a dynamics model, a line per step, the
    /// score at the end.
    Run(run_cmd::RunArgs),
    /// Summarise an MCAP recording: channels, counts, time range, depth and wrench statistics.
    Inspect(inspect_cmd::InspectArgs),
    /// Serve the ATI Net F/T RDT protocol on UDP, streaming a constant wrench.
    NetftEmulator(netft_cmd::NetftEmulatorArgs),
    /// Record the simulated sensors while a grasped tool is pressed onto the table (a sample MCAP).
    RecordSim(record_cmd::RecordSimArgs),
    /// The live ROS 2 backend over Zenoh: `topics`, `record`, `sim-bridge`.
    Ros2(ros2_cmd::Ros2Args),
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Version => out!("{}", membrane_app::version_text()),
        Command::Run(args) => run_cmd::run(&args)?,
        Command::Inspect(args) => inspect_cmd::run(&args)?,
        Command::NetftEmulator(args) => netft_cmd::run(&args)?,
        Command::RecordSim(args) => record_cmd::run(&args)?,
        Command::Ros2(args) => ros2_cmd::run(&args)?,
    }
    Ok(())
}

fn main() -> ExitCode {
    membrane_output::exit(run())
}
