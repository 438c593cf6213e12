//! The nalgebra aliases the workspace uses, and conversions between pose representations.
//!
//! Poses are rigid transforms named `x_a_b`: the pose of frame `b` expressed in frame `a`, so that
//! `x_world_tool = x_world_grasp * x_grasp_tool`.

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
/// This is the in-hand pose `q = (y, z, theta)` of DESIGN.md, where `theta` is the angle from the
/// grasp frame's z axis to the tool axis, positive about +x.
pub fn planar_pose(y_m: f64, z_m: f64, theta_rad: f64) -> Pose3 {
    Pose3::new(Vector3::new(0.0, y_m, z_m), Vector3::x() * theta_rad)
}

/// Projects a pose onto the grasp plane: `(y, z, theta about x)`.
///
/// The angle is that of the pose's rotated z axis in the y-z plane, so it is defined for any pose.
pub fn planar_from_pose(pose: &Pose3) -> (f64, f64, f64) {
    let z_axis = pose.rotation * Vector3::z();
    // Rotation by theta about +x maps z = (0,0,1) to (0, -sin theta, cos theta).
    let theta = (-z_axis.y).atan2(z_axis.z);
    (pose.translation.vector.y, pose.translation.vector.z, theta)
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
            let (y2, z2, th2) = planar_from_pose(&planar_pose(y, z, th));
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
