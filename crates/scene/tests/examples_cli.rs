//! `generate_assets` as a user meets it: quiet on a closed stdout (after writing everything),
//! errors without a backtrace.

use membrane_output::testing::{
    assert_quiet_exit, assert_user_error, example, output_with_closed_stdout,
};
use std::process::Command;

#[test]
fn generate_assets_ends_quietly_on_a_closed_stdout() {
    let dir = tempfile::tempdir().unwrap();
    let mut cmd = Command::new(example("generate_assets").unwrap());
    cmd.arg(dir.path()).env("RUST_BACKTRACE", "1");
    let out = output_with_closed_stdout(&mut cmd).unwrap();
    assert_quiet_exit(&out);
    assert!(dir.path().join("urdf/tools").read_dir().unwrap().count() > 0);

    // A file where the output directory should be.
    let file = dir.path().join("file");
    std::fs::write(&file, "").unwrap();
    let out = Command::new(example("generate_assets").unwrap())
        .arg(&file)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    assert_user_error(&out, &[file.to_str().unwrap()]);
}
