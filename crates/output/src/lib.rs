//! What a command prints and how it exits, shared by the `membrane` binary, `xtask` and every
//! example (the command line itself is `membrane-app`'s).
//!
//! Three behaviours a command-line tool owes its user, in one place so that every binary and
//! example gets them the same way:
//!
//! - **A closed stdout ends the process quietly.** `membrane inspect FILE | head` closes the
//!   pipe after ten lines; `println!` then panics ("failed printing to stdout: Broken pipe",
//!   exit 101). [`outln!`] and [`out!`] write to stdout instead and end the process with status
//!   0 when the reader has gone ([`std::io::ErrorKind::BrokenPipe`]); any other write error is
//!   reported as an error (status 1).
//! - **Errors look like errors.** [`exit`] turns `main`'s result into the exit status: a user
//!   error (a bad file, a bad flag, an unreachable device) prints one line, `error: ...` with each
//!   cause once, and exits 1, without the backtrace `anyhow` would print under `RUST_BACKTRACE=1`.
//!   Panics (bugs) keep the standard panic message and backtrace. An error caused by a broken
//!   pipe exits quietly with status 0, like [`outln!`].
//! - **Inputs are checked before work.** [`check_output_file`] checks up front that an output
//!   file can be written, naming the argument and the path.
//!
//! The pattern for a binary or example:
//!
//! ```no_run
//! use membrane_output::outln;
//!
//! fn run() -> anyhow::Result<()> {
//!     outln!("hello");
//!     Ok(())
//! }
//!
//! fn main() -> std::process::ExitCode {
//!     membrane_output::exit(run())
//! }
//! ```
//!
//! [`testing`] spawns a binary with its stdout on a pipe whose reader is already closed, for the
//! integration tests that keep this so.

use std::error::Error as StdError;
use std::fmt;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub mod testing;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An output path that cannot be written.
    #[error("{arg} {path}: {reason}")]
    OutputPath {
        /// The argument that named the path (`--json`, `--out`).
        arg: String,
        /// The path.
        path: PathBuf,
        /// Why it cannot be written.
        reason: String,
    },
    /// A program a test wanted to run is not there.
    #[error("{path}: {reason}")]
    MissingProgram {
        /// Where it was looked for.
        path: PathBuf,
        /// What to do about it.
        reason: String,
    },
    /// Spawning or waiting for a program failed.
    #[error("running {program}: {source}")]
    Spawn {
        /// The program.
        program: String,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Writes to stdout like [`print!`]; ends the process quietly when the reader has gone (see the
/// crate documentation).
#[macro_export]
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::write_stdout(::std::format_args!($($arg)*), false)
    };
}

/// Writes a line to stdout like [`println!`]; ends the process quietly (status 0) when the
/// reader has gone, and with an error (status 1) on any other write error.
#[macro_export]
macro_rules! outln {
    () => {
        $crate::write_stdout(::std::format_args!(""), true)
    };
    ($($arg:tt)*) => {
        $crate::write_stdout(::std::format_args!($($arg)*), true)
    };
}

/// What [`out!`] and [`outln!`] call: writes `args` (and a newline) to stdout. Ends the process
/// with status 0 if stdout's reader has gone, with status 1 and a message on stderr on any other
/// write error.
pub fn write_stdout(args: fmt::Arguments<'_>, newline: bool) {
    let mut stdout = io::stdout().lock();
    let written = stdout.write_fmt(args).and_then(|()| {
        if newline {
            stdout.write_all(b"\n")
        } else {
            Ok(())
        }
    });
    if let Err(e) = written {
        drop(stdout);
        if e.kind() == io::ErrorKind::BrokenPipe {
            std::process::exit(0);
        }
        let _ = writeln!(io::stderr(), "error: writing to stdout: {e}");
        std::process::exit(1);
    }
}

/// Whether `error` or one of its causes is a broken pipe (the reader of a pipe went away).
pub fn is_broken_pipe(error: &(dyn StdError + 'static)) -> bool {
    causes(error).any(|e| {
        e.downcast_ref::<io::Error>()
            .is_some_and(|io| io.kind() == io::ErrorKind::BrokenPipe)
    })
}

fn causes<'a>(
    error: &'a (dyn StdError + 'static),
) -> impl Iterator<Item = &'a (dyn StdError + 'static)> {
    std::iter::successors(Some(error), |&e| e.source())
}

