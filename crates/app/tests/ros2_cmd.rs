//! `membrane ros2 sim-bridge --duration` serving the simulated world on loopback, and
//! `membrane ros2 record --duration` recording it into an MCAP file that `membrane inspect`
//! reads; `membrane ros2 topics` lists what the bridge publishes; a recording in which a
//! configured stream stays silent fails naming it and keeps what the others delivered;
//! `membrane ros2 check` finds every stream of the bridge healthy and names a silent one.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn membrane() -> Command {
    Command::new(env!("CARGO_BIN_EXE_membrane"))
}

/// A finished command's status, stdout and stderr, for assertion messages.
fn report(what: &str, out: &std::process::Output) -> String {
    format!(
        "{what}: {}\n--- stdout\n{}--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// `out` failed with `named` in its stderr and without `live` (a stream that was not silent).
fn fails_naming(what: &str, out: &std::process::Output, named: &str, live: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{}", report(what, out));
    assert!(
        stderr.contains(named),
        "{named} not named: {}",
        report(what, out)
    );
    assert!(
        !stderr.contains(live),
        "a live stream named as faulty: {}",
        report(what, out)
    );
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn sim_bridge_and_record_on_loopback_give_a_readable_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live.mcap");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut bridge = membrane()
        .args(["ros2", "sim-bridge", "--listen", &endpoint, "--domain", "7"])
        .args(["--duration", "25", "--camera-hz", "20", "--state-hz", "200"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The bridge prints its session line once the world is built and the session is open
    // (listening). The rest of its stderr is drained so that it never blocks on a full pipe.
    let mut stderr = BufReader::new(bridge.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    assert!(line.starts_with("zenoh: peer session"), "{line}");
    assert!(line.contains(&endpoint), "{line}");
    std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));

    let topics = membrane()
        .args(["ros2", "topics", "--connect", &endpoint, "--domain", "7"])
        .args(["--duration", "1"])
        .output()
        .unwrap();
    let listing = String::from_utf8_lossy(&topics.stdout);
    assert!(topics.status.success(), "{}", report("topics", &topics));
    for (topic, ty) in [
        ("/pico_flexx_left/image_depth", "sensor_msgs/msg/Image"),
        ("/netft_data", "geometry_msgs/msg/WrenchStamped"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
    ] {
        assert!(
            listing.lines().any(|l| l.contains(topic) && l.contains(ty)),
            "{topic} {ty} missing from {}",
            report("topics", &topics)
        );
    }

    let started = Instant::now();
    let record = membrane()
        .args(["ros2", "record", "--connect", &endpoint, "--domain", "7"])
        .args(["--duration", "2", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&record.stdout);
    assert!(record.status.success(), "{}", report("record", &record));
    assert!(started.elapsed() < Duration::from_secs(8));
    assert!(text.starts_with("recorded "), "{text}");

    let inspect = membrane()
        .args(["inspect", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(inspect.status.success(), "{}", report("inspect", &inspect));
    let v: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    let channels = v["channels"].as_array().unwrap();
    let messages = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .map(|c| {
                assert_eq!(c["messages"], c["decoded"], "{topic}");
                c["messages"].as_u64().unwrap()
            })
            .unwrap_or(0)
    };
    for topic in [
        "/bubble_left/depth",
        "/bubble_right/depth",
        "/wrist_ft/wrench",
        "/bubble_left/camera_info",
    ] {
        assert!(messages(topic) > 0, "{topic}: {channels:?}");
    }
    assert!(messages("/wrist_ft/wrench") > messages("/bubble_left/depth"));

    // A wrench topic that nobody publishes: the recording fails naming it, and the file holds
    // what the other streams delivered.
    let config = dir.path().join("ros2.toml");
    std::fs::write(&config, "[wrench]\ntopic = \"/netft_elsewhere\"\n").unwrap();
    let partial = dir.path().join("partial.mcap");
    let record_missing = |extra: &[&str]| {
        membrane()
            .args(["ros2", "record", "--connect", &endpoint, "--domain", "7"])
            .args(["--ros2-config", config.to_str().unwrap()])
            .args(["--duration", "1", "--out", partial.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap()
    };
    fails_naming(
        "record",
        &record_missing(&[]),
        "delivered nothing for the whole recording: /netft_elsewhere",
        "/pico_flexx_left/image_depth",
    );
    let inspect = membrane()
        .args(["inspect", partial.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(inspect.status.success(), "{}", report("inspect", &inspect));
    let v: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    let kept = v["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/bubble_left/depth")
        .map_or(0, |c| c["messages"].as_u64().unwrap());
    assert!(kept > 0, "the partial recording lost the depth frames: {v}");
    // On purpose: the same recording without the wrench succeeds.
    let allowed = record_missing(&["--allow-missing", "/netft_elsewhere"]);
    assert!(allowed.status.success(), "{}", report("record", &allowed));
    // The pre-flight check: every stream of the bridge healthy; with the wrench topic nobody
    // publishes, a fault naming it.
    let check = |extra: &[&str]| {
        membrane()
            .args(["ros2", "check", "--connect", &endpoint, "--domain", "7"])
            .args(["--duration", "1"])
            .args(extra)
            .output()
            .unwrap()
    };
    let healthy = check(&[]);
    let text = String::from_utf8_lossy(&healthy.stdout);
    assert!(healthy.status.success(), "{}", report("check", &healthy));
    assert!(text.contains("all 7 streams healthy"), "{text}");
    assert!(text.contains("robot: grasp at ["), "{text}");
    assert!(text.contains("gripper: width "), "{text}");
    fails_naming(
        "check",
        &check(&["--ros2-config", config.to_str().unwrap()]),
        "/netft_elsewhere: delivered nothing",
        "/pico_flexx_left/image_depth:",
    );
    // A typo in --allow-missing is an error naming it.
    let typo = record_missing(&["--allow-missing", "/netft_elswhere"]);
    assert!(!typo.status.success(), "{}", report("record", &typo));
    assert!(
        String::from_utf8_lossy(&typo.stderr).contains("/netft_elswhere"),
        "{}",
        report("record", &typo)
    );

    // The bridge ends by itself at its --duration and prints its counters.
    let end = Instant::now() + Duration::from_secs(45);
    let status = loop {
        if let Some(s) = bridge.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < end,
            "the bridge did not stop at its --duration"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success());
    let mut stats = String::new();
    std::io::Read::read_to_string(&mut bridge.stdout.take().unwrap(), &mut stats).unwrap();
    let stats: serde_json::Value = serde_json::from_str(stats.trim()).unwrap();
    assert!(stats["frames"].as_u64().unwrap() > 0, "{stats}");
}
