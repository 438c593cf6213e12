//! The membrane state `s_t = (p_t, w_t, r_t)` of the paper.

use crate::frame::DeformationMap;
use crate::math::Pose3;
use crate::wrench::Wrench;
use serde::{Deserialize, Serialize};

/// Height of the cropped PicoFlexx deformation map (rows).
pub const CROP_HEIGHT: usize = 140;
/// Width of the cropped PicoFlexx deformation map (columns).
pub const CROP_WIDTH: usize = 175;

/// Height of a pooled deformation map (rows): [`CROP_HEIGHT`] / [`POOL`].
pub const POOLED_HEIGHT: usize = 20;
/// Width of a pooled deformation map (columns): [`CROP_WIDTH`] / [`POOL`].
pub const POOLED_WIDTH: usize = 25;
/// The average-pooling window, pixels (7x7).
pub const POOL: usize = 7;

/// The membrane state: both bubbles' deformation maps, the wrist wrench and the grasp pose.
///
/// Maps are indexed by [`crate::Side::index`] (0 left, 1 right), row-major: `pooled[side]`
/// holds `[row 0..20][col 0..25]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MembraneState {
    /// `p_t`: deformation of the left and right membranes at full resolution (175x140 each),
    /// metres, `NaN` where invalid.
    pub deformation: [DeformationMap; 2],
    /// The same maps average-pooled 7x7 to 25x20 (a window without valid pixels is `NaN`).
    pub pooled: [DeformationMap; 2],
    /// `w_t`: the wrench measured at the wrist, in the `ft_sensor` frame, bias removed.
    pub wrench: Wrench,
    /// `r_t`: the grasp frame's pose in the world frame (`x_world_grasp`).
    pub x_world_grasp: Pose3,
    /// The gripper width at this state, metres.
    pub grasp_width_m: f64,
    /// Host time of the newest reading in the state, nanoseconds.
    pub stamp_ns: u64,
    /// Host time of each camera's frame (left, right), nanoseconds.
    pub camera_stamps_ns: [u64; 2],
    /// Host time of the wrench sample, nanoseconds.
    pub wrench_stamp_ns: u64,
}
