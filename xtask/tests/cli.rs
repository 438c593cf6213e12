//! `cargo xtask` as a user meets it: quiet on a closed stdout, user errors in one line without
//! a backtrace.

use membrane_output::testing::{assert_quiet_exit, assert_user_error, output_with_closed_stdout};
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

/// Every message of a recording with its header fields, for comparing files.
fn messages(path: &std::path::Path) -> Vec<(String, u64, u64, u32, Vec<u8>)> {
    membrane_sensors::record::McapReader::open(path)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                m.log_time_ns,
                m.publish_time_ns,
                m.sequence,
                m.data,
            )
        })
        .collect()
}

/// Ground-truth messages (one per sample) readable in a file being written.
fn samples_on_disk(path: &std::path::Path) -> usize {
    let Ok(reader) = membrane_sensors::record::McapReader::open(path) else {
        return 0;
    };
    reader
        .map_while(Result::ok)
        .filter(|m| m.channel.topic == membrane_sensors::record::dataset::GROUND_TRUTH)
        .count()
}

#[test]
fn a_run_killed_with_sigkill_resumes_to_the_uninterrupted_file() {
    let dir = tempfile::tempdir().unwrap();
    let common = [
        "collect",
        "--task",
        "drawing",
        "--tools",
        "hex_marker,sharpie_fine",
        "--samples",
        "8",
        "--seed",
        "5",
        // One sample per block: every block is flushed as it ends, so a kill finds some on disk.
        "--block-samples",
        "1",
        "--quiet",
    ];
    let full = dir.path().join("full.mcap");
    let status = xtask(&common)
        .args(["--out", full.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let expected = messages(&full);

    let killed = dir.path().join("killed.mcap");
    let mut child = xtask(&common)
        .args(["--out", killed.to_str().unwrap()])
        .spawn()
        .unwrap();
    // Kill it once some samples are on disk and before it ends.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(600);
    let mut on_disk = 0;
    while std::time::Instant::now() < deadline {
        on_disk = samples_on_disk(&killed);
        if on_disk >= 2 || child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // `Child::kill` is SIGKILL on Unix: no destructor, no final flush.
    let finished_first = child.try_wait().unwrap().is_some();
    child.kill().ok();
    child.wait().unwrap();
    assert!(
        !finished_first,
        "the run ended before it could be killed ({on_disk} samples seen)"
    );
    let left = samples_on_disk(&killed);
    assert!((2..8).contains(&left), "{left} samples left by the kill");

    let status = xtask(&common)
        .args(["--out", killed.to_str().unwrap(), "--resume"])
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(
        messages(&killed),
        expected,
        "resumed after {left} samples, the file differs from one run"
    );
}
