//! The Net F/T driver: RDT streaming over UDP, as a [`WrenchSensor`].

use super::codec::{
    CALIBRATION_LEN, Calibration, CalibrationInfo, Command, MAX_RECORDS_PER_DATAGRAM, RECORD_LEN,
    RdtRecord, RdtRequest, calibration_request, decode_datagram,
};
use super::sequence::{SequenceCounts, SequenceTracker};
use super::{RDT_PORT, TCP_PORT};
use crate::error::{Error, Result};
use membrane_core::wrench::{Wrench, WrenchSample};
use membrane_core::wrench_sensor::WrenchSensor;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpStream, UdpSocket};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How the box streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StreamMode {
    /// Command `0x0002`: one record per datagram, lowest latency.
    #[default]
    RealTime,
    /// Command `0x0003`: several records per datagram (the box's RDT buffer size), fewer packets.
    Buffered,
}

/// Where the counts per force and torque come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum CalibrationSource {
    /// Given in the config, in counts per N and per N m.
    Config {
        /// Counts per newton.
        counts_per_force: f64,
        /// Counts per newton metre.
        counts_per_torque: f64,
    },
    /// Read from the box's calibration over TCP (`READCALINFO`) and converted to SI from the
    /// units it reports.
    Tcp {
        /// The box's TCP port (49151).
        port: u16,
        /// Connect and read timeout, milliseconds.
        timeout_ms: u64,
    },
}

impl Default for CalibrationSource {
    /// 1,000,000 counts per N and per N m.
    fn default() -> Self {
        let c = Calibration::default();
        CalibrationSource::Config {
            counts_per_force: c.counts_per_force,
            counts_per_torque: c.counts_per_torque,
        }
    }
}

/// How [`WrenchSensor::bias`] zeroes the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BiasMode {
    /// Average this many fresh records and subtract the mean in the driver (the default: it
    /// averages noise out, and a lost UDP datagram cannot leave the sensor silently unbiased).
    Software {
        /// Records averaged.
        samples: usize,
    },
    /// Send command `0x0042` so the box biases itself at its current reading, then discard what
    /// arrives during `settle_ms` (records already in flight were not biased).
    Device {
        /// Time to let the command take effect, milliseconds.
        settle_ms: u64,
    },
}

impl Default for BiasMode {
    fn default() -> Self {
        BiasMode::Software { samples: 100 }
    }
}

/// Configuration of a [`NetFt`] driver.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetFtConfig {
    /// The box's RDT address (factory default `192.168.1.1:49152`).
    pub address: SocketAddr,
    /// Local address to bind; `None` binds an ephemeral port on all interfaces.
    pub bind: Option<SocketAddr>,
    /// The frame wrenches are expressed in.
    pub frame_id: String,
    /// Counts per force and torque.
    pub calibration: CalibrationSource,
    /// Real-time or buffered streaming.
    pub mode: StreamMode,
    /// Records to request per start; 0 streams until stopped.
    pub sample_count: u32,
    /// How long [`NetFt::read_record`] waits for a record, milliseconds.
    pub read_timeout_ms: u64,
    /// How long each start request waits for the first record, milliseconds.
    pub start_timeout_ms: u64,
    /// Start requests re-sent after the first one goes unanswered.
    pub start_retries: u32,
    /// How biasing works.
    pub bias: BiasMode,
    /// Once the box reports a non-zero status, fail every read until [`NetFt::clear_status`].
    pub latch_status: bool,
    /// The box's internal sample rate: with it, sensor stamps are derived from `ft_sequence`;
    /// without it they are 0.
    pub ft_sample_rate_hz: Option<f64>,
}

impl Default for NetFtConfig {
    fn default() -> Self {
        Self {
            address: SocketAddr::new(IpAddr::V4(Ipv4Addr::new(192, 168, 1, 1)), RDT_PORT),
            bind: None,
            frame_id: "ft_sensor".to_owned(),
            calibration: CalibrationSource::default(),
            mode: StreamMode::RealTime,
            sample_count: 0,
            read_timeout_ms: 100,
            start_timeout_ms: 250,
            start_retries: 3,
            bias: BiasMode::default(),
            latch_status: true,
            ft_sample_rate_hz: None,
        }
    }
}

