//! A Net F/T emulator: a UDP server that speaks RDT, for tests and for running without a box.

use super::codec::{
    CALIBRATION_LEN, Calibration, CalibrationInfo, Command, MAX_RECORDS_PER_DATAGRAM, RECORD_LEN,
    RdtRecord, RdtRequest, TCP_COMMAND_LEN, TCP_READ_CALIBRATION,
};
use super::{RDT_PORT, TCP_PORT};
use crate::error::{Error, Result};
use membrane_core::wrench::Wrench;
use membrane_core::wrench_sensor::WrenchSensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The status word the emulator sends for a record whose source failed to deliver a wrench.
pub const SOURCE_FAULT_STATUS: u32 = 0x8000_0000 | 0x0001_0000;

/// Faults the emulator injects, decided per record by a seeded RNG.
///
/// Decisions depend only on `seed` and the record's `rdt_sequence` (see [`FaultConfig::plan`]),
/// not on timing, so a test can predict them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Seed of the fault decisions.
    pub seed: u64,
    /// Probability that a datagram is not sent.
    pub loss: f64,
    /// Probability that a datagram is held back and sent after the next one.
    pub reorder: f64,
    /// Probability that a record carries [`FaultConfig::status_word`].
    pub bad_status: f64,
    /// The status word of a faulty record.
    pub status_word: u32,
    /// Probability that a datagram is sent one byte short.
    pub wrong_size: f64,
}

impl Default for FaultConfig {
    /// No faults; status word `0x80000000` when some are asked for.
    fn default() -> Self {
        Self {
            seed: 0,
            loss: 0.0,
            reorder: 0.0,
            bad_status: 0.0,
            status_word: 0x8000_0000,
            wrong_size: 0.0,
        }
    }
}

/// What happens to the datagram or record with a given sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultPlan {
    /// Not sent.
    pub dropped: bool,
    /// Sent one byte short (never together with `dropped`).
    pub wrong_size: bool,
    /// Held back and sent after the next whole datagram (never with `dropped` or `wrong_size`).
    pub delayed: bool,
    /// Sent with the fault status word.
    pub bad_status: bool,
}

impl FaultConfig {
    /// The faults for the record (in buffered mode, for size, loss and order: the datagram
    /// starting with the record) with sequence number `rdt_sequence`.
    pub fn plan(&self, rdt_sequence: u32) -> FaultPlan {
        let mut rng = ChaCha8Rng::seed_from_u64(
            self.seed ^ u64::from(rdt_sequence).wrapping_mul(0x9e37_79b9_7f4a_7c15),
        );
        let u: [f64; 4] = std::array::from_fn(|_| rng.random());
        let dropped = u[0] < self.loss;
        let wrong_size = !dropped && u[1] < self.wrong_size;
        FaultPlan {
            dropped,
            wrong_size,
            delayed: !dropped && !wrong_size && u[2] < self.reorder,
            bad_status: u[3] < self.bad_status,
        }
    }

    fn check(&self) -> Result<()> {
        for (field, p) in [
            ("loss", self.loss),
            ("reorder", self.reorder),
            ("bad_status", self.bad_status),
            ("wrong_size", self.wrong_size),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(Error::InvalidParameter {
                    field: format!("emulator fault {field}"),
                    reason: format!("probability {p} is not in [0, 1]"),
                });
            }
        }
        Ok(())
    }
}

/// Configuration of a [`NetFtEmulator`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmulatorConfig {
    /// The UDP address to serve RDT on (port 0 picks a free one).
    pub bind: SocketAddr,
    /// Where to serve the TCP calibration read, if anywhere (port 0 picks a free one).
    pub calibration_bind: Option<SocketAddr>,
    /// Records per second while streaming.
    pub rate_hz: f64,
    /// Records per datagram in buffered mode, 1 to 40.
    pub buffer_size: usize,
    /// The calibration the emulator's counts follow and its TCP interface reports.
    pub calibration: CalibrationInfo,
    /// Injected faults.
    pub faults: FaultConfig,
}

