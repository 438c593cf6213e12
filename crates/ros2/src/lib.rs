//! A live ROS 2 backend for membrane over Zenoh, compatible with rmw_zenoh (the ROS 2 RMW of
//! Jazzy and later) and with zenoh-bridge-ros2dds in front of DDS systems, without a ROS
//! installation.
//!
//! - [`type_hash`]: RIHS01 type hashes computed from the message layouts of
//!   [`membrane_sensors::record::ros2`] (the same CDR code the rosbag2 replay uses).
//! - [`keyexpr`], [`attachment`], [`liveliness`]: rmw_zenoh's key expressions, per-sample
//!   attachment and graph tokens.
//! - [`session`]: the Zenoh session (rmw_zenoh's default client of `tcp/localhost:7447`,
//!   endpoints, JSON5 config files, the domain id).
//! - [`node`]: publishers and subscriptions of typed messages.
//! - [`config`]: the backend's TOML configuration; [`pose`]: pose conversions to and from
//!   the wire.
//! - [`backend`]: the cameras, F/T sensor and robot behind the hardware traits; [`bridge`]:
//!   the other side, serving any devices (the simulated world) on the same topics; [`sim`]:
//!   the simulator's side channel (ground truth, feeder) between a bridge and an episode.
//!
//! `docs/ros2.md` lists topics, types and key expressions and how to run against rmw_zenoh.
#![warn(missing_docs)]

pub mod attachment;
pub mod backend;
pub mod bridge;
pub mod config;
pub mod error;
pub mod keyexpr;
pub mod liveliness;
pub mod node;
pub mod pose;
pub mod session;
pub mod sim;
pub mod stream;
pub mod type_hash;

pub use config::Ros2Config;
pub use error::{Error, Result};
pub use keyexpr::KeyMode;
pub use node::Node;
