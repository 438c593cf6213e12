//! The mechanism itself, end to end in a child process (this test binary re-runs itself with
//! `MEMBRANE_CLI_CHILD` set): `outln!` on a closed stdout exits 0 quietly, `exit` reports an
//! error in one line without a backtrace under `RUST_BACKTRACE=1`, and a panic keeps its
//! backtrace. A harness-less test (`harness = false`) so the child prints nothing else.

use membrane_output::outln;
use membrane_output::testing::{assert_quiet_exit, assert_user_error, output_with_closed_stdout};
use std::process::{Command, ExitCode};

fn child(mode: &str) -> ExitCode {
    match mode {
        "print" => {
            for i in 0..100_000 {
                outln!("line {i}");
            }
            // Reached only if stdout was not closed.
            ExitCode::from(3)
        }
        "error" => membrane_output::exit(
            std::fs::read("/no/such/file")
                .map(drop)
                .map_err(|e| anyhow::Error::new(e).context("reading /no/such/file")),
        ),
        "pipe-error" => membrane_output::exit(Err(anyhow::Error::new(std::io::Error::from(
            std::io::ErrorKind::BrokenPipe,
        ))
        .context("writing the table"))),
        _ => panic!("a bug"),
    }
}

fn run(mode: &str) -> Command {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.env("MEMBRANE_CLI_CHILD", mode)
        .env("RUST_BACKTRACE", "1");
    cmd
}

fn main() -> ExitCode {
    if let Ok(mode) = std::env::var("MEMBRANE_CLI_CHILD") {
        return child(&mode);
    }
    let out = output_with_closed_stdout(&mut run("print")).unwrap();
    assert_quiet_exit(&out);
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let out = output_with_closed_stdout(&mut run("pipe-error")).unwrap();
    assert_quiet_exit(&out);
    assert!(out.stderr.is_empty());

    let out = run("error").output().unwrap();
    assert_user_error(
        &out,
        &["reading /no/such/file", "No such file or directory"],
    );

    let out = run("panic").output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(101), "{stderr}");
    assert!(
        stderr.contains("panicked") && stderr.contains("a bug") && stderr.contains("backtrace"),
        "{stderr}"
    );
    println!("closed_stdout: 4 checks passed");
    ExitCode::SUCCESS
}
