//! `membrane inspect` on generated recordings: the `--json` shape, statistics, the table, and a
//! truncated file.

use membrane_core::math::{Pose3, Vector3};
use membrane_core::{CameraInfo, DepthFrame, Wrench, WrenchSample};
use membrane_sensors::record::{Recorder, RecorderOptions};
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
    rec.finish().unwrap();
}

fn membrane(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_membrane"))
        .args(args)
        .output()
        .unwrap()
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
    assert!(text.contains("messages: 12 on 4 channels"), "{text}");
    assert!(text.contains("depth 2x2: valid 75.0 %"), "{text}");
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
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("cut.mcap") && stderr.contains("offset"),
        "{stderr}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let read: u64 = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["messages"].as_u64().unwrap())
        .sum();
    assert!(read > 0 && read < 12, "{read}");

    let missing = membrane(&["inspect", "/nonexistent/x.mcap"]);
    assert!(!missing.status.success());
}
