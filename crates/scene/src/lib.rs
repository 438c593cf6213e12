//! The world's description: gripper frames, Soft Bubble geometry, tools and surfaces.
//!
//! Loaded from URDF files under `assets/` (see `docs/formats.md`, "URDF extension", for the
//! `membrane:` elements that carry what standard URDF cannot: bubble rest shape, friction, marker
//! tips, train/test split). The simulator, the observation model, the object embedding and the
//! task costs all read tools through [`ToolModel`]; `docs/assets.md` lists the shipped tools.
//!
//! ```
//! use membrane_scene::{Catalogue, GripperModel, Split, Surface, ToolKind};
//! use membrane_core::Side;
//!
//! let gripper = GripperModel::load_default()?;
//! let x_grasp_cam = gripper.x_grasp_camera(Side::Left, 0.01);
//! assert!(x_grasp_cam.translation.vector.x < 0.0);
//!
//! let tools = Catalogue::load_default()?;
//! assert_eq!(tools.by_split(ToolKind::Marker, Split::Train).count(), 5);
//! let marker = tools.by_kind(ToolKind::Marker).next().unwrap();
//! assert_eq!(marker.points_tool.len(), membrane_scene::tool::DEFAULT_POINTS);
//! assert!(tools.tool("no_such_tool").is_err());
//!
//! let board = Surface::load("whiteboard")?;
//! assert_eq!(board.extent_m, [0.86, 0.56]);
//! # Ok::<(), membrane_scene::Error>(())
//! ```
#![warn(missing_docs)]

pub mod builder;
pub mod catalogue;
pub mod error;
pub mod gripper;
pub mod mesh;
pub mod surface;
pub mod tool;
pub mod urdf;

pub use builder::{Primitive, ToolBuilder};
pub use catalogue::Catalogue;
pub use error::{Error, Result};
pub use gripper::{BubbleGeometry, GripperModel};
pub use mesh::{Mesh, SurfaceSampler};
pub use surface::Surface;
pub use tool::{MarkerTip, Split, ToolKind, ToolModel, ToolShape};
pub use urdf::{MEMBRANE_NS, assets_dir, resolve_uri};
