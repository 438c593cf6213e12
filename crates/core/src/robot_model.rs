//! The robot action model `f_robot_action`: where a perfectly tracking, rigid robot puts the
//! grasp frame after an action. Tasks, data collection, the fixed and Jacobian baselines and
//! the controller all predict the grasp pose with it.

use crate::action::GripperAction;
use crate::math::{Pose3, planar_pose};

/// The grasp pose after `action` from `x_world_grasp`: the grasp frame moves by `(dy, dz)` in
/// its own y-z plane and turns by `dphi` about its own x axis, both expressed in the frame at
/// the start of the action (`x_world_grasp * planar_pose(dy, dz, dphi)`). The width does not
/// change the pose.
pub fn next_grasp_pose(x_world_grasp: &Pose3, action: &GripperAction) -> Pose3 {
    x_world_grasp * planar_pose(action.dy_m, action.dz_m, action.dphi_rad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Vector3, planar_from_pose};

    #[test]
    fn moves_in_the_grasp_frame() {
        // A grasp frame turned 90 degrees about world x: its z axis is world -y.
        let x = Pose3::new(
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::x() * std::f64::consts::FRAC_PI_2,
        );
        let next = next_grasp_pose(&x, &GripperAction::new(0.02, 0.0, 0.01, 0.1));
        assert!((next.translation.vector - Vector3::new(1.0, -0.01, 0.0)).norm() < 1e-12);
        let rel = planar_from_pose(&(x.inverse() * next));
        assert!((rel.theta_rad - 0.1).abs() < 1e-12 && (rel.z_m - 0.01).abs() < 1e-12);
    }
}
