//! The Net F/T driver against the emulator over loopback: loss, reordering, short datagrams and
//! bad status injected by the emulator must show up exactly in the driver's counters.

use membrane_core::math::Vector3;
use membrane_core::{Error, Result, Wrench, WrenchSample, WrenchSensor};
use membrane_sensors::netft::{
    BiasMode, CalibrationInfo, CalibrationSource, EmulatorConfig, FaultConfig, NetFt, NetFtConfig,
    NetFtEmulator, SOURCE_FAULT_STATUS, StreamMode, WrenchSource, codec::ForceUnit,
    codec::TorqueUnit,
};

fn wrench() -> Wrench {
    Wrench::new(
        Vector3::new(1.5, -2.25, 3.0),
        Vector3::new(0.125, -0.25, 0.5),
    )
}

/// Reads until the emulator's stream has ended and a whole read timeout after that brought
/// nothing.
fn drain(ft: &mut NetFt, emu: &NetFtEmulator) -> (Vec<WrenchSample>, Vec<u32>) {
    let (mut samples, mut statuses) = (Vec::new(), Vec::new());
    let mut ended = false;
    loop {
        match ft.read() {
            Ok(s) => samples.push(s),
            Err(Error::DeviceStatus {
                status,
                latched: false,
                ..
            }) => statuses.push(status),
            Err(Error::Timeout { .. }) if ended => break,
            Err(Error::Timeout { .. }) => ended = emu.stats().streams_ended > 0,
            Err(e) => panic!("unexpected error {e}"),
        }
    }
    (samples, statuses)
}

#[test]
fn loss_reordering_short_datagrams_and_bad_status_are_counted_exactly() {
    const TOTAL: u32 = 150;
    let faults = FaultConfig {
        seed: 11,
        loss: 0.1,
        reorder: 0.1,
        bad_status: 0.05,
        wrong_size: 0.04,
        status_word: 0x8000_0200,
    };
    // 150 datagrams fit the default socket buffer, so a reader stalled by a loaded machine
    // cannot make the kernel drop any: every difference is the emulator's doing.
    let emu = NetFtEmulator::spawn(
        EmulatorConfig {
            faults,
            ..EmulatorConfig::ephemeral()
        },
        WrenchSource::Constant(wrench()),
    )
    .unwrap();
    let mut ft = NetFt::connect(NetFtConfig {
        sample_count: TOTAL,
        read_timeout_ms: 200,
        latch_status: false,
        ..NetFtConfig::new(emu.local_addr())
    })
    .unwrap();
    let (samples, statuses) = drain(&mut ft, &emu);
    let es = emu.stats();
    let st = ft.stats();

    // The test means something only if every kind of fault happened.
    assert!(es.dropped > 0 && es.reordered > 0 && es.wrong_size > 0 && es.bad_status > 0);
    assert_eq!(es.records, u64::from(TOTAL));

    // Every healthy record arrives intact, in order, never twice.
    assert!(samples.iter().all(|s| s.wrench == wrench()));
    assert!(samples.windows(2).all(|w| w[0].seq < w[1].seq));
    assert!(statuses.iter().all(|&s| s == 0x8000_0200));

    // Counters match what the emulator did.
    assert_eq!(st.malformed, es.wrong_size);
    assert_eq!(st.out_of_order, es.reordered);
    assert_eq!(st.bad_status, es.bad_status);
    assert_eq!(st.duplicates, 0);
    let fresh = samples.len() as u64 + statuses.len() as u64;
    assert_eq!(st.accepted, samples.len() as u64);

    // Lost: the datagrams that never arrived whole, below the newest one that did (loopback
    // delivers everything else, late ones included).
    let arrived_whole = |q: &u32| {
        let p = faults.plan(*q);
        !(p.dropped || p.wrong_size)
    };
    let newest = (1..=TOTAL).filter(arrived_whole).max().unwrap();
    let expected_lost = (1..newest).filter(|q| !arrived_whole(q)).count() as u64;
    assert_eq!(st.lost, expected_lost);
    // Every sequence number up to the newest is fresh, lost or late.
    assert_eq!(fresh + st.lost + st.out_of_order, u64::from(newest));
    emu.shutdown().unwrap();
}