impl Default for EmulatorConfig {
    /// `127.0.0.1:49152`, no TCP calibration server, 1 kHz, 10 records per buffered datagram,
    /// 1,000,000 counts per N and per N m, no faults.
    fn default() -> Self {
        Self {
            bind: SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), RDT_PORT),
            calibration_bind: None,
            rate_hz: 1000.0,
            buffer_size: 10,
            calibration: CalibrationInfo::si(1_000_000, 1_000_000),
            faults: FaultConfig::default(),
        }
    }
}

impl EmulatorConfig {
    /// The default config on loopback with free ports for RDT and for the TCP calibration, as
    /// tests want it.
    pub fn ephemeral() -> Self {
        let any = SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 0);
        Self {
            bind: any,
            calibration_bind: Some(any),
            ..Self::default()
        }
    }

    /// The default TCP calibration address next to `bind` (port 49151).
    pub fn default_calibration_bind(&self) -> SocketAddr {
        SocketAddr::new(self.bind.ip(), TCP_PORT)
    }

    fn check(&self) -> Result<Calibration> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 100_000.0) {
            return Err(Error::InvalidParameter {
                field: "emulator rate_hz".to_owned(),
                reason: format!("{} is not in (0, 100000]", self.rate_hz),
            });
        }
        if !(1..=MAX_RECORDS_PER_DATAGRAM).contains(&self.buffer_size) {
            return Err(Error::InvalidParameter {
                field: "emulator buffer_size".to_owned(),
                reason: format!(
                    "{} is not in 1..={MAX_RECORDS_PER_DATAGRAM}",
                    self.buffer_size
                ),
            });
        }
        self.faults.check()?;
        self.calibration.to_calibration()
    }
}

/// Where the emulator's wrenches come from.
pub enum WrenchSource {
    /// The same wrench for every record.
    Constant(Wrench),
    /// One [`WrenchSensor::read`] per record (a simulator, a replayed recording); a failed read
    /// is sent as a record with [`SOURCE_FAULT_STATUS`].
    Sensor(Box<dyn WrenchSensor>),
}

impl std::fmt::Debug for WrenchSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WrenchSource::Constant(w) => f.debug_tuple("Constant").field(w).finish(),
            WrenchSource::Sensor(s) => f.debug_tuple("Sensor").field(&s.frame_id()).finish(),
        }
    }
}

impl WrenchSource {
    fn sample(&mut self) -> Result<Wrench> {
        match self {
            WrenchSource::Constant(w) => Ok(*w),
            WrenchSource::Sensor(s) => s.read().map(|x| x.wrench),
        }
    }
}

/// What the emulator has done so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct EmulatorStats {
    /// Well-formed requests received.
    pub requests: u64,
    /// Malformed requests received (wrong size, header or command); ignored.
    pub bad_requests: u64,
    /// Streams started.
    pub streams: u64,
    /// Streams ended (all records sent, stopped, or taken over), everything of them sent.
    pub streams_ended: u64,
    /// Records made (sent or not).
    pub records: u64,
    /// Datagrams sent, including short and late ones.
    pub datagrams_sent: u64,
    /// Datagrams not sent (loss).
    pub dropped: u64,
    /// Datagrams sent one byte short.
    pub wrong_size: u64,
    /// Datagrams sent after a newer whole one.
    pub reordered: u64,
    /// Records sent in whole datagrams with the fault status word.
    pub bad_status: u64,
    /// Records whose source failed.
    pub source_errors: u64,
    /// Bias commands handled.
    pub biases: u64,
    /// Latch reset commands handled.
    pub latch_resets: u64,
    /// Calibration reads answered over TCP.
    pub calibration_reads: u64,
    /// Sends that failed (the client went away).
    pub send_errors: u64,
}

#[derive(Debug, Default)]
struct Shared {
    stats: Mutex<EmulatorStats>,
    stop: AtomicBool,
}

impl Shared {
    fn update(&self, f: impl FnOnce(&mut EmulatorStats)) {
        f(&mut self.stats.lock().unwrap_or_else(PoisonError::into_inner));
    }
}

