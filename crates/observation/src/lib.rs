//! The observation model `g`: membrane state to grasped tool pose.
//!
//! Paper Sec. 3.3 and appendix "Observation Model Implementation": the two deformation maps are
//! deprojected into the grasp frame, the most deformed pixels form the *imprint*
//! ([`imprint`]), a point-to-point ICP registers the tool model to it ([`icp`], against the
//! tool's surface in [`surface`]), and when the wrist wrench shows contact the estimate is moved
//! onto the object-environment contact manifold ([`contact`]). [`ObservationModel`] runs the
//! chain on one state or, in parallel and without allocating, on a batch of them.
//!
//! Frames and units: the grasp frame G of `membrane-scene` (x the grasp axis, z from palm to
//! fingertips), poses `x_grasp_tool`, SI units.
//!
//! ```
//! use membrane_observation::{Deformation, ObservationConfig, ObservationInput, ObservationModel};
//! use membrane_observation::synthetic::render_deformation;
//! use membrane_scene::{GripperModel, ToolBuilder};
//! use membrane_core::Side;
//! use membrane_core::math::planar_pose;
//!
//! // A 14 mm rod, 120 mm long, built by the scene (the URDF loader's shapes and sampler).
//! let tool = ToolBuilder::cylinder("rod", 0.12, 0.007).build()?;
//! let gripper = GripperModel::load_default()?;
//! let model = ObservationModel::with_nominal_rest(&tool, gripper.clone(), ObservationConfig::default())?;
//!
//! // Render the imprint of a known pose and estimate it back.
//! let width = 0.02;
//! let truth = planar_pose(0.004, -0.003, 0.3);
//! let maps = Side::BOTH.map(|s| {
//!     render_deformation(&model.extractor().rest()[s.index()], &tool, &truth,
//!                        &gripper.x_grasp_camera(s, width))
//! });
//! let input = ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), width);
//! let est = model.estimate(&input, 7)?;
//! let theta = est.planar.theta_rad;
//! assert!((theta - 0.3).abs() < 2f64.to_radians());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod config;
pub mod consistency;
pub mod contact;
pub mod error;
pub mod icp;
pub mod imprint;
pub mod kdtree;
pub mod model;
pub mod settings;
pub mod surface;
pub mod synthetic;
pub mod wrist;

pub use config::{
    ContactConfig, HypothesesConfig, IcpConfig, IcpVariant, ImprintConfig, ObservationConfig,
    SurfaceConfig,
};
pub use contact::Plane;
pub use error::{Error, Result};
pub use imprint::{Deformation, ImprintExtractor, ImprintStats, LazyUpsampler, RestSurface};
pub use model::{Estimate, EstimateTimes, ObservationInput, ObservationModel, Scratch, item_seed};
pub use settings::ObservationSettings;
pub use surface::{ClosestPoint, PointCloudSurface, ToolSurface};
pub use wrist::{BiasReference, WristModel, WristReading};
