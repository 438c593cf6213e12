//! `membrane inspect` on generated recordings: the `--json` shape, statistics, the table, a
//! truncated file, files that are not MCAP, missing files, a closed stdout.

use membrane_core::math::{Pose3, Vector3};
use membrane_core::{CameraInfo, DepthFrame, Wrench, WrenchSample};
use membrane_output::testing::{assert_quiet_exit, assert_user_error, output_with_closed_stdout};
use membrane_sensors::record::{JsonSchema, Recorder, RecorderOptions};
use std::path::Path;
use std::process::Command;

fn write_log(path: &Path) {
    let options = RecorderOptions {
        flush_every_messages: 4,
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::create(path, options).unwrap();
    rec.camera_info(
        "/cam/camera_info",
        1_000,
        &CameraInfo::pinhole("cam", 2, 2, 10.0),
    )
    .unwrap();
    for i in 0..5u64 {
        let mut frame = DepthFrame::new("cam", 2, 2, vec![0.04, 0.05, f32::NAN, 0.06]).unwrap();
        frame.seq = i;
        frame.stamp_host_ns = 1_000 + i * 100;
        rec.depth_frame("/cam/depth", &frame).unwrap();
        let sample = WrenchSample {
            frame_id: "ft_sensor".into(),
            seq: i,
            stamp_sensor_ns: 0,
            stamp_host_ns: 1_050 + i * 100,
            wrench: Wrench::new(Vector3::new(3.0, 0.0, 4.0), Vector3::new(0.0, 0.5, 0.0)),
        };
        rec.wrench("/ft/wrench", &sample).unwrap();
    }
    rec.transform("/tf", 2_000, "world", "grasp", &Pose3::identity())
        .unwrap();
    // A schema name as long as the ROS 2 ones (`geometry_msgs/msg/WrenchStamped`).
    let schema = JsonSchema {
        name: LONG_SCHEMA,
        text: r#"{"type": "object"}"#,
    };
    rec.json("/label", &schema, 2_000, &serde_json::json!({"episode": 1}))
        .unwrap();
    rec.finish().unwrap();
}

const LONG_SCHEMA: &str = "membrane_test_msgs/msg/VeryLongSchemaNameStamped";

fn command(args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_membrane"));
    // As on a developer's machine: user errors must still print no backtrace.
    cmd.args(args).env("RUST_BACKTRACE", "1");
    cmd
}

fn membrane(args: &[&str]) -> std::process::Output {
    command(args).output().unwrap()
}

#[test]
fn json_output_has_the_documented_shape() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.mcap");
    write_log(&path);
    let out = membrane(&["inspect", path.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
    keys.sort();
    assert_eq!(keys, ["channels", "end_ns", "start_ns"]);
    assert!(v.get("error").is_none());
    assert_eq!(v["start_ns"], 1_000);
    assert_eq!(v["end_ns"], 2_000);
    let channels = v["channels"].as_array().unwrap();
    let row = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("no {topic}"))
    };
    for (topic, schema, kind, n) in [
        (
            "/cam/camera_info",
            "foxglove.CameraCalibration",
            "camera_info",
            1,
        ),
        ("/cam/depth", "foxglove.RawImage", "depth", 5),
        ("/ft/wrench", "membrane.WrenchSample", "wrench", 5),
        ("/tf", "foxglove.FrameTransform", "transform", 1),
    ] {
        let c = row(topic);
        for key in ["topic", "schema", "encoding", "messages", "decoded", "kind"] {
            assert!(c.get(key).is_some(), "{topic} lacks {key}");
        }
        assert_eq!(c["schema"], schema);
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["kind"], kind);
        assert_eq!(c["messages"], n);
        assert_eq!(c["decoded"], n);
    }
    let depth = &row("/cam/depth")["depth"];
    assert_eq!(depth["valid_fraction_mean"], 0.75);
    assert!((depth["depth_min_m"].as_f64().unwrap() - 0.04).abs() < 1e-7);
    assert!((depth["depth_max_m"].as_f64().unwrap() - 0.06).abs() < 1e-7);
    let wrench = &row("/ft/wrench")["wrench"];
    assert_eq!(wrench["force_norm_max_n"], 5.0);
    assert_eq!(wrench["torque_norm_mean_nm"], 0.5);

    let table = membrane(&["inspect", path.to_str().unwrap()]);
    assert!(table.status.success());
    let text = String::from_utf8(table.stdout).unwrap();
    assert!(text.contains("messages: 13 on 5 channels"), "{text}");
    assert!(text.contains("depth 2x2: valid 75.0 %"), "{text}");
}

