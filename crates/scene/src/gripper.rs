//! The gripper: two Soft Bubble fingers on a parallel gripper, their frames and rest geometry.
//!
//! Frames (see DESIGN.md): the grasp frame G has x along the grasp axis (from the left membrane
//! to the right one), y-z the grasp plane, z from palm to fingertips. Each bubble has a
//! *footprint frame*: origin at the centre of its elliptical footprint on the finger plate,
//! z along the membrane's outward normal (towards the tool), x along grasp z, so the footprint's
//! long semi-axis lies along grasp z. Its ToF camera sits on the footprint frame's -z axis,
//! looking along +z, with image columns (optical x) along grasp z.

use membrane_sensors::math::{Matrix3, Pose3, UnitQuat, Vector3};
use serde::{Deserialize, Serialize};

/// Which finger.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The finger on the grasp frame's -x side.
    Left,
    /// The finger on the grasp frame's +x side.
    Right,
}

impl Side {
    /// Both sides, left first (the order of `MembraneState::deformation`).
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    /// Index 0 for left, 1 for right.
    pub fn index(self) -> usize {
        match self {
            Side::Left => 0,
            Side::Right => 1,
        }
    }

    /// The name of this side's camera optical frame.
    pub fn camera_frame_id(self) -> &'static str {
        match self {
            Side::Left => "pico_flexx_left_optical_frame",
            Side::Right => "pico_flexx_right_optical_frame",
        }
    }
}

/// Rest geometry of one Soft Bubble membrane: an ellipsoidal cap over an elliptical footprint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BubbleGeometry {
    /// Footprint semi-axis along grasp z (the long one), metres.
    pub semi_axis_long_m: f64,
    /// Footprint semi-axis along grasp y, metres.
    pub semi_axis_short_m: f64,
    /// Height of the cap's apex above the footprint plane, metres.
    pub apex_height_m: f64,
    /// Distance from the camera's optical centre to the footprint plane, metres.
    pub camera_depth_m: f64,
}

/// The gripper's frames and bubbles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GripperModel {
    /// Pose of the wrist F/T sensor frame in the grasp frame.
    pub x_grasp_ft: Pose3,
    /// Rest geometry, shared by both bubbles.
    pub bubble: BubbleGeometry,
    /// Distance between the two undeformed apexes at `grasp_width_m = 0`, metres.
    pub apex_gap_at_zero_width_m: f64,
    /// Change of the apex gap per metre of commanded grasp width (negative: a larger
    /// command closes the gripper harder, as in the paper's action spaces).
    pub apex_gap_per_width: f64,
}

impl GripperModel {
    /// The nominal Soft Bubble gripper: 80 x 60 mm footprints, 25 mm apex, cameras 80 mm behind
    /// the plates, F/T sensor 0.12 m behind the grasp frame towards the palm.
    pub fn soft_bubble() -> Self {
        Self {
            x_grasp_ft: Pose3::translation(0.0, 0.0, -0.12),
            bubble: BubbleGeometry {
                semi_axis_long_m: 0.040,
                semi_axis_short_m: 0.030,
                apex_height_m: 0.025,
                camera_depth_m: 0.080,
            },
            apex_gap_at_zero_width_m: 0.018,
            apex_gap_per_width: -0.7,
        }
    }

    /// Distance between the undeformed apexes for a commanded grasp width, metres.
    /// Negative values mean the rest shapes would overlap (the tool holds them apart).
    pub fn apex_gap_m(&self, grasp_width_m: f64) -> f64 {
        self.apex_gap_at_zero_width_m + self.apex_gap_per_width * grasp_width_m
    }

    /// Pose of a bubble's footprint frame in the grasp frame for a commanded width.
    pub fn x_grasp_footprint(&self, side: Side, grasp_width_m: f64) -> Pose3 {
        let offset = 0.5 * self.apex_gap_m(grasp_width_m) + self.bubble.apex_height_m;
        // Footprint x along grasp z; footprint z along the outward normal (towards the tool).
        let (x_axis, z_axis, x_pos) = match side {
            Side::Left => (Vector3::z(), Vector3::x(), -offset),
            Side::Right => (Vector3::z(), -Vector3::x(), offset),
        };
        let y_axis = z_axis.cross(&x_axis);
        let rot = UnitQuat::from_matrix(&Matrix3::from_columns(&[x_axis, y_axis, z_axis]));
        Pose3::from_parts(Vector3::new(x_pos, 0.0, 0.0).into(), rot)
    }

    /// Pose of a bubble's camera optical frame in the grasp frame for a commanded width
    /// (`x_grasp_camera`): on the footprint's axis, `camera_depth_m` behind the plate, axes
    /// parallel to the footprint frame.
    pub fn x_grasp_camera(&self, side: Side, grasp_width_m: f64) -> Pose3 {
        self.x_grasp_footprint(side, grasp_width_m)
            * Pose3::translation(0.0, 0.0, -self.bubble.camera_depth_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cameras_look_at_each_other() {
        let g = GripperModel::soft_bubble();
        let l = g.x_grasp_camera(Side::Left, 0.02);
        let r = g.x_grasp_camera(Side::Right, 0.02);
        let zl = l.rotation * Vector3::z();
        let zr = r.rotation * Vector3::z();
        assert!((zl - Vector3::x()).norm() < 1e-12);
        assert!((zr + Vector3::x()).norm() < 1e-12);
        // Image columns run along grasp z on both cameras.
        assert!((l.rotation * Vector3::x() - Vector3::z()).norm() < 1e-12);
        assert!((r.rotation * Vector3::x() - Vector3::z()).norm() < 1e-12);
        // Apexes are apex_gap apart.
        let apex = Pose3::translation(0.0, 0.0, g.bubble.apex_height_m);
        let al = (g.x_grasp_footprint(Side::Left, 0.02) * apex)
            .translation
            .vector;
        let ar = (g.x_grasp_footprint(Side::Right, 0.02) * apex)
            .translation
            .vector;
        assert!(((ar - al).norm() - g.apex_gap_m(0.02).abs()).abs() < 1e-12);
    }
}
