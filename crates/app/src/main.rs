//! The `membrane` command-line tool.

use clap::{Parser, Subcommand};
use membrane_cli::out;
use std::process::ExitCode;

mod inspect_cmd;
mod netft_cmd;
mod record_cmd;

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
    /// Summarise an MCAP recording: channels, counts, time range, depth and wrench statistics.
    Inspect(inspect_cmd::InspectArgs),
    /// Serve the ATI Net F/T RDT protocol on UDP, streaming a constant wrench.
    NetftEmulator(netft_cmd::NetftEmulatorArgs),
    /// Record the simulated sensors while a grasped tool is pressed onto the table (a sample MCAP).
    RecordSim(record_cmd::RecordSimArgs),
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Version => out!("{}", membrane_app::version_text()),
        Command::Inspect(args) => inspect_cmd::run(&args)?,
        Command::NetftEmulator(args) => netft_cmd::run(&args)?,
        Command::RecordSim(args) => record_cmd::run(&args)?,
    }
    Ok(())
}

fn main() -> ExitCode {
    membrane_cli::exit(run())
}
