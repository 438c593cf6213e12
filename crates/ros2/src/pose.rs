//! Pose conversions between [`Pose3`] and the wire: ROS 2's translation plus `(x, y, z, w)`
//! quaternion (`geometry_msgs` poses and transforms), and the seven-number arrays of the
//! simulator's side channel ([`crate::sim`]).

use membrane_core::math::{Pose3, UnitQuat, Vector3};

/// How far from unit length a received quaternion may be and still be taken as sent (a
/// rotation scaled by at most 1 + 1e-9).
pub const UNIT_TOLERANCE: f64 = 1e-9;

/// The unit quaternion of `(x, y, z, w)`, `None` when not finite or far from unit length.
fn quaternion(q: [f64; 4]) -> Option<UnitQuat> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
        return None;
    }
    let q = nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]);
    // A quaternion that is unit to rounding is taken as sent, bit for bit (renormalising it
    // would move its last bits, and the sim bridge's poses would no longer be the
    // simulator's); any other is normalised. "To rounding" is the rounding a chain of
    // rotations accumulates (a simulated grasp pose after a few hundred motions is off unit
    // length by more than a few ulps: `UNIT_TOLERANCE`).
    Some(if (n - 1.0).abs() <= UNIT_TOLERANCE {
        UnitQuat::new_unchecked(q)
    } else {
        UnitQuat::from_quaternion(q)
    })
}

/// A pose from a translation and an `(x, y, z, w)` quaternion; `None` when not finite or not a
/// unit quaternion.
pub fn pose_from_parts(t: [f64; 3], q: [f64; 4]) -> Option<Pose3> {
    if !t.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(Pose3::from_parts(
        Vector3::new(t[0], t[1], t[2]).into(),
        quaternion(q)?,
    ))
}

/// The translation and `(x, y, z, w)` quaternion of a pose (the inverse of
/// [`pose_from_parts`]).
pub fn pose_to_parts(p: &Pose3) -> ([f64; 3], [f64; 4]) {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    ([t.x, t.y, t.z], [q.i, q.j, q.k, q.w])
}

/// A pose as `[x, y, z, qx, qy, qz, qw]` (metres, unit quaternion).
pub fn pose_to_array(p: &Pose3) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// The pose of `[x, y, z, qx, qy, qz, qw]`; `None` when not finite or not a unit quaternion.
pub fn pose_from_array(a: &[f64; 7]) -> Option<Pose3> {
    pose_from_parts([a[0], a[1], a[2]], [a[3], a[4], a[5], a[6]])
}
