//! The bytes of ATI's Raw Data Transfer (RDT) protocol and of the calibration read over TCP.
//!
//! Everything is big-endian (network order):
//!
//! - Request, host to box, UDP port 49152, 8 bytes: `0x1234: u16 | command: u16 |
//!   sample_count: u32` ([`RdtRequest`]; a count of 0 means "until stopped").
//! - Record, box to host, 36 bytes: `rdt_sequence: u32 | ft_sequence: u32 | status: u32 |
//!   Fx Fy Fz Tx Ty Tz: i32` in counts ([`RdtRecord`]). Real-time streaming sends one record per
//!   datagram, buffered streaming several.
//! - Calibration, TCP port 49151: a 20-byte command whose first byte is 1 (`READCALINFO`, the
//!   rest zero), answered by 24 bytes: `0x1234: u16 | force_units: u8 | torque_units: u8 |
//!   counts_per_force: u32 | counts_per_torque: u32 | scale_factors: [u16; 6]`
//!   ([`CalibrationInfo`]).

use crate::error::{Error, Result};
use membrane_core::math::Vector3;
use membrane_core::wrench::Wrench;
use serde::{Deserialize, Serialize};

/// The header word of every RDT request and calibration response.
pub const RDT_HEADER: u16 = 0x1234;
/// Length of an RDT request, bytes.
pub const REQUEST_LEN: usize = 8;
/// Length of one RDT record, bytes.
pub const RECORD_LEN: usize = 36;
/// Most records a datagram may carry (a 1472-byte UDP payload on a 1500-byte MTU holds 40).
pub const MAX_RECORDS_PER_DATAGRAM: usize = 40;
/// Length of a TCP command, bytes.
pub const TCP_COMMAND_LEN: usize = 20;
/// The TCP command that reads the calibration information.
pub const TCP_READ_CALIBRATION: u8 = 1;
/// Length of the TCP calibration response, bytes.
pub const CALIBRATION_LEN: usize = 24;

/// An RDT command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    /// `0x0000`: stop streaming.
    Stop,
    /// `0x0002`: start high-speed real-time streaming, one record per datagram.
    StartRealTime,
    /// `0x0003`: start high-speed buffered streaming, several records per datagram.
    StartBuffered,
    /// `0x0041`: reset the box's threshold latch.
    ResetLatch,
    /// `0x0042`: set the box's software bias to the current load.
    SetBias,
}

impl Command {
    /// The command's code on the wire.
    pub fn code(self) -> u16 {
        match self {
            Command::Stop => 0x0000,
            Command::StartRealTime => 0x0002,
            Command::StartBuffered => 0x0003,
            Command::ResetLatch => 0x0041,
            Command::SetBias => 0x0042,
        }
    }

    /// The command with code `code`, if it is one of these.
    pub fn from_code(code: u16) -> Option<Command> {
        Some(match code {
            0x0000 => Command::Stop,
            0x0002 => Command::StartRealTime,
            0x0003 => Command::StartBuffered,
            0x0041 => Command::ResetLatch,
            0x0042 => Command::SetBias,
            _ => return None,
        })
    }
}

/// A request from host to box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RdtRequest {
    /// What to do.
    pub command: Command,
    /// For the start commands, how many records to send; 0 streams until stopped.
    pub sample_count: u32,
}

impl RdtRequest {
    /// A request.
    pub fn new(command: Command, sample_count: u32) -> Self {
        Self {
            command,
            sample_count,
        }
    }

    /// The request's 8 bytes.
    pub fn encode(&self) -> [u8; REQUEST_LEN] {
        let mut b = [0u8; REQUEST_LEN];
        b[0..2].copy_from_slice(&RDT_HEADER.to_be_bytes());
        b[2..4].copy_from_slice(&self.command.code().to_be_bytes());
        b[4..8].copy_from_slice(&self.sample_count.to_be_bytes());
        b
    }