impl NetFtConfig {
    /// The default config for a box at `address`.
    pub fn new(address: SocketAddr) -> Self {
        Self {
            address,
            ..Self::default()
        }
    }

    /// Checks ranges: non-zero port, timeouts and sample counts, positive rates and factors.
    pub fn check(&self) -> Result<()> {
        let bad = |field: &str, reason: String| {
            Err(Error::InvalidParameter {
                field: format!("net f/t {field}"),
                reason,
            })
        };
        if self.address.port() == 0 {
            return bad("address", format!("{} has port 0", self.address));
        }
        if self.read_timeout_ms == 0 || self.start_timeout_ms == 0 {
            return bad(
                "timeouts",
                "read and start timeouts must be positive".to_owned(),
            );
        }
        match self.bias {
            BiasMode::Software { samples: 0 } => {
                return bad("bias", "software bias needs at least one sample".to_owned());
            }
            BiasMode::Software { .. } | BiasMode::Device { .. } => {}
        }
        if let Some(r) = self.ft_sample_rate_hz
            && !(r.is_finite() && r > 0.0)
        {
            return bad("ft_sample_rate_hz", format!("{r} is not positive"));
        }
        match &self.calibration {
            CalibrationSource::Config {
                counts_per_force,
                counts_per_torque,
            } => Calibration {
                counts_per_force: *counts_per_force,
                counts_per_torque: *counts_per_torque,
            }
            .check(),
            CalibrationSource::Tcp { port, timeout_ms } => {
                if *port == 0 || *timeout_ms == 0 {
                    bad(
                        "calibration",
                        "tcp port and timeout must be non-zero".to_owned(),
                    )
                } else {
                    Ok(())
                }
            }
        }
    }
}

/// Counters of a [`NetFt`] driver since it was made.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NetFtStats {
    /// Datagrams received.
    pub datagrams: u64,
    /// Well-formed records received (fresh or not).
    pub records: u64,
    /// Records returned to the caller.
    pub accepted: u64,
    /// Records that never arrived (see [`super::SequenceTracker`]).
    pub lost: u64,
    /// Records dropped because a newer one had already arrived.
    pub out_of_order: u64,
    /// Records dropped because they arrived twice.
    pub duplicates: u64,
    /// Datagrams dropped because of their size.
    pub malformed: u64,
    /// Records with a non-zero status word.
    pub bad_status: u64,
    /// Reads that timed out.
    pub timeouts: u64,
    /// Start requests sent.
    pub start_attempts: u64,
}

/// A fresh record waiting to be read.
#[derive(Debug, Clone, Copy)]
struct Pending {
    record: RdtRecord,
    extended_seq: u64,
    host_ns: u64,
}

enum Recv {
    Record(Pending),
    TimedOut,
    Refused,
}

/// An ATI Net F/T box streaming RDT records over UDP.
///
/// [`NetFt::connect`] binds a UDP socket connected to the box (so only its datagrams are read),
/// obtains the calibration, and starts streaming with retries. Every datagram is checked:
/// a wrong size is counted in [`NetFtStats::malformed`] and skipped; a stale or duplicate sequence
/// number is counted and skipped; a non-zero status word is returned as
/// [`Error::DeviceStatus`] and, with [`NetFtConfig::latch_status`], latched so that every later
/// read fails until [`NetFt::clear_status`]. Nothing of those is ever returned as a wrench.
/// Dropping the driver sends the stop command.
///
/// Wrenches are in N and N m in [`NetFtConfig::frame_id`]; stamps: host reception time
/// (Unix epoch, ns) and, with [`NetFtConfig::ft_sample_rate_hz`], the box's sample clock.
#[derive(Debug)]
pub struct NetFt {
    config: NetFtConfig,
    device: String,
    socket: UdpSocket,
    calibration: Calibration,
    tracker: SequenceTracker,
    stats: NetFtStats,
    latched: u32,
    bias_wrench: Wrench,
    queue: VecDeque<Pending>,
    buf: Vec<u8>,
    last: Option<RdtRecord>,
    ft_extended: Option<(u32, u64)>,
    streaming: bool,
}

