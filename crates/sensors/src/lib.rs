//! The I/O of membrane: the ATI Net F/T driver, MCAP recording and replay, ROS 2 decoding.
//!
//! The types and hardware traits these drivers speak live in `membrane-core` ([`membrane_core`]):
//! [`netft`] is the ATI Net F/T driver (RDT over UDP, a [`membrane_core::WrenchSensor`]) and an
//! emulator that speaks the same bytes; [`record`] writes and reads MCAP datasets and episode logs
//! (Foxglove schemas, ROS 2 bags) and replays them through the core's traits.
//!
//! Errors are the core's [`Error`] (re-exported here), so a driver's error reaches a caller
//! through the traits unchanged.
//!
//! ```
//! use membrane_core::math::Vector3;
//! use membrane_core::{Wrench, WrenchSample};
//! use membrane_sensors::record::{McapReader, Recorder, RecorderOptions, decode};
//!
//! let mut rec =
//!     Recorder::new("mem", std::io::Cursor::new(Vec::new()), RecorderOptions::default()).unwrap();
//! let sample = WrenchSample {
//!     frame_id: "ft_sensor".into(),
//!     seq: 1,
//!     stamp_sensor_ns: 0,
//!     stamp_host_ns: 5,
//!     wrench: Wrench::new(Vector3::new(1.0, 0.0, 0.0), Vector3::zeros()),
//! };
//! rec.wrench("/wrist_ft/wrench", &sample).unwrap();
//! let bytes = rec.finish().unwrap().into_inner();
//! let msg = McapReader::from_bytes("mem", bytes).next().unwrap().unwrap();
//! assert_eq!(decode::wrench_sample(&msg, 0).unwrap(), sample);
//! ```
#![warn(missing_docs)]

pub mod error;
pub mod netft;
pub mod record;

pub use error::{Error, Result};
