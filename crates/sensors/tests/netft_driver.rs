//! The Net F/T driver against a scripted fake box: exact request bytes, and what it does with
//! short datagrams, stale sequences, bad status, wrapping, timeouts and biasing.

use membrane_core::{Error, WrenchSensor};
use membrane_sensors::netft::{
    BiasMode, CalibrationInfo, CalibrationSource, Command, NetFt, NetFtConfig, RdtRecord,
    RdtRequest, StreamMode, codec::ForceUnit, codec::TorqueUnit,
};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, UdpSocket};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

/// A UDP socket playing the box: the script gets it and the driver's address.
struct FakeBox {
    socket: UdpSocket,
    requests: mpsc::Sender<[u8; 8]>,
}

impl FakeBox {
    /// Waits for the next request from the driver, returns it and where it came from.
    fn request(&self) -> (RdtRequest, SocketAddr) {
        let mut buf = [0u8; 64];
        let (n, from) = self
            .socket
            .recv_from(&mut buf)
            .expect("a request within 5 s");
        let bytes: [u8; 8] = buf[..n].try_into().expect("an 8-byte request");
        self.requests.send(bytes).unwrap();
        (RdtRequest::decode(&bytes).unwrap(), from)
    }

    fn send(&self, bytes: &[u8], to: SocketAddr) {
        self.socket.send_to(bytes, to).unwrap();
    }
}

fn record(seq: u32, status: u32, counts: [i32; 6]) -> [u8; 36] {
    RdtRecord {
        rdt_sequence: seq,
        ft_sequence: seq.wrapping_mul(7),
        status,
        counts,
    }
    .encode()
}

const COUNTS: [i32; 6] = [1_000_000, -500_000, 250_000, 10_000, -20_000, 30_000];

/// Runs `script` as the box in a thread; returns its address, the requests it saw and its handle.
fn fake_box(
    script: impl FnOnce(&FakeBox) + Send + 'static,
) -> (SocketAddr, mpsc::Receiver<[u8; 8]>, JoinHandle<()>) {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let addr = socket.local_addr().unwrap();
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::spawn(move || {
        script(&FakeBox {
            socket,
            requests: tx,
        })
    });
    (addr, rx, handle)
}

fn config(addr: SocketAddr) -> NetFtConfig {
    NetFtConfig {
        read_timeout_ms: 300,
        start_timeout_ms: 500,
        latch_status: false,
        ..NetFtConfig::new(addr)
    }
}

#[test]
fn malformed_stale_and_faulty_records_are_reported_not_used() {
    let (addr, requests, script) = fake_box(|b| {
        let (req, driver) = b.request();
        assert_eq!(req, RdtRequest::new(Command::StartRealTime, 0));
        b.send(&record(1, 0, COUNTS), driver);
        b.send(&record(2, 0, COUNTS)[..35], driver); // one byte short
        b.send(&record(4, 0, COUNTS), driver); // 2 and 3 skipped
        b.send(&record(3, 0, COUNTS), driver); // late
        b.send(&record(4, 0, COUNTS), driver); // duplicate
        // Two records in one datagram: not what real-time streaming sends.
        b.send(
            &[record(5, 0, COUNTS), record(6, 0, COUNTS)].concat(),
            driver,
        );
        b.send(&record(7, 0x8000_0004, COUNTS), driver);
        b.send(&record(8, 0, [1, 2, 3, 4, 5, 6]), driver);
        // The driver's stop on drop.
        let (req, _) = b.request();
        assert_eq!(req, RdtRequest::new(Command::Stop, 0));
    });
    let mut ft = NetFt::connect(config(addr)).unwrap();
    let s1 = ft.read().unwrap();
    assert_eq!(s1.seq, 1);
    assert_eq!(s1.frame_id, "ft_sensor");
    assert_eq!(s1.wrench.force_n.x, 1.0);
    assert_eq!(s1.wrench.force_n.y, -0.5);
    assert_eq!(s1.wrench.torque_nm.z, 0.03);
    assert!(s1.stamp_host_ns > 1_600_000_000_000_000_000);
    assert_eq!(ft.read().unwrap().seq, 4);
    let err = ft.read().unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            Error::DeviceStatus {
                status: 0x8000_0004,
                latched: false,
                ..
            }
        ),
        "{msg}"
    );
    assert!(
        msg.contains(&addr.to_string()) && msg.contains("0x80000004"),
        "{msg}"
    );
    let s8 = ft.read().unwrap();
    assert_eq!(s8.seq, 8);
    assert_eq!(s8.wrench.force_n.x, 1e-6);
    let timeout = ft.read().unwrap_err();
    assert!(
        matches!(timeout, Error::Timeout { after_ms: 300, .. }),
        "{timeout}"
    );
    assert!(timeout.to_string().contains(&addr.to_string()));
    let st = ft.stats();
    assert_eq!(st.datagrams, 8);
    assert_eq!(st.records, 6);
    assert_eq!(st.malformed, 2);
    // 2, 5 and 6 never arrived in a well-formed datagram; 3 came late.
    assert_eq!((st.lost, st.out_of_order, st.duplicates), (3, 1, 1));
    assert_eq!((st.bad_status, st.accepted, st.timeouts), (1, 3, 1));
    assert_eq!(ft.latched_status(), 0x8000_0004);
    drop(ft);
    script.join().unwrap();
    assert_eq!(requests.try_iter().count(), 2);
}

