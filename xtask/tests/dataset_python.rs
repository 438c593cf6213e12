//! Interop: Python's `mcap` package reads every message of a dataset that `cargo xtask collect`
//! wrote, with its JSON decoder, and finds the arrays the layout promises.
//! Runs with `MEMBRANE_INTEROP=1` (see `membrane_test_support::interop`).

use membrane_test_support::{Tool, interop};
use std::process::Command;

const SCRIPT: &str = r#"
import base64, json, struct, sys
from collections import Counter
from mcap.reader import make_reader
from mcap.decoder import DecoderFactory

class JsonDecoders(DecoderFactory):
    def decoder_for(self, message_encoding, schema):
        if message_encoding == "json":
            return lambda data: json.loads(data)
        return None

def floats(text, n):
    raw = base64.b64decode(text)
    assert len(raw) == 4 * n, (len(raw), n)
    return struct.unpack("<%df" % n, raw)

counts = Counter()
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[JsonDecoders()])
    for schema, channel, message, body in reader.iter_decoded_messages():
        assert schema.encoding == "jsonschema", schema.encoding
        json.loads(schema.data)
        counts[(channel.topic, schema.name)] += 1
        if schema.name == "membrane.DatasetBlock":
            floats(body["points_tool"], 3 * body["point_count"])
        if schema.name == "membrane.Transition":
            for key in ("t", "t1"):
                s = body[key]
                n = s["pooled_width"] * s["pooled_height"]
                assert n == 500, n
                left = floats(s["pooled_left"], n)
                floats(s["pooled_right"], n)
                assert any(v == v for v in left), "a pooled map with no valid pixel"
                assert len(s["wrench_ft"]) == 6 and len(s["x_world_grasp"]) == 6
            assert set(body["action"]) == {"grasp_width_m", "dy_m", "dz_m", "dphi_rad"}
        if schema.name == "membrane.TransitionGroundTruth":
            assert body["t"] is not None and body["t1"] is not None
    summary = reader.get_summary()
    assert summary.statistics.message_count == sum(counts.values())
for (topic, schema), n in sorted(counts.items()):
    print(f"{topic} {schema} {n}")
"#;

#[test]
fn python_mcap_reads_every_dataset_message() {
    if !interop(
        "python_mcap_reads_every_dataset_message",
        &[Tool::PythonModule("mcap")],
    )
    .unwrap()
    {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dataset.mcap");
    let status = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args([
            "collect",
            "--task",
            "pivoting",
            "--tools",
            "brush",
            "--samples",
            "3",
            "--quiet",
            "--out",
            path.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    assert!(status.success());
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
    for line in [
        "/dataset/transition membrane.Transition 3",
        "/ground_truth/transition membrane.TransitionGroundTruth 3",
        "/dataset/block membrane.DatasetBlock",
        "/dataset/block_end membrane.DatasetBlockEnd",
    ] {
        assert!(stdout.contains(line), "{line:?} missing from:\n{stdout}");
    }
}