/// The one-line report of an error: its message and then each cause whose text the line does
/// not already hold, joined by `": "`.
///
/// Error types that print their source in their own message (`"{path}: {source}"`) and also
/// return it from [`StdError::source`] would otherwise show the same cause twice.
pub fn report(error: &(dyn StdError + 'static)) -> String {
    let mut line = String::new();
    for e in causes(error) {
        let text = e.to_string();
        if text.is_empty() || line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

/// Turns `main`'s result into the process's exit status: `Ok` is 0; an error caused by a broken
/// pipe is 0, silently; any other error prints `error: ` and its [`report`] on stderr and is 1.
///
/// Takes anything that views as a standard error: `anyhow::Error`, `Box<dyn Error + ...>`.
/// Backtraces captured by `anyhow` are not printed (user errors are not bugs); panics are not
/// affected and keep theirs.
pub fn exit<E: AsRef<dyn StdError + Send + Sync + 'static>>(
    result: std::result::Result<(), E>,
) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let e: &(dyn StdError + 'static) = e.as_ref();
            if is_broken_pipe(e) {
                return ExitCode::SUCCESS;
            }
            let _ = writeln!(io::stderr(), "error: {}", report(e));
            ExitCode::FAILURE
        }
    }
}

/// Checks, before any work, that `path` can be written as an output file: its directory exists
/// and is writable, and `path` is not a directory. `arg` names the argument in the error
/// (`--json`). Leaves no file behind: an existing file is opened without truncating, a new one
/// is created and removed.
pub fn check_output_file(arg: &str, path: &Path) -> Result<()> {
    let fail = |reason: String| Error::OutputPath {
        arg: arg.to_owned(),
        path: path.to_path_buf(),
        reason,
    };
    if path.is_dir() {
        return Err(fail("is a directory, expected a file".into()));
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(fail(format!(
            "directory {} does not exist",
            parent.display()
        )));
    }
    if path.exists() {
        std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| fail(format!("cannot be written: {e}")))?;
    } else {
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| fail(format!("cannot be created: {e}")))?;
        std::fs::remove_file(path).map_err(|e| fail(format!("cannot remove the probe: {e}")))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Echoing {
        path: String,
        #[source]
        source: io::Error,
    }

    #[test]
    fn each_cause_is_reported_once() {
        let io = io::Error::new(io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(Echoing {
            path: "x.mcap".into(),
            source: io,
        })
        .context("cannot inspect the recording");
        let line = report(e.as_ref());
        assert_eq!(line, "cannot inspect the recording: x.mcap: no such file");
        assert_eq!(line.matches("no such file").count(), 1);
    }

    #[test]
    fn broken_pipes_are_found_through_context() {
        let pipe = io::Error::new(io::ErrorKind::BrokenPipe, "broken pipe");
        let e = anyhow::Error::new(pipe).context("writing the table");
        assert!(is_broken_pipe(e.as_ref()));
        assert_eq!(exit(Err(e)), ExitCode::SUCCESS);
        let other = anyhow::anyhow!("bad flag").context("parsing");
        assert!(!is_broken_pipe(other.as_ref()));
        assert_eq!(exit(Err(other)), ExitCode::FAILURE);
        assert_eq!(exit::<anyhow::Error>(Ok(())), ExitCode::SUCCESS);
    }

    #[test]
    fn output_files_are_checked_without_leaving_one() {
        let dir = std::env::temp_dir().join(format!("membrane-output-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let new = dir.join("x.json");
        check_output_file("--json", &new).unwrap();
        assert!(!new.exists());
        std::fs::write(&new, "keep").unwrap();
        check_output_file("--json", &new).unwrap();
        assert_eq!(std::fs::read_to_string(&new).unwrap(), "keep");
        let missing = dir.join("no").join("such").join("x.json");
        let e = check_output_file("--json", &missing)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("--json ")
                && e.contains("no/such/x.json")
                && e.contains("does not exist"),
            "{e}"
        );
        let e = check_output_file("--json", &dir).unwrap_err().to_string();
        assert!(e.contains("is a directory"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