#[test]
fn latched_status_blocks_reads_until_cleared() {
    let (addr, _requests, script) = fake_box(|b| {
        let (_, driver) = b.request();
        b.send(&record(1, 0, COUNTS), driver);
        b.send(&record(2, 0x4000_0000, COUNTS), driver);
        b.send(&record(3, 0, COUNTS), driver);
        let (req, _) = b.request();
        assert_eq!(req.encode(), [0x12, 0x34, 0x00, 0x41, 0, 0, 0, 0]);
        b.send(&record(4, 0, COUNTS), driver);
        let (req, _) = b.request();
        assert_eq!(req.command, Command::Stop);
    });
    let mut ft = NetFt::connect(NetFtConfig {
        latch_status: true,
        ..config(addr)
    })
    .unwrap();
    assert_eq!(ft.read().unwrap().seq, 1);
    for _ in 0..3 {
        // The faulty record latches; every read fails, though record 3 is healthy.
        assert!(matches!(
            ft.read(),
            Err(Error::DeviceStatus {
                status: 0x4000_0000,
                ..
            })
        ));
    }
    assert!(matches!(
        ft.read(),
        Err(Error::DeviceStatus { latched: true, .. })
    ));
    ft.clear_status().unwrap();
    assert_eq!(ft.latched_status(), 0);
    // Reads failed on the latch without receiving, so record 3 is still there, then 4.
    assert_eq!(ft.read().unwrap().seq, 3);
    assert_eq!(ft.read().unwrap().seq, 4);
    drop(ft);
    script.join().unwrap();
}

#[test]
fn sequence_wraps_and_stamps_follow_the_box_clock() {
    let (addr, _requests, script) = fake_box(|b| {
        let (req, driver) = b.request();
        assert_eq!(req.sample_count, 4);
        for seq in [u32::MAX - 1, u32::MAX, 0, 1] {
            b.send(&record(seq, 0, COUNTS), driver);
        }
        let (req, _) = b.request();
        assert_eq!(req.command, Command::Stop);
    });
    let mut ft = NetFt::connect(NetFtConfig {
        sample_count: 4,
        ft_sample_rate_hz: Some(7000.0),
        ..config(addr)
    })
    .unwrap();
    let seqs: Vec<u64> = (0..4).map(|_| ft.read().unwrap().seq).collect();
    let first = u64::from(u32::MAX - 1);
    assert_eq!(seqs, vec![first, first + 1, first + 2, first + 3]);
    let st = ft.stats();
    assert_eq!((st.lost, st.out_of_order, st.accepted), (0, 0, 4));
    drop(ft);
    script.join().unwrap();

    // ft_sequence 7, 14 at 7 kHz: 1 ms and 2 ms.
    let (addr, _requests, script) = fake_box(|b| {
        let (_, driver) = b.request();
        b.send(&record(1, 0, COUNTS), driver);
        b.send(&record(2, 0, COUNTS), driver);
        b.request();
    });
    let mut ft = NetFt::connect(NetFtConfig {
        ft_sample_rate_hz: Some(7000.0),
        ..config(addr)
    })
    .unwrap();
    assert_eq!(ft.read().unwrap().stamp_sensor_ns, 1_000_000);
    assert_eq!(ft.read().unwrap().stamp_sensor_ns, 2_000_000);
    drop(ft);
    script.join().unwrap();
}

