//! The simulated Soft Bubble world, implementing the `membrane-sensors` traits.
//!
//! A quasi-static, seeded simulator of a parallel gripper with two pressurised membranes
//! (or stiff gel pads) holding a rigid tool against a planar environment:
//!
//! - [`membrane`]: the obstacle problem per bubble (tension, gas, contact pressure, patch);
//! - [`mechanics`]: elasto-plastic in-hand grasp, environment stick/slide, gravity and
//!   Cartesian impedance, solved per substep;
//! - [`render`]: ToF depth images of the deformed membranes;
//! - [`world`]: the state and its ground truth (tool pose, forces), the substeps and the
//!   sensor reads;
//! - [`surface`] and [`ink`]: the environment surface and the ink a marker leaves on it;
//! - [`backend`]: [`SimCamera`], [`SimWrenchSensor`] and [`SimRobot`] over one shared world;
//! - [`experiments`]: the paper's sensor comparison.
//!
//! Model, parameters and calibration: `docs/simulator.md`.
//!
//! ```
//! use membrane_scene::{GripperModel, ToolBuilder};
//! use membrane_core::Side;
//! use membrane_sim::{SimConfig, World};
//! use membrane_core::InHandPose;
//!
//! let mut world = World::new(SimConfig::soft_bubble().unwrap(), GripperModel::load_default().unwrap(), 7).unwrap();
//! let marker = ToolBuilder::cylinder("marker", 0.12, 0.007).mass_kg(0.015).build().unwrap();
//! world.grasp(marker, membrane_core::math::Pose3::identity(), 0.03, InHandPose::default())
//!     .unwrap();
//! let truth = world.ground_truth();
//! assert!(truth.grip_n[0] > 1.0 && !truth.dropped);
//! let frame = world.render(Side::Left, false);
//! assert_eq!((frame.width, frame.height), (224, 171));
//! ```
#![warn(missing_docs)]

pub mod backend;
pub mod config;
pub mod error;
pub mod experiments;
pub mod geometry;
pub mod ink;
mod ink_png;
pub mod mechanics;
pub mod membrane;
pub mod render;
pub mod surface;
pub mod world;

pub use backend::{Oracle, SimBackend, SimCamera, SimRobot, SimWrenchSensor};
pub use config::SimConfig;
pub use error::{Error, Result};
pub use ink::InkMask;
pub use membrane::ContactStats;
pub use surface::InkedSurface;
pub use world::{GroundTruth, HiddenState, World};