#[test]
fn buffered_stream_with_tcp_calibration_and_device_bias() {
    // The emulator reports a calibration in lbf and lbf-in; both sides convert to SI.
    let emu = NetFtEmulator::spawn(
        EmulatorConfig {
            calibration: CalibrationInfo {
                force_units: ForceUnit::PoundForce,
                torque_units: TorqueUnit::PoundForceInch,
                ..CalibrationInfo::si(1_000_000, 1_000_000)
            },
            buffer_size: 8,
            ..EmulatorConfig::ephemeral()
        },
        WrenchSource::Constant(wrench()),
    )
    .unwrap();
    let mut ft = NetFt::connect(NetFtConfig {
        mode: StreamMode::Buffered,
        calibration: CalibrationSource::Tcp {
            port: emu.calibration_addr().unwrap().port(),
            timeout_ms: 2000,
        },
        bias: BiasMode::Device { settle_ms: 30 },
        ..NetFtConfig::new(emu.local_addr())
    })
    .unwrap();
    assert!((ft.calibration().counts_per_force - 1e6 / 4.448_221_615_260_5).abs() < 1e-6);
    for _ in 0..20 {
        let s = ft.read().unwrap();
        // One count is 4.4 micronewtons.
        assert!((s.wrench.force_n - wrench().force_n).norm() < 1e-5);
        assert!((s.wrench.torque_nm - wrench().torque_nm).norm() < 1e-6);
    }
    ft.bias().unwrap();
    let s = ft.read().unwrap();
    assert_eq!(s.wrench, Wrench::default());
    let st = ft.stats();
    assert_eq!((st.lost, st.malformed, st.out_of_order), (0, 0, 0));
    assert!(st.datagrams * 8 >= st.records && st.records > st.datagrams);
    drop(ft);
    let es = emu.shutdown().unwrap();
    assert_eq!((es.biases, es.calibration_reads), (1, 1));
}

/// A sensor whose force ramps 1 mN per read, failing from the 30th read on.
struct Ramp {
    reads: u32,
}

impl WrenchSensor for Ramp {
    fn frame_id(&self) -> &str {
        "ramp"
    }

    fn read(&mut self) -> Result<WrenchSample> {
        self.reads += 1;
        if self.reads >= 30 {
            return Err(Error::EndOfStream {
                source_name: "ramp".to_owned(),
            });
        }
        Ok(WrenchSample {
            frame_id: "ramp".to_owned(),
            seq: u64::from(self.reads),
            stamp_sensor_ns: 0,
            stamp_host_ns: 0,
            wrench: Wrench::new(
                Vector3::new(1e-3 * f64::from(self.reads), 0.0, 0.0),
                Vector3::zeros(),
            ),
        })
    }

    fn bias(&mut self) -> Result<()> {
        Ok(())
    }
}

#[test]
fn streams_any_wrench_sensor_and_software_bias_removes_its_offset() {
    let emu = NetFtEmulator::spawn(
        EmulatorConfig::ephemeral(),
        WrenchSource::Sensor(Box::new(Ramp { reads: 0 })),
    )
    .unwrap();
    let mut ft = NetFt::connect(NetFtConfig {
        bias: BiasMode::Software { samples: 5 },
        latch_status: true,
        ..NetFtConfig::new(emu.local_addr())
    })
    .unwrap();
    // Records 1..=5 bias: mean 3 mN.
    ft.bias().unwrap();
    assert!((ft.bias_wrench().force_n.x - 3e-3).abs() < 1e-12);
    for k in 6..30u32 {
        let s = ft.read().unwrap();
        assert_eq!(s.seq, u64::from(k));
        assert!((s.wrench.force_n.x - 1e-3 * f64::from(k) + 3e-3).abs() < 1e-9);
    }
    // The source ran dry: the emulator flags it, the driver reports and latches it.
    for _ in 0..3 {
        match ft.read() {
            Err(Error::DeviceStatus { status, .. }) => assert_eq!(status, SOURCE_FAULT_STATUS),
            other => panic!("expected a status error, got {other:?}"),
        }
    }
    assert_eq!(ft.latched_status(), SOURCE_FAULT_STATUS);
    drop(ft);
    assert!(emu.shutdown().unwrap().source_errors > 0);
}

#[test]
fn a_newer_client_takes_the_stream_over() {
    let emu = NetFtEmulator::spawn(
        EmulatorConfig::ephemeral(),
        WrenchSource::Constant(wrench()),
    )
    .unwrap();
    let mut a = NetFt::connect(NetFtConfig {
        read_timeout_ms: 100,
        ..NetFtConfig::new(emu.local_addr())
    })
    .unwrap();
    a.read().unwrap();
    let mut b = NetFt::connect(NetFtConfig::new(emu.local_addr())).unwrap();
    assert_eq!(b.read().unwrap().wrench, wrench());
    // `a` gets what was already in flight, then nothing.
    let mut a_timed_out = false;
    for _ in 0..1000 {
        if let Err(e) = a.read() {
            assert!(matches!(e, Error::Timeout { .. }), "{e}");
            a_timed_out = true;
            break;
        }
    }
    assert!(a_timed_out);
    assert_eq!(emu.stats().streams, 2);
}