#[test]
fn start_is_retried_until_the_box_answers() {
    let (addr, requests, script) = fake_box(|b| {
        // Ignore two start requests, answer the third.
        b.request();
        b.request();
        let (_, driver) = b.request();
        b.send(&record(1, 0, COUNTS), driver);
        b.request();
    });
    let ft = NetFt::connect(NetFtConfig {
        start_timeout_ms: 50,
        start_retries: 3,
        ..config(addr)
    })
    .unwrap();
    assert_eq!(ft.stats().start_attempts, 3);
    drop(ft);
    script.join().unwrap();
    let seen: Vec<[u8; 8]> = requests.try_iter().collect();
    assert_eq!(seen.len(), 4);
    assert!(
        seen[..3]
            .iter()
            .all(|r| *r == [0x12, 0x34, 0, 2, 0, 0, 0, 0])
    );
    assert_eq!(seen[3], [0x12, 0x34, 0, 0, 0, 0, 0, 0]);
}

#[test]
fn buffered_mode_takes_multi_record_datagrams_real_time_does_not() {
    let three = [
        record(1, 0, COUNTS),
        record(2, 0, COUNTS),
        record(3, 0, COUNTS),
    ]
    .concat();
    let t = three.clone();
    let (addr, _requests, script) = fake_box(move |b| {
        let (req, driver) = b.request();
        assert_eq!(req.encode(), [0x12, 0x34, 0, 3, 0, 0, 0, 0]);
        b.send(&t, driver);
        b.send(&vec![0u8; 36 * 41], driver); // too many records
        b.request();
    });
    let mut ft = NetFt::connect(NetFtConfig {
        mode: StreamMode::Buffered,
        ..config(addr)
    })
    .unwrap();
    let seqs: Vec<u64> = (0..3).map(|_| ft.read().unwrap().seq).collect();
    assert_eq!(seqs, vec![1, 2, 3]);
    assert!(matches!(ft.read(), Err(Error::Timeout { .. })));
    assert_eq!(ft.stats().malformed, 1);
    drop(ft);
    script.join().unwrap();

    let (addr, _requests, script) = fake_box(move |b| {
        let (_, driver) = b.request();
        b.send(&record(1, 0, COUNTS), driver);
        b.send(&three, driver);
        b.send(&record(5, 0, COUNTS), driver);
        b.request();
    });
    let mut ft = NetFt::connect(config(addr)).unwrap();
    assert_eq!(ft.read().unwrap().seq, 1);
    assert_eq!(ft.read().unwrap().seq, 5);
    assert_eq!(ft.stats().malformed, 1);
    drop(ft);
    script.join().unwrap();
}