    /// Decodes a request: exactly 8 bytes, header `0x1234`, a known command.
    pub fn decode(bytes: &[u8]) -> Result<Self> {
        let b: &[u8; REQUEST_LEN] = bytes.try_into().map_err(|_| Error::SizeMismatch {
            what: "rdt request bytes".to_owned(),
            expected: REQUEST_LEN,
            got: bytes.len(),
        })?;
        let header = u16::from_be_bytes([b[0], b[1]]);
        if header != RDT_HEADER {
            return Err(Error::Protocol {
                what: "rdt request".to_owned(),
                reason: format!("header 0x{header:04x}, expected 0x{RDT_HEADER:04x}"),
            });
        }
        let code = u16::from_be_bytes([b[2], b[3]]);
        let command = Command::from_code(code).ok_or_else(|| Error::Protocol {
            what: "rdt request".to_owned(),
            reason: format!("unknown command 0x{code:04x}"),
        })?;
        Ok(Self {
            command,
            sample_count: u32::from_be_bytes([b[4], b[5], b[6], b[7]]),
        })
    }
}

/// One RDT record: sequence numbers, status and the six channels in counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct RdtRecord {
    /// Position of the record in its stream, from 1, wrapping at 2^32.
    pub rdt_sequence: u32,
    /// The box's internal sample number, wrapping at 2^32.
    pub ft_sequence: u32,
    /// System status word; 0 is healthy, anything else a fault.
    pub status: u32,
    /// `[Fx, Fy, Fz, Tx, Ty, Tz]` in counts.
    pub counts: [i32; 6],
}

impl RdtRecord {
    /// The record's 36 bytes.
    pub fn encode(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        b[0..4].copy_from_slice(&self.rdt_sequence.to_be_bytes());
        b[4..8].copy_from_slice(&self.ft_sequence.to_be_bytes());
        b[8..12].copy_from_slice(&self.status.to_be_bytes());
        for (i, c) in self.counts.iter().enumerate() {
            b[12 + 4 * i..16 + 4 * i].copy_from_slice(&c.to_be_bytes());
        }
        b
    }

    /// Decodes exactly one record (36 bytes).
    pub fn decode(bytes: &[u8]) -> Result<Self> {
        let b: &[u8; RECORD_LEN] = bytes.try_into().map_err(|_| Error::SizeMismatch {
            what: "rdt record bytes".to_owned(),
            expected: RECORD_LEN,
            got: bytes.len(),
        })?;
        Ok(Self::from_array(b))
    }

    fn from_array(b: &[u8; RECORD_LEN]) -> Self {
        let word = |i: usize| [b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]];
        Self {
            rdt_sequence: u32::from_be_bytes(word(0)),
            ft_sequence: u32::from_be_bytes(word(1)),
            status: u32::from_be_bytes(word(2)),
            counts: std::array::from_fn(|i| i32::from_be_bytes(word(3 + i))),
        }
    }

    /// The wrench these counts stand for under `calibration`, N and N m.
    pub fn wrench(&self, calibration: &Calibration) -> Wrench {
        let c = self.counts.map(f64::from);
        Wrench::new(
            Vector3::new(c[0], c[1], c[2]) / calibration.counts_per_force,
            Vector3::new(c[3], c[4], c[5]) / calibration.counts_per_torque,
        )
    }

    /// The counts for `wrench` under `calibration`, rounded to the nearest count and saturated
    /// at the `i32` range (non-finite values give 0).
    pub fn counts_for(wrench: &Wrench, calibration: &Calibration) -> [i32; 6] {
        let v = wrench.to_vector6();
        std::array::from_fn(|i| {
            let per = if i < 3 {
                calibration.counts_per_force
            } else {
                calibration.counts_per_torque
            };
            let x = (v[i] * per).round();
            // `as` saturates and maps NaN to 0.
            x as i32
        })
    }
}

