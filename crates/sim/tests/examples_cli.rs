//! The simulator's examples as a user meets them: quiet on a closed stdout, errors that name
//! the argument and carry no backtrace.

use membrane_output::testing::{
    assert_quiet_exit, assert_user_error, example, output_with_closed_stdout,
};
use std::process::Command;

#[test]
fn calibrate_ends_quietly_on_a_closed_stdout() {
    let mut cmd = Command::new(example("calibrate").unwrap());
    cmd.env("RUST_BACKTRACE", "1");
    let out = output_with_closed_stdout(&mut cmd).unwrap();
    assert_quiet_exit(&out);
}

#[test]
fn calibrate_names_a_bad_argument() {
    let out = Command::new(example("calibrate").unwrap())
        .arg("fine")
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    assert_user_error(&out, &["\"fine\""]);
}
