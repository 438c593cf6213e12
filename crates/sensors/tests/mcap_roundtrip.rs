//! MCAP round trip through the recorder and the validating reader, truncated files, and a
//! recorder that dies without finishing.

use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_core::{CameraInfo, DepthFrame, Error, GripperAction, Wrench, WrenchSample};
use membrane_sensors::record::schema::{self, JsonSchema};
use membrane_sensors::record::{ChannelKind, McapReader, Recorder, RecorderOptions, decode};

const LABEL: JsonSchema = JsonSchema {
    name: "membrane.test.Label",
    text: r#"{"title": "membrane.test.Label", "type": "object", "properties": {"tool": {"type": "string"}}}"#,
};

fn frame(seq: u64) -> DepthFrame {
    let (w, h) = (7, 5);
    let depth: Vec<f32> = (0..w * h)
        .map(|i| {
            if i % 6 == 0 {
                f32::NAN
            } else {
                0.04 + 1e-4 * (i as f32 + seq as f32)
            }
        })
        .collect();
    let mut f = DepthFrame::new("bubble_left_optical", w, h, depth).unwrap();
    f.seq = seq;
    f.stamp_sensor_ns = 1_000 + seq * 33_000_000;
    f.stamp_host_ns = 2_000 + seq * 33_000_000;
    f
}

fn wrench(seq: u64) -> WrenchSample {
    WrenchSample {
        frame_id: "ft_sensor".into(),
        seq,
        stamp_sensor_ns: seq * 1_000_000,
        stamp_host_ns: 5 + seq * 1_000_000,
        wrench: Wrench::new(
            Vector3::new(0.1 * seq as f64, -1.0, 9.81),
            Vector3::new(0.0, 0.02, -0.003 * seq as f64),
        ),
    }
}

/// Writes `n` rounds of every channel kind; returns the file's bytes.
fn record_all(n: u64, options: RecorderOptions) -> Vec<u8> {
    let mut rec = Recorder::new("mem", std::io::Cursor::new(Vec::new()), options).unwrap();
    let info = CameraInfo::pinhole("bubble_left_optical", 7, 5, 20.0);
    rec.camera_info("/bubble_left/camera_info", 0, &info)
        .unwrap();
    for i in 0..n {
        let mut f = frame(i);
        if i == 1 {
            f.noise_m = Some(vec![0.001; 35]);
        }
        rec.depth_frame("/bubble_left/depth", &f).unwrap();
        rec.wrench("/ft/wrench", &wrench(i)).unwrap();
        let pose = Pose3::new(Vector3::new(0.0, 0.01 * i as f64, 0.2), Vector3::x() * 0.1);
        rec.transform("/tf/grasp", i * 10, "world", "grasp", &pose)
            .unwrap();
        rec.point_cloud("/imprint", i * 10, "grasp", &[Point3::new(0.0, 1.0, 2.0)])
            .unwrap();
        rec.action(
            "/action",
            i * 10,
            &GripperAction::new(0.02, 0.001, 0.0, 0.01),
        )
        .unwrap();
        rec.json(
            "/label",
            &LABEL,
            i * 10,
            &serde_json::json!({"tool": "marker"}),
        )
        .unwrap();
    }
    rec.finish().unwrap().into_inner()
}

