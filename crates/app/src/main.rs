//! The `membrane` command-line tool.

use clap::{Parser, Subcommand};

mod inspect_cmd;
mod netft_cmd;
mod ros2_cmd;

/// Tactile manipulation with Soft Bubble sensors.
#[derive(Parser)]
#[command(name = "membrane", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the version and the crates this build contains.
    Version,
    /// Summarise an MCAP recording: channels, counts, time range, depth and wrench statistics.
    Inspect(inspect_cmd::InspectArgs),
    /// Serve the ATI Net F/T RDT protocol on UDP, streaming a constant wrench.
    NetftEmulator(netft_cmd::NetftEmulatorArgs),
    /// The live ROS 2 backend over Zenoh: `topics`, `record`, `sim-bridge`.
    Ros2(ros2_cmd::Ros2Args),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Version => println!("membrane {}", env!("CARGO_PKG_VERSION")),
        Command::Inspect(args) => inspect_cmd::run(&args)?,
        Command::NetftEmulator(args) => netft_cmd::run(&args)?,
        Command::Ros2(args) => ros2_cmd::run(&args)?,
    }
    Ok(())
}