impl NetFt {
    /// Connects to the box described by `config` and starts streaming.
    ///
    /// Errors: an invalid config, a socket error, an unreadable calibration, or no record after
    /// all start attempts ([`Error::Timeout`]).
    pub fn connect(config: NetFtConfig) -> Result<Self> {
        config.check()?;
        let device = format!("net f/t {}", config.address);
        let bind = config.bind.unwrap_or_else(|| {
            let ip = match config.address {
                SocketAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
                SocketAddr::V6(_) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
            };
            SocketAddr::new(ip, 0)
        });
        let io = |what: &str, source| Error::Io {
            context: format!("{device}: {what}"),
            source,
        };
        let socket = UdpSocket::bind(bind).map_err(|e| io(&format!("bind {bind}"), e))?;
        socket
            .connect(config.address)
            .map_err(|e| io("connect", e))?;
        let calibration = match &config.calibration {
            CalibrationSource::Config {
                counts_per_force,
                counts_per_torque,
            } => Calibration {
                counts_per_force: *counts_per_force,
                counts_per_torque: *counts_per_torque,
            },
            CalibrationSource::Tcp { port, timeout_ms } => read_calibration(
                SocketAddr::new(config.address.ip(), *port),
                Duration::from_millis(*timeout_ms),
            )?
            .to_calibration()?,
        };
        let mut driver = Self {
            config,
            device,
            socket,
            calibration,
            tracker: SequenceTracker::new(),
            stats: NetFtStats::default(),
            latched: 0,
            bias_wrench: Wrench::default(),
            queue: VecDeque::with_capacity(MAX_RECORDS_PER_DATAGRAM * 4),
            // One byte more than the largest valid datagram, so an oversized one shows as such.
            buf: vec![0; RECORD_LEN * MAX_RECORDS_PER_DATAGRAM + 1],
            last: None,
            ft_extended: None,
            streaming: false,
        };
        driver.start()?;
        Ok(driver)
    }

    /// (Re)starts streaming: sends the start command and waits for the first record, re-sending
    /// up to [`NetFtConfig::start_retries`] times. Sequence tracking starts afresh.
    pub fn start(&mut self) -> Result<()> {
        self.streaming = false;
        self.tracker.restart();
        self.ft_extended = None;
        self.queue.clear();
        self.discard_pending(false)?;
        let command = match self.config.mode {
            StreamMode::RealTime => Command::StartRealTime,
            StreamMode::Buffered => Command::StartBuffered,
        };
        let request = RdtRequest::new(command, self.config.sample_count).encode();
        let attempts = self.config.start_retries.saturating_add(1);
        let per_attempt = Duration::from_millis(self.config.start_timeout_ms);
        for _ in 0..attempts {
            self.stats.start_attempts += 1;
            // A refusal reported on send is a stale ICMP error; the next attempt tells.
            match self.socket.send(&request) {
                Ok(_) => {}
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => {}
                Err(e) => return Err(self.io("send start request", e)),
            }
            let deadline = Instant::now() + per_attempt;
            match self.recv(deadline)? {
                Recv::Record(p) => {
                    self.queue.push_front(p);
                    self.streaming = true;
                    return Ok(());
                }
                Recv::TimedOut => {}
                Recv::Refused => std::thread::sleep(deadline - Instant::now().min(deadline)),
            }
        }
        Err(Error::Timeout {
            device: self.device.clone(),
            waiting_for: format!("rdt record after {attempts} start requests"),
            after_ms: u64::from(attempts) * self.config.start_timeout_ms,
        })
    }

    /// Sends the stop command.
    pub fn stop(&mut self) -> Result<()> {
        self.streaming = false;
        self.send(RdtRequest::new(Command::Stop, 0))
    }

    /// Whether the driver has started a stream (and not stopped it).
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// The next fresh, healthy record and its host reception time (Unix epoch, ns).
    ///
    /// Errors: [`Error::Timeout`] after [`NetFtConfig::read_timeout_ms`],
    /// [`Error::DeviceStatus`] for a faulty record (or while a fault is latched),
    /// [`Error::Device`] when not streaming or when the box's port refuses datagrams.
    pub fn read_record(&mut self) -> Result<(RdtRecord, u64)> {
        let p = self.read_pending()?;
        Ok((p.record, p.host_ns))
    }

