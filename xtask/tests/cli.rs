//! `cargo xtask` as a user meets it: quiet on a closed stdout, user errors in one line without
//! a backtrace.

use membrane_cli::testing::{assert_quiet_exit, assert_user_error, output_with_closed_stdout};
use std::process::Command;

fn xtask(args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_xtask"));
    cmd.args(args).env("RUST_BACKTRACE", "1");
    cmd
}

#[test]
fn help_ends_quietly_on_a_closed_stdout() {
    let out = output_with_closed_stdout(&mut xtask(&["--help"])).unwrap();
    assert_quiet_exit(&out);
}

#[test]
fn an_unwritable_output_directory_is_a_user_error() {
    let dir = std::env::temp_dir().join(format!("xtask-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("a-file");
    std::fs::write(&file, "").unwrap();
    let out_dir = file.join("out");
    let out = xtask(&["compare-sensors", "--out", out_dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert_user_error(&out, &["--out", out_dir.to_str().unwrap()]);
    std::fs::remove_dir_all(&dir).unwrap();
}
