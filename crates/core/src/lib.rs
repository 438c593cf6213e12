//! The light core of membrane: the types and traits every other crate shares, with no I/O.
//!
//! Everything downstream of the hardware sees the types of this crate: [`DepthFrame`]s from the
//! two ToF cameras inside the Soft Bubbles, [`WrenchSample`]s from the wrist F/T sensor, the grasp
//! pose from the robot, and the [`MembraneState`] `s_t = (p_t, w_t, r_t)` of the paper built from
//! them. Hardware is reached only through the traits [`DepthCamera`], [`WrenchSensor`] and
//! [`Robot`], one per file, so a simulated backend, a replayed recording and a real driver are
//! interchangeable. [`Side`] names a finger, [`InHandPose`] is the planar pose of a grasped tool.
//!
//! [`processing`] turns raw ToF frames into deformation maps and point clouds (crop, reference,
//! deformation, pooling, bilinear upsampling, deprojection).
//!
//! Drivers and files (the ATI Net F/T driver, MCAP recording and replay, ROS 2 decoding) live in
//! `membrane-sensors`; this crate depends only on nalgebra, serde and thiserror, so models and
//! tasks build without them.
//!
//! Units are SI throughout (metres, newtons, newton metres, radians, nanoseconds for stamps);
//! names carry frames and units (`x_world_grasp`, `depth_m`).
//!
//! ```
//! use membrane_core::math::{Pose3, Vector3};
//! use membrane_core::{ActionBounds, GripperAction, robot_model};
//!
//! let bounds = ActionBounds::new(
//!     GripperAction::new(0.010, 0.0, -0.005, -0.1),
//!     GripperAction::new(0.040, 0.020, 0.005, 0.1),
//! )?;
//! let action = bounds.clamp(GripperAction::new(0.1, 0.05, 0.0, 0.0)).get();
//! assert_eq!(action.grasp_width_m, 0.040);
//! // A grasp facing down (z along world -z): dy is horizontal, +dz presses down.
//! let facing_down = Pose3::new(Vector3::zeros(), Vector3::x() * std::f64::consts::PI);
//! let next = robot_model::next_grasp_pose(&facing_down, &action);
//! assert!((next.translation.vector - Vector3::new(0.0, -0.020, 0.0)).norm() < 1e-12);
//! # Ok::<(), membrane_core::Error>(())
//! ```
#![warn(missing_docs)]

pub mod action;
pub mod camera;
pub mod clock;
pub mod episode;
pub mod error;
pub mod frame;
pub mod hash;
pub mod math;
pub mod processing;
pub mod raster;
pub mod robot;
pub mod robot_model;
pub mod side;
pub mod state;
pub mod wrench;
pub mod wrench_sensor;

pub use action::{ActionBounds, BoundedAction, GripperAction};
pub use camera::DepthCamera;
pub use episode::StateAssembler;
pub use error::{Error, Result};
pub use frame::{CameraInfo, DeformationMap, DepthFrame};
pub use math::InHandPose;
pub use robot::{DEFAULT_MAX_WRIST_FORCE_N, Robot, RobotLimits, StepReport};
pub use side::Side;
pub use state::MembraneState;
pub use wrench::{GRAVITY_M_PER_S2, Payload, Wrench, WrenchSample};
pub use wrench_sensor::{BIAS_SAMPLES, WrenchSensor};
