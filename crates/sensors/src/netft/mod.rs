//! ATI Net F/T over UDP (RDT): the wire format, a driver and an emulator.
//!
//! - [`codec`]: byte-exact requests, 36-byte records and the TCP calibration read.
//! - [`SequenceTracker`]: lost, late and duplicate records from wrapping sequence numbers.
//! - [`NetFt`]: the driver, a [`membrane_core::WrenchSensor`]; counts per force and torque from the
//!   config (default 1,000,000 per N and per N m) or read from the box over TCP port 49151.
//! - [`NetFtEmulator`]: a UDP server speaking the same bytes, streaming a constant or any
//!   [`membrane_core::WrenchSensor`], with injectable loss, reordering, short datagrams and bad status.
//!
//! ```
//! use membrane_sensors::netft::{EmulatorConfig, NetFt, NetFtConfig, NetFtEmulator, WrenchSource};
//! use membrane_core::{Wrench, WrenchSensor};
//! use membrane_core::math::Vector3;
//!
//! let wrench = Wrench::new(Vector3::new(0.0, 0.0, -4.5), Vector3::new(0.1, 0.0, 0.0));
//! let emulator = NetFtEmulator::spawn(EmulatorConfig::ephemeral(), WrenchSource::Constant(wrench))?;
//! let mut sensor = NetFt::connect(NetFtConfig::new(emulator.local_addr()))?;
//! let sample = sensor.read()?;
//! assert_eq!(sample.wrench, wrench);
//! assert_eq!(sensor.stats().lost, 0);
//! # Ok::<(), membrane_core::Error>(())
//! ```

pub mod codec;
mod driver;
mod emulator;
mod sequence;

pub use codec::{Calibration, CalibrationInfo, Command, RdtRecord, RdtRequest};
pub use driver::{
    BiasMode, CalibrationSource, NetFt, NetFtConfig, NetFtStats, StreamMode, read_calibration,
    tcp_calibration,
};
pub use emulator::{
    EmulatorConfig, EmulatorStats, FaultConfig, FaultPlan, NetFtEmulator, SOURCE_FAULT_STATUS,
    WrenchSource,
};
pub use sequence::{SequenceCounts, SequenceTracker, SequenceVerdict};

/// The box's RDT (UDP) port.
pub const RDT_PORT: u16 = 49152;
/// The box's TCP command port (calibration read).
pub const TCP_PORT: u16 = 49151;
