//! Helpers shared by the workspace's tests (a dev-dependency only).
//!
//! Interoperability tests check our files and drivers against outside tools (Python's `mcap`,
//! `NetFT` and `yourdfpy`, urdfdom's `check_urdf`). One rule holds for all of them:
//!
//! - without the environment variable [`INTEROP_ENV`] (`MEMBRANE_INTEROP`), or with it `0`,
//!   they print one line saying they were skipped and pass, so `cargo test --workspace` passes
//!   on a machine with only Rust;
//! - with `MEMBRANE_INTEROP=1` (`.ci/run` sets it after `.ci/setup` installed the tools) they
//!   run, and a missing tool is a failure, not a skip.
//!
//! ```no_run
//! use membrane_test_support::{Tool, interop};
//!
//! if !interop("python_reads_it", &[Tool::PythonModule("mcap")]).unwrap() {
//!     return;
//! }
//! // ... run python3 ...
//! ```

use std::ffi::OsStr;
use std::io::Write;
use std::process::Command;

/// The environment variable that says the outside tools are installed.
pub const INTEROP_ENV: &str = "MEMBRANE_INTEROP";

/// An outside tool an interoperability test needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tool<'a> {
    /// A program on the `PATH`, probed by running it with one argument (`--help`,
    /// `--version`); it is there when it starts, whatever its exit status.
    Program {
        /// The program's name.
        name: &'a str,
        /// The argument it is probed with.
        probe_arg: &'a str,
    },
    /// A module `python3` can import (the import name: `NetFT`, not the package's `netft`).
    PythonModule(&'a str),
}

impl std::fmt::Display for Tool<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Tool::Program { name, .. } => write!(f, "{name}"),
            Tool::PythonModule(m) => write!(f, "python3 module {m}"),
        }
    }
}

/// Why an interoperability test cannot run as asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// `MEMBRANE_INTEROP=1` but a tool is not there.
    #[error("{test}: {INTEROP_ENV}=1 but {tool} is missing ({reason}); run .ci/setup")]
    Missing {
        /// The test.
        test: String,
        /// The missing tool.
        tool: String,
        /// What the probe saw.
        reason: String,
    },
    /// The variable has a value other than `0` and `1`.
    #[error("{INTEROP_ENV}={value:?}: expected 1 (the tools are installed) or 0 / unset")]
    BadValue {
        /// The value found.
        value: String,
    },
}

/// Whether the interoperability test `test`, needing `tools`, runs: `Ok(false)` (after one
/// line on stderr that it was skipped) when [`INTEROP_ENV`] is unset or `0`, `Ok(true)` when it
/// is `1` and every tool is there, an error when it is `1` and a tool is missing.
pub fn interop(test: &str, tools: &[Tool<'_>]) -> Result<bool, Error> {
    let value = std::env::var_os(INTEROP_ENV);
    let run = decide(test, value.as_deref(), tools, probe)?;
    if !run {
        let names: Vec<String> = tools.iter().map(Tool::to_string).collect();
        // Straight to the process's stderr, past the test harness's capture, so that a
        // skipped test shows in `cargo test`'s output.
        let line = format!(
            "skipped {test}: needs {}; set {INTEROP_ENV}=1 where they are installed (.ci/setup)\n",
            names.join(", ")
        );
        let _ = std::io::stderr().lock().write_all(line.as_bytes());
    }
    Ok(run)
}

/// The rule, with the environment value and the probe given.
fn decide(
    test: &str,
    value: Option<&OsStr>,
    tools: &[Tool<'_>],
    probe: impl Fn(&Tool<'_>) -> Result<(), String>,
) -> Result<bool, Error> {
    match value.map(OsStr::to_string_lossy).as_deref() {
        None | Some("0") => Ok(false),
        Some("1") => {
            for tool in tools {
                probe(tool).map_err(|reason| Error::Missing {
                    test: test.to_owned(),
                    tool: tool.to_string(),
                    reason,
                })?;
            }
            Ok(true)
        }
        Some(other) => Err(Error::BadValue {
            value: other.to_owned(),
        }),
    }
}

/// Checks that a tool is there.
fn probe(tool: &Tool<'_>) -> Result<(), String> {
    match tool {
        Tool::Program { name, probe_arg } => Command::new(name)
            .arg(probe_arg)
            .output()
            .map(|_| ())
            .map_err(|e| format!("cannot start {name}: {e}")),
        Tool::PythonModule(module) => {
            let out = Command::new("python3")
                .args(["-c", &format!("import {module}")])
                .output()
                .map_err(|e| format!("cannot start python3: {e}"))?;
            if out.status.success() {
                Ok(())
            } else {
                Err(String::from_utf8_lossy(&out.stderr).trim().to_owned())
            }
        }
    }
}

/// Waits for `child` to end, killing it after `patience` (a test that hangs fails instead of
/// stalling the run); its status and whatever it wrote to a piped stdout and stderr (empty
/// for a stream that was not piped), read as it runs so a full pipe cannot block it.
pub fn wait_bounded(
    mut child: std::process::Child,
    patience: std::time::Duration,
) -> std::process::Output {
    fn drain(
        stream: Option<impl std::io::Read + Send + 'static>,
    ) -> std::thread::JoinHandle<Vec<u8>> {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            if let Some(mut s) = stream {
                let _ = s.read_to_end(&mut v);
            }
            v
        })
    }
    let out = drain(child.stdout.take());
    let err = drain(child.stderr.take());
    let end = std::time::Instant::now() + patience;
    let status = loop {
        if let Some(s) = child
            .try_wait()
            .expect("waiting for a test's child process")
        {
            break s;
        }
        if std::time::Instant::now() >= end {
            let _ = child.kill();
            break child
                .wait()
                .expect("waiting for a killed test's child process");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    std::process::Output {
        status,
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOOLS: [Tool<'static>; 2] = [
        Tool::Program {
            name: "check_urdf",
            probe_arg: "--help",
        },
        Tool::PythonModule("mcap"),
    ];

    #[test]
    fn unset_or_zero_skips_without_probing() {
        let never = |_: &Tool<'_>| -> Result<(), String> { panic!("probed") };
        assert!(!decide("t", None, &TOOLS, never).unwrap());
        assert!(!decide("t", Some(OsStr::new("0")), &TOOLS, never).unwrap());
    }

    #[test]
    fn set_runs_when_every_tool_is_there_and_fails_otherwise() {
        let one = Some(OsStr::new("1"));
        assert!(decide("t", one, &TOOLS, |_| Ok(())).unwrap());
        let e = decide("t", one, &TOOLS, |t| match t {
            Tool::PythonModule(_) => Err("No module named 'mcap'".into()),
            _ => Ok(()),
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("t: MEMBRANE_INTEROP=1 but python3 module mcap is missing")
                && e.contains("No module named 'mcap'"),
            "{e}"
        );
        let e = decide("t", Some(OsStr::new("yes")), &TOOLS, |_| Ok(()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"yes\""), "{e}");
    }

    #[test]
    fn a_program_that_is_not_installed_is_missing() {
        let tool = Tool::Program {
            name: "membrane-no-such-program",
            probe_arg: "--help",
        };
        let e = decide("t", Some(OsStr::new("1")), &[tool], probe)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot start membrane-no-such-program"), "{e}");
    }
}