/// A running Net F/T emulator (a UDP server thread, and a TCP one for the calibration read).
///
/// It answers the RDT requests of [`super::codec`]: a start command streams `sample_count`
/// records (0: until stopped) at [`EmulatorConfig::rate_hz`] to whoever sent it (a newer start
/// from anyone takes the stream over, as on the box); stop stops; bias (`0x0042`) subtracts the
/// current reading from later ones; malformed requests are counted and ignored. Faults from
/// [`FaultConfig`] are applied per datagram. Dropping the handle stops the threads.
#[derive(Debug)]
pub struct NetFtEmulator {
    local_addr: SocketAddr,
    calibration_addr: Option<SocketAddr>,
    shared: Arc<Shared>,
    udp: Option<JoinHandle<Result<()>>>,
    tcp: Option<JoinHandle<()>>,
}

impl NetFtEmulator {
    /// Binds the sockets and starts serving.
    ///
    /// Errors: an invalid config, or an address that cannot be bound.
    pub fn spawn(config: EmulatorConfig, source: WrenchSource) -> Result<Self> {
        let calibration = config.check()?;
        let io = |what: String, source| Error::Io {
            context: format!("net f/t emulator: {what}"),
            source,
        };
        let socket =
            UdpSocket::bind(config.bind).map_err(|e| io(format!("bind {}", config.bind), e))?;
        let local_addr = socket
            .local_addr()
            .map_err(|e| io("local address".to_owned(), e))?;
        let shared = Arc::new(Shared::default());
        let (tcp, calibration_addr) = match config.calibration_bind {
            Some(addr) => {
                let listener =
                    TcpListener::bind(addr).map_err(|e| io(format!("bind tcp {addr}"), e))?;
                let bound = listener
                    .local_addr()
                    .map_err(|e| io("tcp local address".to_owned(), e))?;
                listener
                    .set_nonblocking(true)
                    .map_err(|e| io("tcp non-blocking".to_owned(), e))?;
                let info = config.calibration;
                let shared = Arc::clone(&shared);
                let handle = std::thread::Builder::new()
                    .name("netft-emulator-tcp".to_owned())
                    .spawn(move || serve_calibration(&listener, info, &shared))
                    .map_err(|e| io("spawn tcp thread".to_owned(), e))?;
                (Some(handle), Some(bound))
            }
            None => (None, None),
        };
        let mut server = Server {
            socket,
            period: Duration::from_secs_f64(1.0 / config.rate_hz),
            config,
            calibration,
            source,
            shared: Arc::clone(&shared),
            stream: None,
            ft_sequence: 0,
            bias: [0; 6],
            last_raw: None,
            out: Vec::with_capacity(RECORD_LEN * MAX_RECORDS_PER_DATAGRAM),
        };
        let udp = std::thread::Builder::new()
            .name("netft-emulator-udp".to_owned())
            .spawn(move || server.run())
            .map_err(|e| io("spawn udp thread".to_owned(), e))?;
        Ok(Self {
            local_addr,
            calibration_addr,
            shared,
            udp: Some(udp),
            tcp,
        })
    }

    /// The RDT address it serves on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The TCP calibration address, if it serves one.
    pub fn calibration_addr(&self) -> Option<SocketAddr> {
        self.calibration_addr
    }