    fn read_pending(&mut self) -> Result<Pending> {
        if !self.streaming {
            return Err(Error::Device {
                device: self.device.clone(),
                reason: "not streaming (start was not called or stop was)".to_owned(),
            });
        }
        self.check_latch()?;
        let deadline = Instant::now() + Duration::from_millis(self.config.read_timeout_ms);
        match self.recv(deadline)? {
            Recv::Record(p) => {
                self.check_latch()?;
                if p.record.status != 0 {
                    return Err(Error::DeviceStatus {
                        device: self.device.clone(),
                        status: p.record.status,
                        latched: false,
                    });
                }
                self.stats.accepted += 1;
                self.last = Some(p.record);
                Ok(p)
            }
            Recv::TimedOut => {
                self.stats.timeouts += 1;
                Err(Error::Timeout {
                    device: self.device.clone(),
                    waiting_for: "rdt record".to_owned(),
                    after_ms: self.config.read_timeout_ms,
                })
            }
            Recv::Refused => Err(Error::Device {
                device: self.device.clone(),
                reason: "connection refused: nothing listens on the rdt port".to_owned(),
            }),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> NetFtStats {
        let SequenceCounts {
            lost,
            out_of_order,
            duplicates,
        } = self.tracker.counts();
        NetFtStats {
            lost,
            out_of_order,
            duplicates,
            ..self.stats
        }
    }

    /// The OR of every non-zero status word seen since the last [`NetFt::clear_status`].
    pub fn latched_status(&self) -> u32 {
        self.latched
    }

    /// Clears the latched status here and resets the box's threshold latch (command `0x0041`).
    pub fn clear_status(&mut self) -> Result<()> {
        self.latched = 0;
        self.send(RdtRequest::new(Command::ResetLatch, 0))
    }

    /// The counts per N and per N m in use.
    pub fn calibration(&self) -> Calibration {
        self.calibration
    }

    /// The box's address.
    pub fn address(&self) -> SocketAddr {
        self.config.address
    }

    /// The local address of the driver's socket.
    pub fn local_addr(&self) -> Result<SocketAddr> {
        self.socket
            .local_addr()
            .map_err(|e| self.io("local address", e))
    }

    /// The last record returned.
    pub fn last_record(&self) -> Option<RdtRecord> {
        self.last
    }

    /// The wrench subtracted by software bias (zero with [`BiasMode::Device`]).
    pub fn bias_wrench(&self) -> Wrench {
        self.bias_wrench
    }

    fn check_latch(&self) -> Result<()> {
        if self.config.latch_status && self.latched != 0 {
            return Err(Error::DeviceStatus {
                device: self.device.clone(),
                status: self.latched,
                latched: true,
            });
        }
        Ok(())
    }

    fn io(&self, what: &str, source: std::io::Error) -> Error {
        Error::Io {
            context: format!("{}: {what}", self.device),
            source,
        }
    }

    fn send(&self, request: RdtRequest) -> Result<()> {
        self.socket
            .send(&request.encode())
            .map(|_| ())
            .map_err(|e| self.io(&format!("send {:?}", request.command), e))
    }

    /// A queued record, or datagrams received until one yields a fresh record or `deadline`.
    fn recv(&mut self, deadline: Instant) -> Result<Recv> {
        loop {
            if let Some(p) = self.queue.pop_front() {
                return Ok(Recv::Record(p));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(Recv::TimedOut);
            }
            // A zero timeout means "block forever" to the OS; never pass one.
            let wait = (deadline - now).max(Duration::from_micros(100));
            self.socket
                .set_read_timeout(Some(wait))
                .map_err(|e| self.io("set read timeout", e))?;
            let mut buf = std::mem::take(&mut self.buf);
            let got = self.socket.recv(&mut buf);
            let result = match got {
                Ok(n) => {
                    self.ingest(&buf[..n], host_now_ns());
                    Ok(None)
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                    ) =>
                {
                    Ok(None)
                }
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(Some(Recv::Refused)),
                Err(e) => Err(self.io("receive", e)),
            };
            self.buf = buf;
            if let Some(r) = result? {
                return Ok(r);
            }
        }
    }

    /// Checks one datagram; queues its fresh records.
    fn ingest(&mut self, bytes: &[u8], host_ns: u64) {
        self.stats.datagrams += 1;
        let size_ok = match self.config.mode {
            StreamMode::RealTime => bytes.len() == RECORD_LEN,
            StreamMode::Buffered => true,
        };
        let records = match decode_datagram(bytes) {
            Ok(records) if size_ok => records,
            Ok(_) | Err(_) => {
                self.stats.malformed += 1;
                return;
            }
        };
        for record in records {
            self.stats.records += 1;
            if record.status != 0 {
                self.stats.bad_status += 1;
                self.latched |= record.status;
            }
            if let super::SequenceVerdict::Fresh { extended, .. } =
                self.tracker.observe(record.rdt_sequence)
            {
                self.queue.push_back(Pending {
                    record,
                    extended_seq: extended,
                    host_ns,
                });
            }
        }
    }

    /// Empties the socket (and the queue). With `count`, datagrams go through the usual checks
    /// (so sequence counters stay right) and are then discarded; without, they are dropped
    /// unseen (a previous stream's leftovers).
    fn discard_pending(&mut self, count: bool) -> Result<()> {
        self.socket
            .set_nonblocking(true)
            .map_err(|e| self.io("set non-blocking", e))?;
        let mut buf = std::mem::take(&mut self.buf);
        let mut result = Ok(());
        loop {
            match self.socket.recv(&mut buf) {
                Ok(n) if count => self.ingest(&buf[..n], host_now_ns()),
                Ok(_) => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::ConnectionRefused | ErrorKind::Interrupted
                    ) => {}
                Err(e) => {
                    result = Err(self.io("drain", e));
                    break;
                }
            }
        }
        self.buf = buf;
        self.queue.clear();
        self.socket
            .set_nonblocking(false)
            .map_err(|e| self.io("set blocking", e))?;
        result
    }

    fn sensor_stamp_ns(&mut self, ft_sequence: u32) -> u64 {
        let Some(rate) = self.config.ft_sample_rate_hz else {
            return 0;
        };
        let extended = match self.ft_extended {
            None => u64::from(ft_sequence),
            Some((last, ext)) => {
                let ahead = ft_sequence.wrapping_sub(last);
                if ahead < 1 << 31 {
                    ext + u64::from(ahead)
                } else {
                    ext.saturating_sub(u64::from(last.wrapping_sub(ft_sequence)))
                }
            }
        };
        self.ft_extended = Some((ft_sequence, extended));
        (extended as f64 * 1e9 / rate) as u64
    }
}

impl WrenchSensor for NetFt {
    fn frame_id(&self) -> &str {
        &self.config.frame_id
    }

