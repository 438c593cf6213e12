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
//! use membrane_scene::{GripperModel, Split, ToolKind, ToolModel, ToolShape};
//! use membrane_core::Side;
//! use membrane_core::math::{Point3, Pose3, Vector3, planar_pose};
//! use parry3d_f64::shape::SharedShape;
//!
//! // A 14 mm marker-like cylinder along the tool z axis (parry cylinders run along their y).
//! let tool = ToolModel {
//!     name: "rod".into(), kind: ToolKind::Marker, split: Split::Train,
//!     shapes: vec![ToolShape {
//!         x_tool_shape: Pose3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2),
//!         shape: SharedShape::cylinder(0.06, 0.007),
//!     }],
//!     mass_kg: 0.02, com_tool: Point3::origin(), friction_membrane: 0.8,
//!     friction_environment: 0.4, length_m: 0.12, radius_m: 0.007, marker: None,
//!     points_tool: vec![],
//! };
//! let gripper = GripperModel::soft_bubble();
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
//! # Ok::<(), membrane_observation::Error>(())
//! ```
#![warn(missing_docs)]

pub mod config;
pub mod contact;
pub mod error;
pub mod icp;
pub mod imprint;
pub mod model;
pub mod settings;
pub mod surface;
pub mod synthetic;

pub use config::{
    ContactConfig, IcpConfig, IcpVariant, ImprintConfig, ObservationConfig, SurfaceConfig,
};
pub use contact::Plane;
pub use error::{Error, Result};
pub use imprint::{Deformation, ImprintExtractor, ImprintStats, LazyUpsampler, RestSurface};
pub use model::{Estimate, ObservationInput, ObservationModel, Scratch, item_seed};
pub use settings::ObservationSettings;
pub use surface::{ClosestPoint, PointCloudSurface, ToolSurface};