    /// The counters so far.
    pub fn stats(&self) -> EmulatorStats {
        *self
            .shared
            .stats
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// Blocks while the emulator serves; returns only if its UDP thread fails.
    pub fn wait(mut self) -> Result<()> {
        match self.udp.take() {
            Some(h) => join(h),
            None => Ok(()),
        }
    }

    /// Stops serving and returns the final counters.
    pub fn shutdown(mut self) -> Result<EmulatorStats> {
        let result = self.stop_threads();
        result.map(|()| self.stats())
    }

    fn stop_threads(&mut self) -> Result<()> {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.tcp.take() {
            // The TCP thread only ends by the stop flag; a panic there has already been printed.
            let _ = h.join();
        }
        match self.udp.take() {
            Some(h) => join(h),
            None => Ok(()),
        }
    }
}

impl Drop for NetFtEmulator {
    fn drop(&mut self) {
        // Errors of a server being torn down have nobody left to read them.
        let _ = self.stop_threads();
    }
}

fn join(handle: JoinHandle<Result<()>>) -> Result<()> {
    handle.join().unwrap_or_else(|_| {
        Err(Error::Device {
            device: "net f/t emulator".to_owned(),
            reason: "server thread panicked".to_owned(),
        })
    })
}

/// The stream being served.
struct Stream {
    client: SocketAddr,
    buffered: bool,
    /// Records still to send; `None` until stopped.
    remaining: Option<u32>,
    next_send: Instant,
    rdt_sequence: u32,
    /// A delayed datagram, sent after the next one.
    held: Option<Vec<u8>>,
}

struct Server {
    socket: UdpSocket,
    config: EmulatorConfig,
    calibration: Calibration,
    period: Duration,
    source: WrenchSource,
    shared: Arc<Shared>,
    stream: Option<Stream>,
    ft_sequence: u32,
    bias: [i32; 6],
    last_raw: Option<[i32; 6]>,
    out: Vec<u8>,
}

/// How often the server looks at its stop flag when idle.
const IDLE_POLL: Duration = Duration::from_millis(20);
/// How far behind schedule the sender may fall before it skips ahead instead of bursting.
const MAX_LAG: Duration = Duration::from_millis(200);

impl Server {
    fn run(&mut self) -> Result<()> {
        let mut buf = [0u8; 64];
        while !self.shared.stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            let wait = match &self.stream {
                Some(s) => s.next_send.saturating_duration_since(now).min(IDLE_POLL),
                None => IDLE_POLL,
            }
            .max(Duration::from_micros(50));
            self.socket
                .set_read_timeout(Some(wait))
                .map_err(|e| self.io("set read timeout", e))?;
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) => self.handle_request(&buf[..n], from),
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock
                            | ErrorKind::TimedOut
                            | ErrorKind::Interrupted
                            | ErrorKind::ConnectionRefused
                            | ErrorKind::ConnectionReset
                    ) => {}
                Err(e) => return Err(self.io("receive", e)),
            }
            self.send_due();
        }
        Ok(())
    }

    fn io(&self, what: &str, source: std::io::Error) -> Error {
        Error::Io {
            context: format!("net f/t emulator {}: {what}", self.config.bind),
            source,
        }
    }

    fn handle_request(&mut self, bytes: &[u8], from: SocketAddr) {
        let Ok(request) = RdtRequest::decode(bytes) else {
            self.shared.update(|s| s.bad_requests += 1);
            return;
        };
        self.shared.update(|s| s.requests += 1);
        match request.command {
            Command::StartRealTime | Command::StartBuffered => {
                self.end_stream();
                self.stream = Some(Stream {
                    client: from,
                    buffered: request.command == Command::StartBuffered,
                    remaining: (request.sample_count > 0).then_some(request.sample_count),
                    next_send: Instant::now(),
                    rdt_sequence: 0,
                    held: None,
                });
                self.shared.update(|s| s.streams += 1);
            }
            Command::Stop => self.end_stream(),
            Command::SetBias => {
                let raw = match self.last_raw {
                    Some(raw) => Some(raw),
                    None => self.raw_sample().ok(),
                };
                if let Some(raw) = raw {
                    self.bias = raw;
                }
                self.shared.update(|s| s.biases += 1);
            }
            Command::ResetLatch => self.shared.update(|s| s.latch_resets += 1),
        }
    }

    /// Ends the stream, sending a held-back datagram first (it is then in order).
    fn end_stream(&mut self) {
        if let Some(mut s) = self.stream.take() {
            if let Some(held) = s.held.take() {
                self.send_to(&held, s.client);
            }
            self.shared.update(|s| s.streams_ended += 1);
        }
    }

    fn raw_sample(&mut self) -> Result<[i32; 6]> {
        let w = self.source.sample()?;
        Ok(RdtRecord::counts_for(&w, &self.calibration))
    }

    fn send_to(&self, bytes: &[u8], to: SocketAddr) {
        match self.socket.send_to(bytes, to) {
            Ok(_) => self.shared.update(|s| s.datagrams_sent += 1),
            Err(_) => self.shared.update(|s| s.send_errors += 1),
        }
    }

    /// Sends every datagram that is due (a bounded burst, then back to reading requests).
    fn send_due(&mut self) {
        for _ in 0..64 {
            let now = Instant::now();
            let Some(stream) = &mut self.stream else {
                return;
            };
            if stream.next_send > now {
                return;
            }
            if now - stream.next_send > MAX_LAG {
                stream.next_send = now;
            }
            let n = if stream.buffered {
                self.config.buffer_size as u32
            } else {
                1
            };
            let n = stream.remaining.map_or(n, |r| r.min(n));
            stream.next_send += self.period * n;
            self.send_datagram(n);
            if let Some(stream) = &mut self.stream
                && let Some(r) = &mut stream.remaining
            {
                *r -= n;
                if *r == 0 {
                    self.end_stream();
                }
            }
        }
    }

    /// Makes `n` records, applies the faults and sends them as one datagram.
    fn send_datagram(&mut self, n: u32) {
        self.out.clear();
        let mut first_sequence = 0;
        let mut bad = 0;
        for i in 0..n {
            let (raw, status) = match self.raw_sample() {
                Ok(raw) => (raw, 0),
                Err(_) => {
                    self.shared.update(|s| s.source_errors += 1);
                    ([0; 6], SOURCE_FAULT_STATUS)
                }
            };
            if status == 0 {
                self.last_raw = Some(raw);
            }
            self.ft_sequence = self.ft_sequence.wrapping_add(1);
            let Some(stream) = &mut self.stream else {
                return;
            };
            stream.rdt_sequence = stream.rdt_sequence.wrapping_add(1);
            if i == 0 {
                first_sequence = stream.rdt_sequence;
            }
            let mut record = RdtRecord {
                rdt_sequence: stream.rdt_sequence,
                ft_sequence: self.ft_sequence,
                status,
                counts: std::array::from_fn(|k| raw[k].saturating_sub(self.bias[k])),
            };
            if self.config.faults.plan(record.rdt_sequence).bad_status {
                record.status |= self.config.faults.status_word;
                bad += 1;
            }
            self.out.extend_from_slice(&record.encode());
        }
        self.shared.update(|s| s.records += u64::from(n));
        let plan = self.config.faults.plan(first_sequence);
        if plan.dropped {
            self.shared.update(|s| s.dropped += 1);
            return;
        }
        if plan.wrong_size {
            self.out.pop();
            self.shared.update(|s| s.wrong_size += 1);
        } else {
            self.shared.update(|s| s.bad_status += bad);
        }
        let Some(stream) = &mut self.stream else {
            return;
        };
        let client = stream.client;
        if plan.delayed && stream.held.is_none() {
            stream.held = Some(self.out.clone());
            return;
        }
        // A held datagram goes out after the next whole one, so that a reader sees a newer
        // record before it (after a short one it would still be in order).
        let held = if plan.wrong_size {
            None
        } else {
            stream.held.take()
        };
        self.send_to(&self.out, client);
        if let Some(held) = held {
            self.send_to(&held, client);
            self.shared.update(|s| s.reordered += 1);
        }
    }
}

