//! MCAP recording and replay of datasets and episode logs, and reading of ROS 2 bags.
//!
//! - [`Recorder`] writes typed data (depth frames, camera models, wrenches, poses, point clouds,
//!   actions, any JSON) as JSON channels with Foxglove's or our JSON schemas, zstd-chunked and
//!   flushed periodically so that a killed process leaves a readable file.
//! - [`McapReader`] streams the messages of any MCAP file, validating every record before it
//!   allocates or decompresses anything: corrupt input is an [`crate::Error::Recording`] naming the
//!   file and byte offset, never an abort; a truncated file yields every complete message first.
//! - [`decode`] turns messages into [`membrane_core::DepthFrame`], [`membrane_core::CameraInfo`],
//!   [`membrane_core::WrenchSample`] and poses, from our channels and from rosbag2 CDR channels
//!   ([`ros2`], [`cdr`]).
//! - [`ReplayCamera`] and [`ReplayWrench`] play a recording back through the hardware traits.
//! - [`inspect()`] summarises a file (the library half of `membrane inspect`).
//!
//! Channels, schemas and encodings are listed in `docs/formats.md`.
//!
//! ```
//! use membrane_sensors::record::{decode, McapReader, Recorder, RecorderOptions};
//! use membrane_core::{Wrench, WrenchSample};
//! use membrane_core::math::Vector3;
//!
//! let mut rec = Recorder::new("mem", std::io::Cursor::new(Vec::new()), RecorderOptions::default())
//!     .unwrap();
//! let sample = WrenchSample {
//!     frame_id: "ft_sensor".into(),
//!     seq: 3,
//!     stamp_sensor_ns: 10,
//!     stamp_host_ns: 12,
//!     wrench: Wrench::new(Vector3::new(0.0, 0.0, -2.5), Vector3::zeros()),
//! };
//! rec.wrench("/ft/wrench", &sample).unwrap();
//! let bytes = rec.finish().unwrap().into_inner();
//!
//! let msg = McapReader::from_bytes("mem", bytes).next().unwrap().unwrap();
//! assert_eq!(decode::wrench_sample(&msg, 0).unwrap(), sample);
//! ```

pub mod cdr;
pub mod dataset;
pub mod decode;
pub mod inspect;
pub mod read;
pub mod replay;
pub mod ros2;
pub mod schema;
pub mod topics;
pub mod write;

pub use decode::ChannelKind;
pub use inspect::{Inspection, inspect};
pub use read::{Channel, McapReader, ReadLimits, RecordedMessage, Schema};
pub use replay::{ReplayCamera, ReplayWrench};
pub use schema::JsonSchema;
pub use write::{Recorder, RecorderOptions};
