//! Tool models: collision shapes, physical parameters and surface point clouds.
//!
//! Tool frame convention: origin on the tool's main axis at the middle of its length, z along
//! the main axis pointing to the working end (a marker's tip, a pivoting tool's contact end).
//! The in-hand pose `q = (y, z, theta)` is the pose of this frame in the grasp frame's y-z plane.

use membrane_sensors::math::{Point3, Pose3};
use parry3d_f64::shape::SharedShape;
use serde::{Deserialize, Serialize};

/// What a tool is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolKind {
    /// A marker for the drawing task.
    Marker,
    /// A tool for the pivoting task.
    Pivot,
}

/// Which split of the tool set a tool belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Used to collect training data.
    Train,
    /// Held out for evaluation.
    Test,
}

/// One collision shape of a tool, placed in the tool frame.
#[derive(Clone)]
pub struct ToolShape {
    /// Pose of the shape in the tool frame (parry's shape-local frame; parry cylinders and
    /// capsules have their axis along their local y).
    pub x_tool_shape: Pose3,
    /// The shape.
    pub shape: SharedShape,
}

impl std::fmt::Debug for ToolShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ToolShape")
            .field("x_tool_shape", &self.x_tool_shape)
            .field("shape_type", &self.shape.shape_type())
            .finish()
    }
}

/// The tip of a marker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarkerTip {
    /// The tip point in the tool frame.
    pub tip_tool: Point3,
    /// Width of the ink line it draws, metres.
    pub ink_width_m: f64,
}

/// A rigid tool with known geometry.
#[derive(Debug, Clone)]
pub struct ToolModel {
    /// Unique name (the URDF robot name).
    pub name: String,
    /// Marker or pivoting tool.
    pub kind: ToolKind,
    /// Train or test split.
    pub split: Split,
    /// Collision shapes in the tool frame.
    pub shapes: Vec<ToolShape>,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in the tool frame.
    pub com_tool: Point3,
    /// Coulomb friction coefficient against the latex membrane.
    pub friction_membrane: f64,
    /// Coulomb friction coefficient against environment surfaces.
    pub friction_environment: f64,
    /// Length along the tool axis, metres.
    pub length_m: f64,
    /// Radius of the grasped section (half its width across the grasp axis), metres.
    pub radius_m: f64,
    /// The marker tip, for markers.
    pub marker: Option<MarkerTip>,
    /// Points sampled from the surface, in the tool frame (seeded, see the loader).
    pub points_tool: Vec<Point3>,
}
