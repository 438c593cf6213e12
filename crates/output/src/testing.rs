//! Helpers for the integration tests that keep every binary and example quiet on a closed
//! stdout and honest in its errors.
//!
//! ```no_run
//! use std::process::Command;
//!
//! let mut cmd = Command::new(membrane_output::testing::example("pendulum").unwrap());
//! let out = membrane_output::testing::output_with_closed_stdout(&mut cmd).unwrap();
//! membrane_output::testing::assert_quiet_exit(&out);
//! ```

use crate::{Error, Result};
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

/// Runs `cmd` with stdout on a pipe whose reading end is already closed (so the first write
/// fails with a broken pipe, as under `| head` once `head` has exited) and stderr captured.
pub fn output_with_closed_stdout(cmd: &mut Command) -> Result<Output> {
    let program = cmd.get_program().to_string_lossy().into_owned();
    let spawn = |source| Error::Spawn {
        program: program.clone(),
        source,
    };
    let (reader, writer) = std::io::pipe().map_err(spawn)?;
    drop(reader);
    cmd.stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .map_err(spawn)
}

/// Asserts the process of `out` ended with status 0 without a panic message on stderr.
///
/// # Panics
///
/// When it did not (this is a test assertion), showing stderr.
pub fn assert_quiet_exit(out: &Output) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && !stderr.contains("panicked"),
        "expected a quiet exit on a closed stdout, got {}; stderr:\n{stderr}",
        out.status
    );
}

/// Asserts `out` is a user error: status 1, one `error: ` line on stderr holding every string
/// of `needles`, and no backtrace or panic (run it with `RUST_BACKTRACE=1` to make sure).
///
/// # Panics
///
/// When it is not (this is a test assertion), showing stderr.
pub fn assert_user_error(out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr:\n{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.trim_end().lines().count() == 1,
        "expected one `error: ` line, got:\n{stderr}"
    );
    assert!(
        !stderr.contains("backtrace") && !stderr.contains("panicked"),
        "{stderr}"
    );
    for n in needles {
        assert!(stderr.contains(n), "stderr lacks {n:?}:\n{stderr}");
    }
}

/// The path of example `name` of the package under test, as `cargo test` builds it
/// (`target/<profile>/examples/NAME`, next to the test binary's `deps/`).
///
/// `cargo test -p PACKAGE` builds the package's examples before running its tests; selecting
/// only a test target (`--test NAME`) does not, and this fails saying so.
pub fn example(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().map_err(|source| Error::Spawn {
        program: name.to_owned(),
        source,
    })?;
    // target/<profile>/deps/<test binary>
    let profile_dir =
        exe.parent()
            .and_then(|deps| deps.parent())
            .ok_or_else(|| Error::MissingProgram {
                path: exe.clone(),
                reason: "the test binary is not in a cargo target directory".into(),
            })?;
    let path = profile_dir
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    if !path.is_file() {
        return Err(Error::MissingProgram {
            path,
            reason: format!(
                "example {name} is not built: run `cargo test -p PACKAGE` (which builds the examples) rather than one test target"
            ),
        });
    }
    Ok(path)
}