/// Splits an RDT datagram into its records.
///
/// Errors: a datagram that is empty, not a whole number of 36-byte records, or longer than
/// [`MAX_RECORDS_PER_DATAGRAM`] records.
pub fn decode_datagram(bytes: &[u8]) -> Result<impl ExactSizeIterator<Item = RdtRecord> + '_> {
    if bytes.is_empty()
        || !bytes.len().is_multiple_of(RECORD_LEN)
        || bytes.len() > RECORD_LEN * MAX_RECORDS_PER_DATAGRAM
    {
        let n = bytes
            .len()
            .div_ceil(RECORD_LEN)
            .clamp(1, MAX_RECORDS_PER_DATAGRAM);
        return Err(Error::SizeMismatch {
            what: "rdt datagram bytes (a whole number of 36-byte records)".to_owned(),
            expected: n * RECORD_LEN,
            got: bytes.len(),
        });
    }
    Ok(bytes.chunks_exact(RECORD_LEN).map(|c| {
        // `chunks_exact` yields exactly RECORD_LEN bytes.
        let mut a = [0u8; RECORD_LEN];
        a.copy_from_slice(c);
        RdtRecord::from_array(&a)
    }))
}

/// Counts per unit used to turn RDT counts into newtons and newton metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Counts per newton.
    pub counts_per_force: f64,
    /// Counts per newton metre.
    pub counts_per_torque: f64,
}

impl Default for Calibration {
    /// 1,000,000 counts per N and per N m, the Net F/T's factory setting with SI units.
    fn default() -> Self {
        Self {
            counts_per_force: 1_000_000.0,
            counts_per_torque: 1_000_000.0,
        }
    }
}

impl Calibration {
    /// Checks that both factors are finite and positive.
    pub fn check(&self) -> Result<()> {
        for (field, v) in [
            ("counts_per_force", self.counts_per_force),
            ("counts_per_torque", self.counts_per_torque),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidParameter {
                    field: field.to_owned(),
                    reason: format!("{v} is not a positive finite number"),
                });
            }
        }
        Ok(())
    }
}

/// Force unit codes of the Net F/T's calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceUnit {
    /// 1: pound-force.
    PoundForce,
    /// 2: newton.
    Newton,
    /// 3: kilopound-force.
    KilopoundForce,
    /// 4: kilonewton.
    Kilonewton,
    /// 5: kilogram-force.
    KilogramForce,
    /// 6: gram-force.
    GramForce,
}

impl ForceUnit {
    /// The unit's code on the wire.
    pub fn code(self) -> u8 {
        self as u8 + 1
    }

    /// The unit with code `code`.
    pub fn from_code(code: u8) -> Option<Self> {
        use ForceUnit::*;
        [
            PoundForce,
            Newton,
            KilopoundForce,
            Kilonewton,
            KilogramForce,
            GramForce,
        ]
        .get(usize::from(code).checked_sub(1)?)
        .copied()
    }

    /// Newtons per unit.
    pub fn newtons(self) -> f64 {
        const LBF_N: f64 = 4.448_221_615_260_5;
        const G0: f64 = 9.806_65;
        match self {
            ForceUnit::PoundForce => LBF_N,
            ForceUnit::Newton => 1.0,
            ForceUnit::KilopoundForce => 1000.0 * LBF_N,
            ForceUnit::Kilonewton => 1000.0,
            ForceUnit::KilogramForce => G0,
            ForceUnit::GramForce => G0 / 1000.0,
        }
    }
}

/// Torque unit codes of the Net F/T's calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TorqueUnit {
    /// 1: pound-force inch.
    PoundForceInch,
    /// 2: pound-force foot.
    PoundForceFoot,
    /// 3: newton metre.
    NewtonMetre,
    /// 4: newton millimetre.
    NewtonMillimetre,
    /// 5: kilogram-force centimetre.
    KilogramForceCentimetre,
    /// 6: kilonewton metre.
    KilonewtonMetre,
}

impl TorqueUnit {
    /// The unit's code on the wire.
    pub fn code(self) -> u8 {
        self as u8 + 1
    }

