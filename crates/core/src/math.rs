//! The nalgebra aliases the workspace uses, and conversions between pose representations.
//!
//! Poses are rigid transforms named `x_a_b`: the pose of frame `b` expressed in frame `a`, so that
//! `x_world_tool = x_world_grasp * x_grasp_tool`.

use serde::{Deserialize, Serialize};

/// A rigid transform in 3D (rotation then translation), `f64`.
pub type Pose3 = nalgebra::Isometry3<f64>;
/// A 3D point, `f64`.
pub type Point3 = nalgebra::Point3<f64>;
/// A 3D vector, `f64`.
pub type Vector3 = nalgebra::Vector3<f64>;
/// A unit quaternion, `f64`.
pub type UnitQuat = nalgebra::UnitQuaternion<f64>;
/// A 3x3 matrix, `f64`.
pub type Matrix3 = nalgebra::Matrix3<f64>;
/// A 6-vector, `f64` (wrenches `[fx, fy, fz, tx, ty, tz]`, poses `[x, y, z, rx, ry, rz]`).
pub type Vector6 = nalgebra::Vector6<f64>;

/// The paper's pose vector: position then axis-angle (rotation vector), `[x, y, z, rx, ry, rz]`.
pub fn pose_to_vector6(pose: &Pose3) -> Vector6 {
    let t = pose.translation.vector;
    let r = pose.rotation.scaled_axis();
    Vector6::new(t.x, t.y, t.z, r.x, r.y, r.z)
}

/// Inverse of [`pose_to_vector6`].
pub fn pose_from_vector6(v: &Vector6) -> Pose3 {
    Pose3::new(
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
}

/// A pose in the grasp frame's y-z plane: translation `(0, y, z)` and rotation `theta` about x.
///
/// This is the in-hand pose `q = (y, z, theta)` ([`InHandPose`]), where `theta` is the angle
/// from the grasp frame's z axis to the tool axis, positive about +x.
pub fn planar_pose(y_m: f64, z_m: f64, theta_rad: f64) -> Pose3 {
    Pose3::new(Vector3::new(0.0, y_m, z_m), Vector3::x() * theta_rad)
}

/// Projects a pose onto the grasp plane: its [`InHandPose`] `(y, z, theta about x)`.
///
/// The angle is that of the pose's rotated z axis in the y-z plane, so it is defined for any pose.
pub fn planar_from_pose(pose: &Pose3) -> InHandPose {
    let z_axis = pose.rotation * Vector3::z();
    // Rotation by theta about +x maps z = (0,0,1) to (0, -sin theta, cos theta).
    let theta = (-z_axis.y).atan2(z_axis.z);
    InHandPose::new(pose.translation.vector.y, pose.translation.vector.z, theta)
}

/// The planar in-hand pose `q = (y, z, theta)` of a grasped tool in the grasp frame's y-z plane:
/// the tool origin at `(0, y, z)`, `theta` the angle from the grasp frame's z axis to the tool
/// axis, positive about +x.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct InHandPose {
    /// Translation along grasp y, metres.
    pub y_m: f64,
    /// Translation along grasp z, metres.
    pub z_m: f64,
    /// Angle from grasp z to the tool axis about grasp x, radians.
    pub theta_rad: f64,
}

impl InHandPose {
    /// A pose from its components.
    pub fn new(y_m: f64, z_m: f64, theta_rad: f64) -> Self {
        Self {
            y_m,
            z_m,
            theta_rad,
        }
    }

    /// The 3D pose `x_grasp_tool` ([`planar_pose`]).
    pub fn to_pose(&self) -> Pose3 {
        planar_pose(self.y_m, self.z_m, self.theta_rad)
    }

    /// The projection of a 3D pose onto the grasp plane ([`planar_from_pose`]).
    pub fn from_pose(x_grasp_tool: &Pose3) -> Self {
        planar_from_pose(x_grasp_tool)
    }
}

/// The rotation whose columns are the orthonormal, right-handed axes `x`, `y`, `z` (a frame
/// built from its axes), converted exactly.
///
/// Not `UnitQuaternion::from_matrix`: nalgebra's iterative polar decomposition starts from the
/// identity and, for a rotation by half a turn (every drawing grasp, its z axis pointing down,
/// is one), can settle on another rotation: of the drawing grasps at whole-degree headings,
/// those at -138, -117, -116, -114, -93, -87, -76, -66, -58, 58, 66, 76, 87, 90, 93, 114, 116
/// and 117 deg came back wrong, and an action from them moved the hand sideways
/// (docs/control.md, "Drawing a path").
///
/// Where the iterative conversion is right (to 1e-9) its result is kept, bit for bit what this
/// code computed before, so that the simulator's equilibria (sensitive to the last bits of a
/// command, issue 26) and every figure measured with them stay as they were; elsewhere the
/// exact one replaces it.
pub fn rotation_from_axes(x: &Vector3, y: &Vector3, z: &Vector3) -> UnitQuat {
    let m = Matrix3::from_columns(&[*x, *y, *z]);
    let iterative = UnitQuat::from_matrix(&m);
    if (iterative.to_rotation_matrix().into_inner() - m).amax() < 1e-9 {
        iterative
    } else {
        UnitQuat::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m))
    }
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = angle_rad % two_pi;
    if a <= -std::f64::consts::PI {
        a += two_pi;
    } else if a > std::f64::consts::PI {
        a -= two_pi;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_from_axes_is_exact_for_half_turns() {
        // Drawing grasps: y along the heading on the board, z straight down, x = y x z.
        let mut worst_iterative = 0.0f64;
        for k in -180..180 {
            let h = (k as f64).to_radians();
            let y = Vector3::new(h.cos(), h.sin(), 0.0);
            let z = -Vector3::z();
            let x = y.cross(&z);
            let r = rotation_from_axes(&x, &y, &z);
            assert!((r * Vector3::y() - y).norm() < 1e-12, "heading {k} deg");
            assert!((r * Vector3::z() - z).norm() < 1e-12, "heading {k} deg");
            let it = UnitQuat::from_matrix(&Matrix3::from_columns(&[x, y, z]));
            worst_iterative = worst_iterative.max((it * Vector3::y() - y).norm());
        }
        // The iterative conversion it replaces fails on some of them (the bug it avoids).
        assert!(worst_iterative > 0.1, "{worst_iterative}");
    }
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn vector6_round_trip(x in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64,
                              rx in -1.5..1.5f64, ry in -1.5..1.5f64, rz in -1.5..1.5f64) {
            let v = Vector6::new(x, y, z, rx, ry, rz);
            let back = pose_to_vector6(&pose_from_vector6(&v));
            prop_assert!((back - v).norm() < 1e-9);
        }

        #[test]
        fn planar_round_trip(y in -0.1..0.1f64, z in -0.1..0.1f64, th in -3.0..3.0f64) {
            let q = planar_from_pose(&planar_pose(y, z, th));
            let (y2, z2, th2) = (q.y_m, q.z_m, q.theta_rad);
            prop_assert!((y - y2).abs() < 1e-12 && (z - z2).abs() < 1e-12);
            prop_assert!(wrap_angle(th - th2).abs() < 1e-9);
        }
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
    }
}
