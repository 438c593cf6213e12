//! The pendulum example as a user meets it: quiet on a closed stdout, errors without a
//! backtrace.

use membrane_output::testing::{
    assert_quiet_exit, assert_user_error, example, output_with_closed_stdout,
};
use std::process::Command;

fn command(args: &[&str]) -> Command {
    let mut cmd = Command::new(example("pendulum").unwrap());
    cmd.args(args).env("RUST_BACKTRACE", "1");
    cmd
}

#[test]
fn pendulum_ends_quietly_on_a_closed_stdout() {
    for json in [false, true] {
        let mut args = vec!["--samples", "10", "--steps", "20"];
        if json {
            args.push("--json");
        }
        let out = output_with_closed_stdout(&mut command(&args)).unwrap();
        assert_quiet_exit(&out);
    }
}

#[test]
fn pendulum_reports_a_bad_argument_as_an_error() {
    let out = command(&["--samples", "0"]).output().unwrap();
    assert_user_error(&out, &[]);
}