#[test]
fn table_columns_fit_their_content() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.mcap");
    write_log(&path);
    let out = membrane(&["inspect", path.to_str().unwrap()]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let header = lines.iter().position(|l| l.starts_with("topic")).unwrap();
    // Each column starts at the same character in the header and every row: the long schema
    // name pushes the columns after it right instead of overflowing into them.
    let start = |line: &str, col: &str| line.find(col).unwrap();
    let encoding_at = start(lines[header], "encoding");
    let row = lines.iter().find(|l| l.starts_with("/label")).unwrap();
    assert!(row.contains(LONG_SCHEMA), "{text}");
    assert!(
        encoding_at >= start(row, LONG_SCHEMA) + LONG_SCHEMA.len() + 2,
        "{text}"
    );
    assert_eq!(start(row, " json") + 1, encoding_at, "{text}");
    for l in &lines[header + 1..] {
        if !l.starts_with("    ") {
            assert_eq!(l.len(), lines[header].len(), "{text}");
        }
    }
}

#[test]
fn a_closed_stdout_ends_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.mcap");
    write_log(&path);
    for json in [false, true] {
        let mut args = vec!["inspect", path.to_str().unwrap()];
        if json {
            args.push("--json");
        }
        let out = output_with_closed_stdout(&mut command(&args)).unwrap();
        assert_quiet_exit(&out);
    }
    let out = output_with_closed_stdout(&mut command(&["version"])).unwrap();
    assert_quiet_exit(&out);
}

#[test]
fn other_files_are_not_mcap_files() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "not a recording\n").unwrap();
    let random = dir.path().join("random.bin");
    std::fs::write(
        &random,
        (0..4096u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    for (path, what) in [
        (&text, "is not an MCAP file"),
        (&random, "is not an MCAP file"),
        (&empty, "is empty, not an MCAP file"),
    ] {
        for json in [false, true] {
            let mut args = vec!["inspect", path.to_str().unwrap()];
            if json {
                args.push("--json");
            }
            let out = membrane(&args);
            assert_user_error(&out, &[path.to_str().unwrap(), what]);
            // Nothing on stdout: no empty table, no JSON.
            assert!(
                out.stdout.is_empty(),
                "{}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
    }
}

#[test]
fn a_missing_file_prints_its_cause_once() {
    let out = membrane(&["inspect", "/nonexistent/x.mcap"]);
    assert_user_error(&out, &["/nonexistent/x.mcap"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches("No such file or directory").count(),
        1,
        "{stderr}"
    );
}

#[test]
fn truncated_file_reports_what_it_read_then_fails() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.mcap");
    write_log(&path);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    // Cut inside the last chunk: walk the top-level records (opcode u8, length u64 LE, body).
    let (mut pos, mut last_chunk) = (8, 0);
    while pos + 9 <= bytes.len() {
        if bytes[pos] == 0x06 {
            last_chunk = pos;
        }
        pos += 9 + u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
    }
    assert!(last_chunk > 0);
    std::fs::write(&cut, &bytes[..last_chunk + 20]).unwrap();
    let out = membrane(&["inspect", cut.to_str().unwrap(), "--json"]);
    assert_user_error(&out, &["cut.mcap", "offset", "damaged"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let read: u64 = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["messages"].as_u64().unwrap())
        .sum();
    assert!(read > 0 && read < 13, "{read}");
    // The damage is in the JSON too: message, byte offset (inside the cut chunk), messages read.
    let error = &v["error"];
    assert!(
        error["message"].as_str().unwrap().contains("cut.mcap"),
        "{v}"
    );
    let offset = error["byte_offset"].as_u64().unwrap();
    assert!(
        offset >= last_chunk as u64 && offset <= last_chunk as u64 + 20,
        "{v}"
    );
    assert_eq!(error["messages_recovered"], read);

    let table = membrane(&["inspect", cut.to_str().unwrap()]);
    assert_user_error(&table, &["cut.mcap", "offset"]);
    let text = String::from_utf8(table.stdout).unwrap();
    assert!(text.contains(&format!("messages: {read} on")), "{text}");
}

#[test]
fn record_sim_writes_a_sample_that_inspect_reads() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sample.mcap");
    let p = path.to_str().unwrap();
    let out = membrane(&["record-sim", p, "--steps", "1"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&membrane(&["inspect", p, "--json"]).stdout).unwrap();
    let count = |topic: &str| {
        v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == topic)
            .map(|c| {
                (
                    c["messages"].as_u64().unwrap(),
                    c["decoded"].as_u64().unwrap(),
                )
            })
    };
    assert_eq!(count("/bubble_left/depth"), Some((2, 2)), "{v}");
    assert_eq!(count("/bubble_right/depth"), Some((2, 2)), "{v}");
    assert_eq!(count("/wrist_ft/wrench"), Some((2, 2)), "{v}");
    assert_eq!(count("/action"), Some((1, 1)), "{v}");

    let out = membrane(&["record-sim", "/no/such/dir/x.mcap"]);
    assert_user_error(&out, &["/no/such/dir/x.mcap", "does not exist"]);
    let out = membrane(&["record-sim", p, "--tool", "no_such_tool"]);
    assert_user_error(&out, &["no_such_tool"]);
}