#[test]
fn software_bias_averages_and_subtracts() {
    let (addr, _requests, script) = fake_box(|b| {
        let (_, driver) = b.request();
        // 1 record taken by start, then 4 more for a 4-sample bias: Fx 1..=4 N, mean 2.5 N
        // over the 4 bias records (the first is consumed by the bias too).
        for (i, fx) in [1_000_000, 2_000_000, 3_000_000, 4_000_000, 5_000_000]
            .into_iter()
            .enumerate()
        {
            let mut c = COUNTS;
            c[0] = fx;
            b.send(&record(i as u32 + 1, 0, c), driver);
        }
        b.request();
    });
    let mut ft = NetFt::connect(NetFtConfig {
        bias: BiasMode::Software { samples: 4 },
        ..config(addr)
    })
    .unwrap();
    ft.bias().unwrap();
    assert_eq!(ft.bias_wrench().force_n.x, 2.5);
    let s = ft.read().unwrap();
    assert_eq!(s.wrench.force_n.x, 2.5);
    assert_eq!(s.wrench.force_n.y, 0.0);
    drop(ft);
    script.join().unwrap();
}

#[test]
fn device_bias_sends_its_command() {
    let (addr, requests, script) = fake_box(|b| {
        let (_, driver) = b.request();
        b.send(&record(1, 0, COUNTS), driver);
        let (req, _) = b.request();
        assert_eq!(req.encode(), [0x12, 0x34, 0x00, 0x42, 0, 0, 0, 0]);
        b.send(&record(2, 0, COUNTS), driver); // in flight, discarded
        std::thread::sleep(Duration::from_millis(100));
        b.send(&record(3, 0, [0; 6]), driver);
        b.request();
    });
    let mut ft = NetFt::connect(NetFtConfig {
        bias: BiasMode::Device { settle_ms: 50 },
        ..config(addr)
    })
    .unwrap();
    ft.bias().unwrap();
    let s = ft.read().unwrap();
    assert_eq!(s.seq, 3);
    assert_eq!(s.wrench.force_n.x, 0.0);
    // Record 2 was seen (not lost) but not used.
    let st = ft.stats();
    assert_eq!((st.records, st.accepted, st.lost), (3, 1, 0));
    drop(ft);
    script.join().unwrap();
    assert_eq!(requests.try_iter().count(), 3);
}

#[test]
fn calibration_over_tcp_converts_box_units_to_si() {
    // A box configured in lbf and lbf-in: 1,000,000 counts per unit.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let tcp_port = listener.local_addr().unwrap().port();
    let tcp = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().unwrap();
        let mut cmd = [0u8; 20];
        s.read_exact(&mut cmd).unwrap();
        assert_eq!(cmd[0], 1);
        assert!(cmd[1..].iter().all(|&b| b == 0));
        let info = CalibrationInfo {
            force_units: ForceUnit::PoundForce,
            torque_units: TorqueUnit::PoundForceInch,
            ..CalibrationInfo::si(1_000_000, 1_000_000)
        };
        s.write_all(&info.encode()).unwrap();
    });
    let (addr, _requests, script) = fake_box(|b| {
        let (_, driver) = b.request();
        b.send(&record(1, 0, [1_000_000, 0, 0, 1_000_000, 0, 0]), driver);
        b.request();
    });
    let mut ft = NetFt::connect(NetFtConfig {
        calibration: CalibrationSource::Tcp {
            port: tcp_port,
            timeout_ms: 2000,
        },
        ..config(addr)
    })
    .unwrap();
    tcp.join().unwrap();
    let s = ft.read().unwrap();
    assert!((s.wrench.force_n.x - 4.448_221_615_260_5).abs() < 1e-9);
    assert!((s.wrench.torque_nm.x - 0.112_984_829_027_616_7).abs() < 1e-12);
    drop(ft);
    script.join().unwrap();
}

#[test]
fn unreachable_calibration_is_a_clear_error() {
    // A port nothing listens on: bind one, learn it, close it.
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let err = NetFt::connect(NetFtConfig {
        calibration: CalibrationSource::Tcp {
            port,
            timeout_ms: 200,
        },
        ..NetFtConfig::new(format!("127.0.0.1:{port}").parse().unwrap())
    })
    .unwrap_err();
    assert!(matches!(err, Error::Io { .. } | Error::Timeout { .. }));
    assert!(err.to_string().contains("calibration"), "{err}");
}