#[test]
fn every_channel_round_trips() {
    let bytes = record_all(3, RecorderOptions::default());
    let msgs: Vec<_> = McapReader::from_bytes("all.mcap", bytes)
        .collect::<Result<_, _>>()
        .unwrap();
    // 1 camera info + 3 rounds of 6 + one noise plane.
    assert_eq!(msgs.len(), 1 + 3 * 6 + 1);

    let on = |topic: &'static str| msgs.iter().filter(move |m| m.channel.topic == topic);
    for (i, m) in on("/bubble_left/depth").enumerate() {
        assert_eq!(ChannelKind::of(&m.channel), ChannelKind::Depth);
        assert_eq!(m.channel.schema_name(), "foxglove.RawImage");
        let got = decode::depth_frame(m, i as u64).unwrap();
        let want = frame(i as u64);
        assert_eq!(
            (got.frame_id.as_str(), got.seq, got.width, got.height),
            (want.frame_id.as_str(), want.seq, want.width, want.height)
        );
        assert_eq!(got.stamp_sensor_ns, want.stamp_sensor_ns);
        assert_eq!(got.stamp_host_ns, want.stamp_host_ns);
        for (a, b) in got.depth_m.iter().zip(&want.depth_m) {
            assert!(a == b || (a.is_nan() && b.is_nan()), "{a} vs {b}");
        }
    }
    let noise: Vec<_> = on("/bubble_left/depth/noise").collect();
    assert_eq!(noise.len(), 1);
    assert_eq!(
        decode::depth_frame(noise[0], 0).unwrap().depth_m,
        vec![0.001; 35]
    );

    for (i, m) in on("/ft/wrench").enumerate() {
        assert_eq!(ChannelKind::of(&m.channel), ChannelKind::Wrench);
        assert_eq!(
            decode::wrench_sample(m, i as u64).unwrap(),
            wrench(i as u64)
        );
    }
    let info = on("/bubble_left/camera_info").next().unwrap();
    assert_eq!(ChannelKind::of(&info.channel), ChannelKind::CameraInfo);
    assert_eq!(
        decode::camera_info(info, 0).unwrap(),
        CameraInfo::pinhole("bubble_left_optical", 7, 5, 20.0)
    );
    for (i, m) in on("/tf/grasp").enumerate() {
        let t = decode::transform(m, i as u64).unwrap();
        let want = Pose3::new(Vector3::new(0.0, 0.01 * i as f64, 0.2), Vector3::x() * 0.1);
        assert_eq!(
            (t.parent_frame_id.as_str(), t.child_frame_id.as_str()),
            ("world", "grasp")
        );
        assert!((t.pose.translation.vector - want.translation.vector).norm() < 1e-12);
        assert!(t.pose.rotation.angle_to(&want.rotation) < 1e-9);
    }
    let cloud: schema::PointCloudMsg =
        serde_json::from_slice(&on("/imprint").next().unwrap().data).unwrap();
    let data = {
        use base64::Engine as _;
        base64::engine::general_purpose::STANDARD
            .decode(&cloud.data)
            .unwrap()
    };
    assert_eq!(data.len(), 12);
    assert_eq!(f32::from_le_bytes(data[8..12].try_into().unwrap()), 2.0);
    let action: schema::GripperActionMsg =
        serde_json::from_slice(&on("/action").next().unwrap().data).unwrap();
    assert_eq!(action.grasp_width_m, 0.02);
    assert_eq!(on("/label").count(), 3);
}

#[test]
fn recorder_refuses_what_it_cannot_write() {
    let mut rec = Recorder::new(
        "mem",
        std::io::Cursor::new(Vec::new()),
        RecorderOptions::default(),
    )
    .unwrap();
    let mut bad = wrench(0);
    bad.wrench.force_n.x = f64::NAN;
    assert!(matches!(
        rec.wrench("/ft", &bad),
        Err(Error::InvalidParameter { .. })
    ));
    let mut f = frame(0);
    f.depth_m.pop();
    assert!(matches!(
        rec.depth_frame("/d", &f),
        Err(Error::SizeMismatch { .. })
    ));
    // A topic keeps its schema.
    rec.wrench("/ft", &wrench(0)).unwrap();
    assert!(rec.depth_frame("/ft", &frame(0)).is_err());
}

/// Message offsets are not known from outside, so check the contract directly: every cut
/// yields a prefix of the messages, then exactly one error naming the file and an offset
/// within the file.
#[test]
fn truncated_files_yield_a_prefix_then_an_error() {
    let options = RecorderOptions {
        flush_every_messages: 4,
        ..RecorderOptions::default()
    };
    let full = record_all(6, options);
    let all: Vec<_> = McapReader::from_bytes("full", full.clone())
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
    let mut max_prefix_seen = 0;
    for cut in (0..full.len())
        .step_by(37)
        .chain([full.len() - 1, full.len() - 8])
    {
        let mut ok = Vec::new();
        let mut errors = Vec::new();
        for item in McapReader::from_bytes("cut.mcap", full[..cut].to_vec()) {
            match item {
                Ok(m) => ok.push(m),
                Err(e) => errors.push(e),
            }
        }
        assert_eq!(errors.len(), 1, "cut at {cut}");
        match &errors[0] {
            Error::Recording { path, offset, .. } => {
                assert_eq!(path, "cut.mcap");
                assert!(*offset <= cut as u64, "offset {offset} past cut {cut}");
            }
            other => panic!("cut at {cut}: unexpected error {other}"),
        }
        assert!(errors[0].to_string().contains("cut.mcap"));
        assert!(ok.len() <= all.len());
        assert_eq!(ok[..], all[..ok.len()], "cut at {cut}: not a prefix");
        max_prefix_seen = max_prefix_seen.max(ok.len());
    }
    // Periodic flushing leaves most of the messages readable from a cut near the end.
    assert!(
        max_prefix_seen + 4 >= all.len(),
        "{max_prefix_seen} of {}",
        all.len()
    );
}

