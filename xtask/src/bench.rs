//! `cargo xtask bench`: runs the criterion benches in release mode.

use anyhow::{Context, bail};
use std::process::Command;

/// Runs `cargo bench` for the workspace or one package.
pub fn run(package: Option<&str>) -> anyhow::Result<()> {
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(crate::project_root()).arg("bench");
    match package {
        Some(p) => cmd.args(["--package", p]),
        None => cmd.arg("--workspace"),
    };
    let status = cmd.status().context("running cargo bench")?;
    if !status.success() {
        bail!("cargo bench failed: {status}");
    }
    Ok(())
}
