//! The `membrane` command-line tool.

use clap::{Parser, Subcommand};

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
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Version => println!("membrane {}", env!("CARGO_PKG_VERSION")),
    }
    Ok(())
}