/// A recorder that never finishes (the process was killed) leaves the file readable up to its
/// last flush.
#[test]
fn killed_recorder_leaves_a_readable_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let options = RecorderOptions {
        flush_every_messages: 10,
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::create(&path, options).unwrap();
    for i in 0..25 {
        rec.wrench("/ft/wrench", &wrench(i)).unwrap();
    }
    // Skip mcap's Drop, which would finish the file: this is what SIGKILL does.
    std::mem::forget(rec);

    let mut samples = Vec::new();
    let mut error = None;
    for item in McapReader::open(&path).unwrap() {
        match item {
            Ok(m) => samples.push(decode::wrench_sample(&m, samples.len() as u64).unwrap()),
            Err(e) => error = Some(e),
        }
    }
    assert_eq!(samples.len(), 20, "two flushes of 10");
    assert_eq!(samples[19], wrench(19));
    let error = error
        .expect("an unfinished file ends with an error")
        .to_string();
    assert!(error.contains("killed.mcap"), "{error}");
    assert!(error.contains("truncated"), "{error}");
}

#[test]
fn time_based_flush_bounds_the_loss() {
    let options = RecorderOptions {
        flush_every_messages: u64::MAX,
        flush_every_ns: 5_000_000,
        ..RecorderOptions::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("timed.mcap");
    let mut rec = Recorder::create(&path, options).unwrap();
    for i in 0..23 {
        rec.wrench("/ft/wrench", &wrench(i)).unwrap();
    }
    std::mem::forget(rec);
    let n = McapReader::open(&path)
        .unwrap()
        .filter(|m| m.is_ok())
        .count();
    // Samples are 1 ms apart: flushes after 6, 11, 16, 21 samples.
    assert_eq!(n, 21);
}

/// Our own replay: a NaN frame is an error naming channel and index, the stream goes on, a
/// frame of another size is refused, and the end is `EndOfStream`.
#[test]
fn replay_reports_bad_frames_and_goes_on() {
    use membrane_core::DepthCamera;
    use membrane_sensors::record::ReplayCamera;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("replay.mcap");
    let mut rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
    rec.camera_info(
        "/c",
        0,
        &CameraInfo::pinhole("bubble_left_optical", 7, 5, 20.0),
    )
    .unwrap();
    rec.depth_frame("/d", &frame(0)).unwrap();
    let mut nan = frame(1);
    nan.depth_m.fill(f32::NAN);
    rec.depth_frame("/d", &nan).unwrap();
    let small = DepthFrame::new("bubble_left_optical", 2, 2, vec![0.05; 4]).unwrap();
    rec.depth_frame("/d", &small).unwrap();
    rec.depth_frame("/d", &frame(3)).unwrap();
    rec.finish().unwrap();

    let mut cam = ReplayCamera::open(&path, "/d").unwrap();
    assert_eq!(cam.camera_info().width, 7);
    assert_eq!(cam.capture().unwrap().seq, 0);
    let err = cam.capture().unwrap_err().to_string();
    assert!(
        err.contains("channel /d, message 1") && err.contains("no valid pixel"),
        "{err}"
    );
    let err = cam.capture().unwrap_err().to_string();
    assert!(
        err.contains("channel /d, message 2") && err.contains("2x2"),
        "{err}"
    );
    assert_eq!(cam.capture().unwrap().seq, 3);
    assert!(matches!(cam.capture(), Err(Error::EndOfStream { .. })));
}
