//! The deterministic robot action model `f_robot_action` (a rigid, perfectly tracking robot).
//!
//! This module stands in for `membrane_core::robot_model` until core provides it; the function
//! has the contract's signature and semantics, so the switch is an import change.

use membrane_core::action::GripperAction;
use membrane_core::math::{Pose3, Vector6, planar_pose, pose_from_vector6, pose_to_vector6};

/// The grasp pose after `action`: the grasp frame moves by `(dy, dz)` in its own y-z plane and
/// turns by `dphi` about its own x axis, exactly as commanded (`x_world_grasp * H(dy, dz, dphi)`).
/// The width is absolute and does not move the grasp frame.
pub fn next_grasp_pose(x_world_grasp: &Pose3, action: &GripperAction) -> Pose3 {
    x_world_grasp * planar_pose(action.dy_m, action.dz_m, action.dphi_rad)
}

/// [`next_grasp_pose`] on the paper's 6-vectors (position + axis-angle, f32), as the batched
/// models store poses.
pub fn next_grasp_pose_vector6(pose: &[f32], action: &[f32]) -> [f32; 6] {
    let v = Vector6::from_iterator(pose.iter().take(6).map(|&x| f64::from(x)));
    let a = GripperAction::new(
        f64::from(action[0]),
        f64::from(action[1]),
        f64::from(action[2]),
        f64::from(action[3]),
    );
    let next = pose_to_vector6(&next_grasp_pose(&pose_from_vector6(&v), &a));
    std::array::from_fn(|i| next[i] as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use membrane_core::math::Vector3;

    #[test]
    fn moves_in_the_grasp_frame() {
        // Grasp frame turned 90 deg about world z: its y axis is world -x.
        let x = Pose3::new(
            Vector3::new(1.0, 2.0, 3.0),
            Vector3::z() * std::f64::consts::FRAC_PI_2,
        );
        let next = next_grasp_pose(&x, &GripperAction::new(0.02, 0.1, 0.0, 0.0));
        let d = next.translation.vector - x.translation.vector;
        assert!((d - Vector3::new(0.0, 0.1, 0.0)).norm() > 0.05);
        assert!((d - (x.rotation * Vector3::new(0.0, 0.1, 0.0))).norm() < 1e-12);
        // A pure rotation keeps the position.
        let turned = next_grasp_pose(&x, &GripperAction::new(0.02, 0.0, 0.0, 0.3));
        assert!((turned.translation.vector - x.translation.vector).norm() < 1e-12);
        assert!((turned.rotation.angle_to(&x.rotation) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn vector6_form_matches() {
        let x = Pose3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.2, -0.1, 0.4));
        let a = GripperAction::new(0.03, 0.004, -0.002, 0.05);
        let want = pose_to_vector6(&next_grasp_pose(&x, &a));
        let v = pose_to_vector6(&x);
        let pose: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        let got = next_grasp_pose_vector6(&pose, &[0.03, 0.004, -0.002, 0.05]);
        for i in 0..6 {
            assert!((f64::from(got[i]) - want[i]).abs() < 1e-5, "{i}");
        }
    }
}
