//! The world's description: gripper frames, Soft Bubble geometry, tools and surfaces.
//!
//! Loaded from URDF files under `assets/` (see `docs/formats.md` for the membrane extension
//! elements). The simulator, the observation model, the object embedding and the task costs all
//! read tools through [`ToolModel`].
#![warn(missing_docs)]

pub mod error;
pub mod gripper;
pub mod tool;

pub use error::{Error, Result};
pub use gripper::{BubbleGeometry, GripperModel, Side};
pub use tool::{MarkerTip, Split, ToolKind, ToolModel, ToolShape};