    /// The unit with code `code`.
    pub fn from_code(code: u8) -> Option<Self> {
        use TorqueUnit::*;
        [
            PoundForceInch,
            PoundForceFoot,
            NewtonMetre,
            NewtonMillimetre,
            KilogramForceCentimetre,
            KilonewtonMetre,
        ]
        .get(usize::from(code).checked_sub(1)?)
        .copied()
    }

    /// Newton metres per unit.
    pub fn newton_metres(self) -> f64 {
        const LBF_N: f64 = 4.448_221_615_260_5;
        match self {
            TorqueUnit::PoundForceInch => LBF_N * 0.0254,
            TorqueUnit::PoundForceFoot => LBF_N * 0.3048,
            TorqueUnit::NewtonMetre => 1.0,
            TorqueUnit::NewtonMillimetre => 0.001,
            TorqueUnit::KilogramForceCentimetre => 9.806_65 * 0.01,
            TorqueUnit::KilonewtonMetre => 1000.0,
        }
    }
}

/// The calibration information the box reports over TCP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CalibrationInfo {
    /// The unit the box's counts per force refer to.
    pub force_units: ForceUnit,
    /// The unit the box's counts per torque refer to.
    pub torque_units: TorqueUnit,
    /// Counts per force unit.
    pub counts_per_force: u32,
    /// Counts per torque unit.
    pub counts_per_torque: u32,
    /// Per-channel scale factors for the box's 16-bit TCP readings (unused by RDT).
    pub scale_factors: [u16; 6],
}

impl CalibrationInfo {
    /// Calibration information for SI units.
    pub fn si(counts_per_force: u32, counts_per_torque: u32) -> Self {
        Self {
            force_units: ForceUnit::Newton,
            torque_units: TorqueUnit::NewtonMetre,
            counts_per_force,
            counts_per_torque,
            scale_factors: [1; 6],
        }
    }

    /// The counts per newton and per newton metre this information amounts to.
    ///
    /// Errors: a zero count factor.
    pub fn to_calibration(&self) -> Result<Calibration> {
        let cal = Calibration {
            counts_per_force: f64::from(self.counts_per_force) / self.force_units.newtons(),
            counts_per_torque: f64::from(self.counts_per_torque)
                / self.torque_units.newton_metres(),
        };
        cal.check()?;
        Ok(cal)
    }

    /// The 24-byte response.
    pub fn encode(&self) -> [u8; CALIBRATION_LEN] {
        let mut b = [0u8; CALIBRATION_LEN];
        b[0..2].copy_from_slice(&RDT_HEADER.to_be_bytes());
        b[2] = self.force_units.code();
        b[3] = self.torque_units.code();
        b[4..8].copy_from_slice(&self.counts_per_force.to_be_bytes());
        b[8..12].copy_from_slice(&self.counts_per_torque.to_be_bytes());
        for (i, s) in self.scale_factors.iter().enumerate() {
            b[12 + 2 * i..14 + 2 * i].copy_from_slice(&s.to_be_bytes());
        }
        b
    }

    /// Decodes the 24-byte response: header `0x1234`, known unit codes.
    pub fn decode(bytes: &[u8]) -> Result<Self> {
        let b: &[u8; CALIBRATION_LEN] = bytes.try_into().map_err(|_| Error::SizeMismatch {
            what: "net f/t calibration response bytes".to_owned(),
            expected: CALIBRATION_LEN,
            got: bytes.len(),
        })?;
        let bad = |reason: String| Error::Protocol {
            what: "net f/t calibration response".to_owned(),
            reason,
        };
        let header = u16::from_be_bytes([b[0], b[1]]);
        if header != RDT_HEADER {
            return Err(bad(format!(
                "header 0x{header:04x}, expected 0x{RDT_HEADER:04x}"
            )));
        }
        let force_units = ForceUnit::from_code(b[2])
            .ok_or_else(|| bad(format!("unknown force unit code {}", b[2])))?;
        let torque_units = TorqueUnit::from_code(b[3])
            .ok_or_else(|| bad(format!("unknown torque unit code {}", b[3])))?;
        Ok(Self {
            force_units,
            torque_units,
            counts_per_force: u32::from_be_bytes([b[4], b[5], b[6], b[7]]),
            counts_per_torque: u32::from_be_bytes([b[8], b[9], b[10], b[11]]),
            scale_factors: std::array::from_fn(|i| {
                u16::from_be_bytes([b[12 + 2 * i], b[13 + 2 * i]])
            }),
        })
    }
}

