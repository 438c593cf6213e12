//! The deterministic robot action model `f_robot_action(r_t, a_t) -> r_t+1` (appendix A.5,
//! "Fixed Model"): the grasp pose a rigid, perfectly tracking robot reaches.

use membrane_core::GripperAction;
use membrane_core::math::{Pose3, planar_pose};

/// The grasp pose after `action` from `x_world_grasp`: the frame moves by `(dy, dz)` in its
/// own y-z plane and turns by `dphi` about its own x axis (the `Robot::execute` convention).
pub fn next_grasp_pose(x_world_grasp: &Pose3, action: &GripperAction) -> Pose3 {
    x_world_grasp * planar_pose(action.dy_m, action.dz_m, action.dphi_rad)
}