/// Answers `READCALINFO` on each TCP connection until the stop flag is set.
fn serve_calibration(listener: &TcpListener, info: CalibrationInfo, shared: &Shared) {
    while !shared.stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => answer_calibration(stream, info, shared),
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(IDLE_POLL),
            Err(_) => std::thread::sleep(IDLE_POLL),
        }
    }
}

fn answer_calibration(mut stream: TcpStream, info: CalibrationInfo, shared: &Shared) {
    let setup = stream
        .set_nonblocking(false)
        .and_then(|()| stream.set_read_timeout(Some(Duration::from_millis(500))))
        .and_then(|()| stream.set_write_timeout(Some(Duration::from_millis(500))));
    if setup.is_err() {
        return;
    }
    let mut command = [0u8; TCP_COMMAND_LEN];
    // One connection may ask several times; it ends when the client closes it or goes quiet.
    while !shared.stop.load(Ordering::Relaxed) && stream.read_exact(&mut command).is_ok() {
        if command[0] == TCP_READ_CALIBRATION {
            let answer: [u8; CALIBRATION_LEN] = info.encode();
            if stream.write_all(&answer).is_err() {
                return;
            }
            shared.update(|s| s.calibration_reads += 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use membrane_core::math::Vector3;

    #[test]
    fn fault_plans_follow_their_probabilities_and_repeat() {
        let f = FaultConfig {
            seed: 7,
            loss: 0.1,
            reorder: 0.2,
            bad_status: 0.05,
            wrong_size: 0.03,
            ..FaultConfig::default()
        };
        let plans: Vec<FaultPlan> = (1..=20_000).map(|s| f.plan(s)).collect();
        let rate = |p: fn(&FaultPlan) -> bool| {
            plans.iter().filter(|x| p(x)).count() as f64 / plans.len() as f64
        };
        assert!((rate(|p| p.dropped) - 0.1).abs() < 0.01);
        assert!((rate(|p| p.wrong_size) - 0.027).abs() < 0.01);
        assert!((rate(|p| p.delayed) - 0.2 * 0.873).abs() < 0.015);
        assert!((rate(|p| p.bad_status) - 0.05).abs() < 0.01);
        assert!(
            plans
                .iter()
                .all(|p| !(p.dropped && (p.delayed || p.wrong_size)))
        );
        assert_eq!(f.plan(123), f.plan(123));
        assert_eq!(FaultConfig::default().plan(5), FaultPlan::default());
    }

    #[test]
    fn bad_configs_are_rejected() {
        let source = || WrenchSource::Constant(Wrench::default());
        for config in [
            EmulatorConfig {
                rate_hz: 0.0,
                ..EmulatorConfig::ephemeral()
            },
            EmulatorConfig {
                buffer_size: 41,
                ..EmulatorConfig::ephemeral()
            },
            EmulatorConfig {
                faults: FaultConfig {
                    loss: 1.5,
                    ..FaultConfig::default()
                },
                ..EmulatorConfig::ephemeral()
            },
            EmulatorConfig {
                calibration: CalibrationInfo::si(0, 1),
                ..EmulatorConfig::ephemeral()
            },
        ] {
            assert!(matches!(
                NetFtEmulator::spawn(config, source()),
                Err(Error::InvalidParameter { .. })
            ));
        }
    }

    #[test]
    fn streams_exact_bytes_to_a_raw_client() {
        let w = Wrench::new(
            Vector3::new(1.0, -2.0, 0.5),
            Vector3::new(0.0, 0.25, -0.125),
        );
        let emu = NetFtEmulator::spawn(
            EmulatorConfig {
                rate_hz: 2000.0,
                ..EmulatorConfig::ephemeral()
            },
            WrenchSource::Constant(w),
        )
        .unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        // A malformed request is ignored; then three records, real time.
        client
            .send_to(&[0x12, 0x34, 0, 2], emu.local_addr())
            .unwrap();
        client
            .send_to(
                &RdtRequest::new(Command::StartRealTime, 3).encode(),
                emu.local_addr(),
            )
            .unwrap();
        let mut buf = [0u8; 2048];
        for seq in 1..=3u32 {
            let n = client.recv(&mut buf).unwrap();
            assert_eq!(n, 36);
            let r = RdtRecord::decode(&buf[..n]).unwrap();
            assert_eq!(r.rdt_sequence, seq);
            assert_eq!(r.status, 0);
            assert_eq!(
                r.counts,
                [1_000_000, -2_000_000, 500_000, 0, 250_000, -125_000]
            );
        }
        // Buffered: two datagrams of 10 records, the second's sequence continuing.
        client
            .send_to(
                &RdtRequest::new(Command::StartBuffered, 20).encode(),
                emu.local_addr(),
            )
            .unwrap();
        for first in [1u32, 11] {
            let n = client.recv(&mut buf).unwrap();
            assert_eq!(n, 360);
            let seqs: Vec<u32> = super::super::codec::decode_datagram(&buf[..n])
                .unwrap()
                .map(|r| r.rdt_sequence)
                .collect();
            assert_eq!(seqs, (first..first + 10).collect::<Vec<_>>());
        }
        let stats = emu.shutdown().unwrap();
        assert_eq!(stats.bad_requests, 1);
        assert_eq!(stats.streams, 2);
        assert_eq!(stats.records, 23);
    }
}
