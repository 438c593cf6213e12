//! The membrane state `s_t = (p_t, w_t, r_t)` of the paper.

use crate::frame::DeformationMap;
use crate::math::Pose3;
use crate::wrench::Wrench;
use serde::{Deserialize, Serialize};

/// Height of the cropped PicoFlexx deformation map (rows).
pub const CROP_HEIGHT: usize = 140;
/// Width of the cropped PicoFlexx deformation map (columns).
pub const CROP_WIDTH: usize = 175;

/// The membrane state: both bubbles' deformation maps, the wrist wrench and the grasp pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MembraneState {
    /// `p_t`: deformation of the left and right membranes (index 0 left, 1 right), metres,
    /// usually 175x140 each (or 25x20 after pooling).
    pub deformation: [DeformationMap; 2],
    /// `w_t`: the wrench measured at the wrist, in the `ft_sensor` frame, bias removed.
    pub wrench: Wrench,
    /// `r_t`: the grasp frame's pose in the world frame (`x_world_grasp`).
    pub x_world_grasp: Pose3,
    /// The gripper width at this state, metres.
    pub grasp_width_m: f64,
    /// Host time of the newest reading in the state, nanoseconds.
    pub stamp_ns: u64,
}