/// The 20-byte TCP command that asks for the calibration information.
pub fn calibration_request() -> [u8; TCP_COMMAND_LEN] {
    let mut b = [0u8; TCP_COMMAND_LEN];
    b[0] = TCP_READ_CALIBRATION;
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_bytes() {
        let cases = [
            (Command::Stop, 0, [0x12, 0x34, 0x00, 0x00, 0, 0, 0, 0]),
            (
                Command::StartRealTime,
                0,
                [0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0],
            ),
            (
                Command::StartBuffered,
                0x0102_0304,
                [0x12, 0x34, 0x00, 0x03, 1, 2, 3, 4],
            ),
            (Command::ResetLatch, 0, [0x12, 0x34, 0x00, 0x41, 0, 0, 0, 0]),
            (Command::SetBias, 0, [0x12, 0x34, 0x00, 0x42, 0, 0, 0, 0]),
        ];
        for (command, count, bytes) in cases {
            let r = RdtRequest::new(command, count);
            assert_eq!(r.encode(), bytes, "{command:?}");
            assert_eq!(RdtRequest::decode(&bytes).unwrap(), r);
        }
    }

    #[test]
    fn bad_requests_are_errors() {
        assert!(matches!(
            RdtRequest::decode(&[0x12, 0x34, 0, 2, 0, 0, 0]),
            Err(Error::SizeMismatch {
                expected: 8,
                got: 7,
                ..
            })
        ));
        assert!(matches!(
            RdtRequest::decode(&[0x43, 0x21, 0, 2, 0, 0, 0, 0]),
            Err(Error::Protocol { .. })
        ));
        assert!(matches!(
            RdtRequest::decode(&[0x12, 0x34, 0, 9, 0, 0, 0, 0]),
            Err(Error::Protocol { .. })
        ));
    }

    #[test]
    fn record_bytes() {
        let r = RdtRecord {
            rdt_sequence: 0x0102_0304,
            ft_sequence: 0xfffe_fdfc,
            status: 0x8000_0001,
            counts: [1, -1, 1_000_000, -2_000_000, i32::MAX, i32::MIN],
        };
        #[rustfmt::skip]
        let bytes: [u8; 36] = [
            0x01, 0x02, 0x03, 0x04,
            0xff, 0xfe, 0xfd, 0xfc,
            0x80, 0x00, 0x00, 0x01,
            0x00, 0x00, 0x00, 0x01,
            0xff, 0xff, 0xff, 0xff,
            0x00, 0x0f, 0x42, 0x40,
            0xff, 0xe1, 0x7b, 0x80,
            0x7f, 0xff, 0xff, 0xff,
            0x80, 0x00, 0x00, 0x00,
        ];
        assert_eq!(r.encode(), bytes);
        assert_eq!(RdtRecord::decode(&bytes).unwrap(), r);
        for n in [0, 35, 37, 72] {
            assert!(matches!(
                RdtRecord::decode(&vec![0; n]),
                Err(Error::SizeMismatch { expected: 36, .. })
            ));
        }
    }

    #[test]
    fn datagrams_hold_whole_records() {
        let recs: Vec<RdtRecord> = (1..=3)
            .map(|i| RdtRecord {
                rdt_sequence: i,
                ..Default::default()
            })
            .collect();
        let bytes: Vec<u8> = recs.iter().flat_map(|r| r.encode()).collect();
        let back: Vec<RdtRecord> = decode_datagram(&bytes).unwrap().collect();
        assert_eq!(back, recs);
        for n in [0, 1, 35, 37, 71, 36 * 41] {
            assert!(decode_datagram(&vec![0; n]).is_err(), "{n} bytes");
        }
        assert_eq!(decode_datagram(&vec![0; 36 * 40]).unwrap().len(), 40);
    }

    #[test]
    fn counts_to_si_and_back() {
        let cal = Calibration::default();
        let w = Wrench::new(
            Vector3::new(1.5, -2.25, 3.0),
            Vector3::new(0.125, -0.25, 0.5),
        );
        let counts = RdtRecord::counts_for(&w, &cal);
        assert_eq!(
            counts,
            [1_500_000, -2_250_000, 3_000_000, 125_000, -250_000, 500_000]
        );
        let r = RdtRecord {
            counts,
            ..Default::default()
        };
        assert_eq!(r.wrench(&cal), w);
        // Saturation and non-finite values.
        let big = Wrench::new(Vector3::new(1e9, -1e9, f64::NAN), Vector3::zeros());
        assert_eq!(
            RdtRecord::counts_for(&big, &cal)[..3],
            [i32::MAX, i32::MIN, 0]
        );
    }

    #[test]
    fn calibration_bytes() {
        let info = CalibrationInfo {
            force_units: ForceUnit::PoundForce,
            torque_units: TorqueUnit::PoundForceInch,
            counts_per_force: 0x0102_0304,
            counts_per_torque: 1_000_000,
            scale_factors: [1, 2, 3, 0x0a0b, 5, 0xffff],
        };
        #[rustfmt::skip]
        let bytes: [u8; 24] = [
            0x12, 0x34, 1, 1,
            0x01, 0x02, 0x03, 0x04,
            0x00, 0x0f, 0x42, 0x40,
            0, 1, 0, 2, 0, 3, 0x0a, 0x0b, 0, 5, 0xff, 0xff,
        ];
        assert_eq!(info.encode(), bytes);
        assert_eq!(CalibrationInfo::decode(&bytes).unwrap(), info);
        let mut bad = bytes;
        bad[2] = 7;
        assert!(matches!(
            CalibrationInfo::decode(&bad),
            Err(Error::Protocol { .. })
        ));
        bad = bytes;
        bad[0] = 0;
        assert!(CalibrationInfo::decode(&bad).is_err());
        assert!(CalibrationInfo::decode(&bytes[..23]).is_err());
        let req = calibration_request();
        assert_eq!(req[0], 1);
        assert!(req[1..].iter().all(|&b| b == 0));
    }

    #[test]
    fn calibration_units_to_si() {
        let si = CalibrationInfo::si(1_000_000, 2_000_000)
            .to_calibration()
            .unwrap();
        assert_eq!(si.counts_per_force, 1e6);
        assert_eq!(si.counts_per_torque, 2e6);
        let mut imperial = CalibrationInfo::si(4_448_222, 1_000_000);
        imperial.force_units = ForceUnit::PoundForce;
        imperial.torque_units = TorqueUnit::PoundForceInch;
        let cal = imperial.to_calibration().unwrap();
        // 4448222 counts per lbf is about 1e6 counts per N.
        assert!((cal.counts_per_force - 1e6).abs() < 1.0);
        assert!((cal.counts_per_torque - 1e6 / 0.112_984_829).abs() < 10.0);
        assert!(CalibrationInfo::si(0, 1).to_calibration().is_err());
        for code in 1..=6 {
            assert_eq!(ForceUnit::from_code(code).unwrap().code(), code);
            assert_eq!(TorqueUnit::from_code(code).unwrap().code(), code);
        }
        assert!(ForceUnit::from_code(0).is_none() && TorqueUnit::from_code(7).is_none());
    }
}