    fn read(&mut self) -> Result<WrenchSample> {
        let p = self.read_pending()?;
        let stamp_sensor_ns = self.sensor_stamp_ns(p.record.ft_sequence);
        Ok(WrenchSample {
            frame_id: self.config.frame_id.clone(),
            seq: p.extended_seq,
            stamp_sensor_ns,
            stamp_host_ns: p.host_ns,
            wrench: p.record.wrench(&self.calibration) - self.bias_wrench,
        })
    }

    fn bias(&mut self) -> Result<()> {
        match self.config.bias {
            BiasMode::Software { samples } => {
                let mut sum = Wrench::default();
                for _ in 0..samples {
                    let (r, _) = self.read_record()?;
                    sum = sum + r.wrench(&self.calibration);
                }
                let n = samples as f64;
                self.bias_wrench = Wrench::new(sum.force_n / n, sum.torque_nm / n);
                Ok(())
            }
            BiasMode::Device { settle_ms } => {
                self.send(RdtRequest::new(Command::SetBias, 0))?;
                std::thread::sleep(Duration::from_millis(settle_ms));
                self.discard_pending(true)?;
                self.bias_wrench = Wrench::default();
                Ok(())
            }
        }
    }
}

impl Drop for NetFt {
    fn drop(&mut self) {
        if self.streaming {
            // Best effort: the box stops by itself when nobody asks again, and a failed send
            // here has nobody to report to.
            let _ = self.stop();
        }
    }
}

/// Reads the box's calibration information over TCP (`READCALINFO`).
///
/// Errors: [`Error::Timeout`] when the box does not answer within `timeout`, [`Error::Io`] for
/// other socket errors, [`Error::Protocol`] or [`Error::SizeMismatch`] for a malformed answer.
pub fn read_calibration(address: SocketAddr, timeout: Duration) -> Result<CalibrationInfo> {
    let device = format!("net f/t calibration {address}");
    let fail = |what: &str, e: std::io::Error| {
        if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock) {
            Error::Timeout {
                device: device.clone(),
                waiting_for: what.to_owned(),
                after_ms: timeout.as_millis().try_into().unwrap_or(u64::MAX),
            }
        } else {
            Error::Io {
                context: format!("{device}: {what}"),
                source: e,
            }
        }
    };
    let mut stream =
        TcpStream::connect_timeout(&address, timeout).map_err(|e| fail("connection", e))?;
    stream
        .set_read_timeout(Some(timeout))
        .and_then(|()| stream.set_write_timeout(Some(timeout)))
        .map_err(|e| fail("socket setup", e))?;
    stream
        .write_all(&calibration_request())
        .map_err(|e| fail("calibration request", e))?;
    let mut answer = [0u8; CALIBRATION_LEN];
    let mut got = 0;
    while got < CALIBRATION_LEN {
        match stream.read(&mut answer[got..]) {
            Ok(0) => {
                return Err(Error::SizeMismatch {
                    what: format!("{device}: response (connection closed)"),
                    expected: CALIBRATION_LEN,
                    got,
                });
            }
            Ok(n) => got += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(fail("calibration response", e)),
        }
    }
    CalibrationInfo::decode(&answer)
}

