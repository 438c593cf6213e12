//! The robot action model on the batched models' 6-vectors: a thin adapter over
//! [`membrane_core::robot_model::next_grasp_pose`], the one definition the tasks, the data
//! collection and the controller share.

use membrane_core::action::GripperAction;
use membrane_core::math::{Vector6, pose_from_vector6, pose_to_vector6};
use membrane_core::robot_model::next_grasp_pose;

/// [`next_grasp_pose`] on the paper's 6-vectors (position + axis-angle, f32), as the batched
/// models store poses. `pose` holds at least 6 values and `action` at least 4
/// (`[grasp width, dy, dz, dphi]`).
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
    use membrane_core::math::{Pose3, Vector3};

    #[test]
    fn vector6_form_matches_core() {
        let x = Pose3::new(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.2, -0.1, 0.4));
        let a = GripperAction::new(0.03, 0.004, -0.002, 0.05);
        let want = pose_to_vector6(&next_grasp_pose(&x, &a));
        let v = pose_to_vector6(&x);
        let pose: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        let got = next_grasp_pose_vector6(&pose, &[0.03, 0.004, -0.002, 0.05]);
        for i in 0..6 {
            assert!((f64::from(got[i]) - want[i]).abs() < 1e-5, "{i}");
        }
        // The action moves the pose (the check above is not vacuous).
        assert!((f64::from(got[1]) - v[1]).abs() > 1e-3);
    }
}
