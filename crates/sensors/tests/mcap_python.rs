//! Interop: Python's `mcap` package (installed by `.ci/setup`) reads every channel we write.
//! Runs with `MEMBRANE_INTEROP=1` (see `membrane_test_support::interop`).

use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_core::{CameraInfo, DepthFrame, GripperAction, Wrench, WrenchSample};
use membrane_sensors::record::schema::JsonSchema;
use membrane_sensors::record::{Recorder, RecorderOptions};
use membrane_test_support::{Tool, interop};
use std::process::Command;

const SCRIPT: &str = r#"
import base64, json, struct, sys
from collections import Counter
from mcap.reader import make_reader

counts = Counter()
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        assert schema.encoding == "jsonschema", schema.encoding
        assert channel.message_encoding == "json", channel.message_encoding
        json.loads(schema.data)
        body = json.loads(message.data)
        counts[(channel.topic, schema.name)] += 1
        if schema.name == "foxglove.RawImage":
            assert body["encoding"] == "32FC1"
            assert body["step"] == 4 * body["width"]
            data = base64.b64decode(body["data"])
            assert len(data) == body["step"] * body["height"]
            px = struct.unpack("<%df" % (len(data) // 4), data)
            assert abs(px[1] - 0.045) < 1e-7, px[1]
            assert px[0] != px[0]  # NaN survives
        if schema.name == "foxglove.PointCloud":
            assert len(base64.b64decode(body["data"])) == body["point_stride"] * 2
        if schema.name == "membrane.WrenchSample":
            assert body["force_n"]["z"] == -3.5
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(counts.values())
for (topic, schema), n in sorted(counts.items()):
    print(f"{topic} {schema} {n}")
"#;

const LABEL: JsonSchema = JsonSchema {
    name: "membrane.test.Label",
    text: r#"{"title": "membrane.test.Label", "type": "object"}"#,
};

#[test]
fn python_mcap_reads_every_channel() {
    if !interop(
        "python_mcap_reads_every_channel",
        &[Tool::PythonModule("mcap")],
    )
    .unwrap()
    {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("interop.mcap");
    let options = RecorderOptions {
        flush_every_messages: 5,
        ..RecorderOptions::default()
    };
    let mut rec = Recorder::create(&path, options).unwrap();
    let info = CameraInfo::pinhole("cam", 3, 2, 10.0);
    rec.camera_info("/cam/camera_info", 0, &info).unwrap();
    for i in 0..4u64 {
        let mut frame =
            DepthFrame::new("cam", 3, 2, vec![f32::NAN, 0.045, 0.05, 0.05, 0.05, 0.05]).unwrap();
        frame.seq = i;
        frame.stamp_host_ns = i * 1000;
        rec.depth_frame("/cam/depth", &frame).unwrap();
        let sample = WrenchSample {
            frame_id: "ft_sensor".into(),
            seq: i,
            stamp_sensor_ns: i,
            stamp_host_ns: i,
            wrench: Wrench::new(Vector3::new(0.0, 0.0, -3.5), Vector3::zeros()),
        };
        rec.wrench("/ft/wrench", &sample).unwrap();
        rec.transform("/tf", i, "world", "grasp", &Pose3::identity())
            .unwrap();
        let pts = [Point3::new(0.0, 0.0, 0.1), Point3::new(0.01, 0.0, 0.1)];
        rec.point_cloud("/points", i, "cam", &pts).unwrap();
        rec.action("/action", i, &GripperAction::new(0.02, 0.0, 0.0, 0.0))
            .unwrap();
        rec.json("/label", &LABEL, i, &serde_json::json!({"i": i}))
            .unwrap();
    }
    rec.finish().unwrap();

    let out = Command::new("python3")
        .arg("-c")
        .arg(SCRIPT)
        .arg(&path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "python mcap failed:\n{}{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let expected = "\
/action membrane.GripperAction 4
/cam/camera_info foxglove.CameraCalibration 1
/cam/depth foxglove.RawImage 4
/ft/wrench membrane.WrenchSample 4
/label membrane.test.Label 4
/points foxglove.PointCloud 4
/tf foxglove.FrameTransform 4
";
    assert_eq!(stdout, expected);
}
