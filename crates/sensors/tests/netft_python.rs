//! Interop: the Python `NetFT` package (PyPI `netft==2.0.1`, installed by `.ci/setup`) reads
//! the emulator's counts. Runs with `MEMBRANE_INTEROP=1` (see `membrane_test_support::interop`).
//!
//! The package always talks to port 49152; the script re-connects its UDP socket to the
//! emulator's ephemeral port so that tests can run in parallel.

use membrane_core::Wrench;
use membrane_core::math::Vector3;
use membrane_sensors::netft::{EmulatorConfig, NetFtEmulator, WrenchSource};
use membrane_test_support::{Tool, interop};
use std::process::Command;

const SCRIPT: &str = r#"
import json, sys
import NetFT

port = int(sys.argv[1])
sensor = NetFT.Sensor("127.0.0.1")
sensor.sock.connect(("127.0.0.1", port))
sensor.sock.settimeout(5.0)
one = sensor.getMeasurement()            # start real-time, 1 sample
tare = sensor.tare(5)                    # 5 samples averaged
tared = sensor.getMeasurement()
sensor.zero()
sensor.startStreaming(handler=False)     # start real-time, until stopped
many = [sensor.receive() for _ in range(20)]
sensor.stopStreaming()
print(json.dumps({"one": one, "tare": tare, "tared": tared, "many": many}))
"#;

#[test]
fn python_netft_reads_the_emulators_counts() -> anyhow::Result<()> {
    if !interop(
        "python_netft_reads_the_emulators_counts",
        &[Tool::PythonModule("NetFT")],
    )? {
        return Ok(());
    }
    let wrench = Wrench::new(
        Vector3::new(1.5, -2.25, 3.0),
        Vector3::new(0.125, -0.25, 0.5),
    );
    let emu = NetFtEmulator::spawn(EmulatorConfig::ephemeral(), WrenchSource::Constant(wrench))?;
    let out = Command::new("python3")
        .arg("-c")
        .arg(SCRIPT)
        .arg(emu.local_addr().port().to_string())
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python3 failed: {stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let counts = [
        1_500_000.0,
        -2_250_000.0,
        3_000_000.0,
        125_000.0,
        -250_000.0,
        500_000.0,
    ];
    let as_vec = |x: &serde_json::Value| -> Vec<f64> {
        x.as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_f64().unwrap())
            .collect()
    };
    assert_eq!(as_vec(&v["one"]), counts);
    assert_eq!(as_vec(&v["tare"]), counts);
    assert_eq!(as_vec(&v["tared"]), vec![0.0; 6]);
    let many = v["many"].as_array().unwrap();
    assert_eq!(many.len(), 20);
    assert!(many.iter().all(|m| as_vec(m) == counts));
    // Four start requests (1 sample, 5 for the tare, 1, streaming) and one stop.
    let stats = emu.shutdown()?;
    assert_eq!(
        (stats.streams, stats.requests, stats.bad_requests),
        (4, 5, 0)
    );
    Ok(())
}