/// The default TCP calibration source (port 49151, 1 s timeout).
pub fn tcp_calibration() -> CalibrationSource {
    CalibrationSource::Tcp {
        port: TCP_PORT,
        timeout_ms: 1000,
    }
}

fn host_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos().try_into().unwrap_or(u64::MAX))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_defaults_and_checks() {
        let c = NetFtConfig::default();
        assert_eq!(c.address.to_string(), "192.168.1.1:49152");
        c.check().unwrap();
        let from_toml: NetFtConfig = serde_json::from_str(
            r#"{"address": "10.0.0.2:49152", "mode": "buffered",
                "calibration": {"source": "tcp", "port": 49151, "timeout_ms": 500},
                "bias": {"kind": "device", "settle_ms": 20}}"#,
        )
        .unwrap();
        assert_eq!(from_toml.mode, StreamMode::Buffered);
        assert_eq!(from_toml.bias, BiasMode::Device { settle_ms: 20 });
        assert_eq!(from_toml.read_timeout_ms, 100);
        for bad in [
            NetFtConfig {
                read_timeout_ms: 0,
                ..c.clone()
            },
            NetFtConfig {
                bias: BiasMode::Software { samples: 0 },
                ..c.clone()
            },
            NetFtConfig {
                calibration: CalibrationSource::Config {
                    counts_per_force: 0.0,
                    counts_per_torque: 1.0,
                },
                ..c.clone()
            },
            NetFtConfig {
                ft_sample_rate_hz: Some(f64::NAN),
                ..c.clone()
            },
            NetFtConfig::new("127.0.0.1:0".parse().unwrap()),
        ] {
            assert!(matches!(
                NetFt::connect(bad),
                Err(Error::InvalidParameter { .. })
            ));
        }
    }

    #[test]
    fn no_box_is_a_timeout_naming_the_address() {
        // A bound but silent socket stands in for a box that does not answer.
        let silent = UdpSocket::bind("127.0.0.1:0").unwrap();
        let address = silent.local_addr().unwrap();
        let err = NetFt::connect(NetFtConfig {
            start_timeout_ms: 20,
            start_retries: 2,
            ..NetFtConfig::new(address)
        })
        .unwrap_err();
        let msg = err.to_string();
        assert!(matches!(err, Error::Timeout { after_ms: 60, .. }), "{msg}");
        assert!(msg.contains(&address.to_string()), "{msg}");
        // Three start requests arrived.
        silent.set_nonblocking(true).unwrap();
        let mut buf = [0u8; 16];
        let mut n = 0;
        while let Ok((len, _)) = silent.recv_from(&mut buf) {
            assert_eq!(
                RdtRequest::decode(&buf[..len]).unwrap(),
                RdtRequest::new(Command::StartRealTime, 0)
            );
            n += 1;
        }
        assert_eq!(n, 3);
    }
}
