//! The robot action model on the batched models' 6-vectors: a thin adapter over
//! [`membrane_core::robot_model::next_grasp_pose`], the one definition the tasks, the data
//! collection and the controller share.

use membrane_core::action::GripperAction;
use membrane_core::math::{
    Matrix3, Pose3, UnitQuat, Vector3, Vector6, pose_from_vector6, pose_to_vector6,
};
use membrane_core::robot_model::next_grasp_pose;
use nalgebra::Rotation3;

/// [`next_grasp_pose`] on the paper's 6-vectors (position + axis-angle, f32), as the batched
/// models store poses. `pose` holds at least 6 values and `action` at least 4
/// (`[grasp width, dy, dz, dphi]`).
pub fn next_grasp_pose_vector6(pose: &[f32], action: &[f32]) -> [f32; 6] {
    let a = GripperAction::new(
        f64::from(action[0]),
        f64::from(action[1]),
        f64::from(action[2]),
        f64::from(action[3]),
    );
    let next = pose_to_vector6(&next_grasp_pose(&pose_from_row(pose), &a));
    std::array::from_fn(|i| next[i] as f32)
}

/// The pose of a state row's grasp-pose part (at least 6 f32 values, position + axis-angle).
pub fn pose_from_row(pose: &[f32]) -> Pose3 {
    pose_from_vector6(&Vector6::from_iterator(
        pose.iter().take(6).map(|&x| f64::from(x)),
    ))
}

/// The learned models' view of a grasp pose: the position as it is, the orientation as the
/// rotation vector of `R_ref^T R`, relative to a reference orientation fitted to the training
/// rows.
///
/// The world-frame axis-angle vector is discontinuous at a rotation of pi: the pivoting grasp
/// faces the table (a half turn from the world frame), and as the wrist turns through its
/// nominal angle the vector jumps from `(2.2, 2.2, 0)` to `(-2.2, -2.2, 0)`. Relative to the
/// mean orientation of the data the same rows lie near zero, where the vector is smooth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspFrame {
    /// The reference orientation's rotation vector, world frame, as checkpoints store it: the
    /// frame is a function of these three numbers, so a saved and reloaded model predicts
    /// bit for bit what the trained one did.
    rotation_vector: [f32; 3],
    /// The same orientation.
    r_world_ref: UnitQuat,
}

impl Default for GraspFrame {
    fn default() -> Self {
        Self::identity()
    }
}

impl GraspFrame {
    /// The world frame itself: features are the world-frame 6-vector (models trained before
    /// the reference existed).
    pub fn identity() -> Self {
        Self::from_rotation_vector([0.0; 3])
    }

    /// From the reference orientation's rotation vector (world frame).
    pub fn from_rotation_vector(r: [f32; 3]) -> Self {
        let v = Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2]));
        Self {
            rotation_vector: r,
            r_world_ref: UnitQuat::from_scaled_axis(v),
        }
    }

    /// The reference orientation's rotation vector (world frame), as checkpoints store it.
    pub fn rotation_vector(&self) -> [f32; 3] {
        self.rotation_vector
    }

    /// The chordal mean of the orientations of `poses` (rows of 6, position + axis-angle): the
    /// rotation nearest the mean of their rotation matrices. Identity for no rows, or rows
    /// whose matrices average to (near) zero.
    pub fn fit<'a>(poses: impl IntoIterator<Item = &'a [f32]>) -> Self {
        let mut sum = Matrix3::zeros();
        let mut n = 0usize;
        for p in poses {
            if p.len() < 6 {
                continue;
            }
            let v = Vector3::new(f64::from(p[3]), f64::from(p[4]), f64::from(p[5]));
            if !v.iter().all(|x| x.is_finite()) {
                continue;
            }
            sum += UnitQuat::from_scaled_axis(v)
                .to_rotation_matrix()
                .into_inner();
            n += 1;
        }
        if n == 0 {
            return Self::identity();
        }
        let m = sum / n as f64;
        let svd = m.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Self::identity();
        };
        if svd.singular_values.max() < 1e-6 {
            return Self::identity();
        }
        let mut d = Matrix3::identity();
        if (u * v_t).determinant() < 0.0 {
            d[(2, 2)] = -1.0;
        }
        let r = Rotation3::from_matrix_unchecked(u * d * v_t);
        let v = UnitQuat::from_rotation_matrix(&r).scaled_axis();
        Self::from_rotation_vector([v.x as f32, v.y as f32, v.z as f32])
    }

    /// The features of one pose row (at least 6 values): position, then the rotation vector of
    /// the orientation relative to the reference.
    pub fn features(&self, pose: &[f32]) -> [f32; 6] {
        let v = Vector3::new(f64::from(pose[3]), f64::from(pose[4]), f64::from(pose[5]));
        let rel = (self.r_world_ref.inverse() * UnitQuat::from_scaled_axis(v)).scaled_axis();
        [
            pose[0],
            pose[1],
            pose[2],
            rel.x as f32,
            rel.y as f32,
            rel.z as f32,
        ]
    }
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

    /// A grasp a half turn from the world frame, turned by `phi` about world x.
    fn facing_table(phi: f64) -> [f32; 6] {
        let r0 = UnitQuat::from_scaled_axis(
            Vector3::new(1.0, 1.0, 0.0).normalize() * std::f64::consts::PI,
        );
        let r = UnitQuat::from_scaled_axis(Vector3::x() * phi) * r0;
        let v = r.scaled_axis();
        [0.1, 0.0, 0.2, v.x as f32, v.y as f32, v.z as f32]
    }

    #[test]
    fn grasp_frame_features_are_smooth_through_a_half_turn() {
        let rows: Vec<[f32; 6]> = (-10..=10)
            .map(|i| facing_table(0.02 * f64::from(i)))
            .collect();
        // The world-frame vector jumps across phi = 0 ...
        let (a, b) = (facing_table(-0.01), facing_table(0.01));
        let jump: f32 = (3..6).map(|j| (a[j] - b[j]).abs()).sum();
        assert!(jump > 3.0, "world vectors {a:?} {b:?}");
        // ... the features relative to the fitted mean do not, and they are the turn itself.
        let frame = GraspFrame::fit(rows.iter().map(|r| &r[..]));
        let (fa, fb) = (frame.features(&a), frame.features(&b));
        let step: f32 = (3..6).map(|j| (fa[j] - fb[j]).abs()).sum();
        assert!(step < 0.03, "features {fa:?} {fb:?}");
        let norm = |f: &[f32; 6]| (f[3] * f[3] + f[4] * f[4] + f[5] * f[5]).sqrt();
        assert!((norm(&fa) - 0.01).abs() < 1e-4 && (norm(&fb) - 0.01).abs() < 1e-4);
        assert_eq!(&fa[..3], &a[..3]);
        // The stored reference reproduces the frame.
        let back = GraspFrame::from_rotation_vector(frame.rotation_vector());
        assert_eq!(back, frame);
        assert_eq!(back.features(&a), fa);
    }

    #[test]
    fn the_identity_frame_gives_the_world_vector() {
        let p = facing_table(0.3);
        let f = GraspFrame::identity().features(&p);
        for j in 0..6 {
            assert!((f[j] - p[j]).abs() < 1e-5, "{j}: {f:?} {p:?}");
        }
        assert_eq!(GraspFrame::fit(std::iter::empty()), GraspFrame::identity());
    }
}
