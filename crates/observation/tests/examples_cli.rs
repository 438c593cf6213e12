//! The examples as a user meets them: quiet on a closed stdout, arguments and output paths
//! checked before any work, errors that name the argument or file and carry no backtrace.

use membrane_output::testing::{
    assert_quiet_exit, assert_user_error, example, output_with_closed_stdout,
};
use std::path::Path;
use std::process::{Command, Output};

fn command(name: &str, args: &[&str]) -> Command {
    let mut cmd = Command::new(example(name).unwrap());
    cmd.args(args).env("RUST_BACKTRACE", "1");
    cmd
}

fn run(name: &str, args: &[&str]) -> Output {
    command(name, args).output().unwrap()
}

/// A square grid of `n x n` points 1 mm apart in the plane z = `z_m`.
fn write_grid(path: &Path, n: usize, z_m: f64) {
    let mut text = String::from("# x y z\n");
    for i in 0..n {
        for j in 0..n {
            text += &format!("{} {} {z_m}\n", i as f64 * 1e-3, j as f64 * 1e-3);
        }
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn accuracy_checks_its_arguments_before_work() {
    let out = run("accuracy", &["--poses", "0"]);
    assert_user_error(&out, &["--poses"]);
    // The table header is the first thing the evaluation prints: nothing on stdout means it
    // failed before starting.
    assert!(out.stdout.is_empty());
    let out = run(
        "accuracy",
        &["--poses", "1", "--json", "/no/such/dir/x.json"],
    );
    assert_user_error(&out, &["--json", "/no/such/dir/x.json", "does not exist"]);
    assert!(out.stdout.is_empty());
}

#[test]
fn accuracy_ends_quietly_on_a_closed_stdout() {
    let out = output_with_closed_stdout(&mut command("accuracy", &["--poses", "1", "--synthetic"]))
        .unwrap();
    assert_quiet_exit(&out);
}

#[test]
fn icp_registers_reports_and_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.xyz"), dir.path().join("b.xyz"));
    write_grid(&a, 6, 0.0);
    write_grid(&b, 6, 0.002);
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let ok = run("icp", &["--source", a, "--target", b, "--json"]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&ok.stdout).unwrap();
    assert!(
        (v["transform"][2][3].as_f64().unwrap() - 0.002).abs() < 1e-6,
        "{v}"
    );

    let out =
        output_with_closed_stdout(&mut command("icp", &["--source", a, "--target", b])).unwrap();
    assert_quiet_exit(&out);

    // The planes are 2 mm apart: no pair within 0.1 um.
    let out = run(
        "icp",
        &["--source", a, "--target", b, "--max-correspondence", "1e-7"],
    );
    assert_user_error(&out, &["0 of 36 points within", "--max-correspondence"]);
    assert!(out.stdout.is_empty());
    let out = run(
        "icp",
        &["--source", a, "--target", b, "--max-correspondence=-1"],
    );
    assert_user_error(&out, &["--max-correspondence"]);

    let one = dir.path().join("one.xyz");
    std::fs::write(&one, "0 0 0\n").unwrap();
    let one = one.to_str().unwrap();
    for (source, target) in [(one, b), (a, one)] {
        let out = run("icp", &["--source", source, "--target", target]);
        assert_user_error(&out, &[one, "at least 3"]);
    }
}

#[test]
fn speed_checks_its_arguments() {
    assert_user_error(&run("speed", &["--batches", "0"]), &["--batches"]);
}
