//! The robot action model `f_robot_action`: where a perfectly tracking, rigid robot puts the
//! grasp frame after an action. Tasks, data collection, the fixed and Jacobian baselines, the
//! simulated and ROS 2 robots and the controller all use it.
//!
//! An action's `(dy, dz)` is a Cartesian displacement in the grasp frame's y-z plane (the plane
//! of the jaws, the plane of the drawn line) along that plane's horizontal and vertical, not
//! along the grasp frame's own y and z. The *action frame* is the grasp frame turned about its
//! x axis until its z axis points straight down, so `+dz` always presses towards the surface
//! below and `dy` is horizontal, whatever the wrist's turn. The frame depends only on the
//! grasp's x axis, so it is continuous in the turn. A wrist turned by `dphi` to hold a marker
//! upright thus still moves it along the board, not up off it, as the paper's authors' action
//! models do (drawing: "length" along the intersection of the base plane and the grasp plane;
//! pivoting: world y and z). `dphi` turns the grasp frame about its own x axis. For a grasp
//! whose z axis points straight down (the tasks' nominal grasps) the two frames coincide.

use crate::action::GripperAction;
use crate::math::{InHandPose, Pose3, UnitQuat, Vector3};

/// The rotation (world frame) of the frame an action's `(dy, dz)` are expressed in, from the
/// grasp pose at the start of the action: x the grasp's x axis, z the downward world vertical
/// (`-z`) projected into the grasp's y-z plane, y = z x x. A grasp whose x axis is vertical has
/// no vertical in its plane: its own rotation is returned.
pub fn action_frame(x_world_grasp: &Pose3) -> UnitQuat {
    let r = x_world_grasp.rotation;
    let x = r * Vector3::x();
    let up = Vector3::z();
    let v = up - x * x.dot(&up);
    let n = v.norm();
    if n.is_nan() || n <= 1e-9 {
        return r;
    }
    let z = -v / n;
    let y = z.cross(&x);
    crate::math::rotation_from_axes(&x, &y, &z)
}

/// The grasp frame's motion over the action `(dy, dz, dphi)` started at `x_world_grasp`,
/// expressed in the grasp frame at the start: the translation `(dy, dz)` of the action frame
/// ([`action_frame`]) carried into the grasp frame, then the turn `dphi` about x. Fractions of
/// an action (the simulator's substeps) scale all three.
pub fn grasp_motion(x_world_grasp: &Pose3, dy_m: f64, dz_m: f64, dphi_rad: f64) -> Pose3 {
    let r_grasp_action = x_world_grasp.rotation.inverse() * action_frame(x_world_grasp);
    let t = r_grasp_action * Vector3::new(0.0, dy_m, dz_m);
    Pose3::from_parts(
        t.into(),
        UnitQuat::from_scaled_axis(Vector3::x() * dphi_rad),
    )
}

/// The `(dy, dz, dphi)` of the action from `x_world_grasp` whose grasp motion
/// ([`grasp_motion`]) is the planar motion `motion_grasp` (translation `(0, y, z)` and turn
/// `theta` about x, in the grasp frame at the start).
pub fn action_for_motion(x_world_grasp: &Pose3, motion_grasp: &InHandPose) -> (f64, f64, f64) {
    let r_action_grasp = action_frame(x_world_grasp).inverse() * x_world_grasp.rotation;
    let d = r_action_grasp * Vector3::new(0.0, motion_grasp.y_m, motion_grasp.z_m);
    (d.y, d.z, motion_grasp.theta_rad)
}

/// The grasp pose after `action` from `x_world_grasp`:
/// `x_world_grasp * grasp_motion(x_world_grasp, dy, dz, dphi)` (the module's action frame).
/// The width does not change the pose.
pub fn next_grasp_pose(x_world_grasp: &Pose3, action: &GripperAction) -> Pose3 {
    x_world_grasp * grasp_motion(x_world_grasp, action.dy_m, action.dz_m, action.dphi_rad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Matrix3, Vector3, planar_from_pose};

    /// The drawing grasp of a 0-deg marker: grasp z down, x along world y.
    fn facing_down() -> UnitQuat {
        UnitQuat::from_matrix(&Matrix3::from_columns(&[
            Vector3::y(),
            Vector3::x(),
            -Vector3::z(),
        ]))
    }

    #[test]
    fn an_upright_grasp_moves_in_its_own_frame() {
        let r = facing_down();
        let x = Pose3::from_parts(Vector3::new(0.3, 0.0, 0.2).into(), r);
        let a = GripperAction::new(0.02, 0.01, 0.004, 0.1);
        let next = next_grasp_pose(&x, &a);
        let old = x * crate::math::planar_pose(0.01, 0.004, 0.1);
        assert!((next.translation.vector - old.translation.vector).norm() < 1e-12);
        assert!(next.rotation.angle_to(&old.rotation) < 1e-12);
        // +dz pushes down, +dy runs along world +x.
        assert!((next.translation.vector - Vector3::new(0.31, 0.0, 0.196)).norm() < 1e-12);
    }

    #[test]
    fn a_tilted_grasp_moves_along_the_horizontal_and_vertical_of_its_plane() {
        let upright = facing_down();
        for tilt in [-2.5, -0.6, -0.2, 0.3, 1.2, 1.6] {
            let r = upright * UnitQuat::from_scaled_axis(Vector3::x() * tilt);
            let x = Pose3::from_parts(Vector3::new(0.3, 0.0, 0.2).into(), r);
            // Forward stays at its height; the press goes straight down.
            let fwd = next_grasp_pose(&x, &GripperAction::new(0.02, 0.01, 0.0, 0.0));
            let d = fwd.translation.vector - x.translation.vector;
            assert!(
                (d - Vector3::new(0.01, 0.0, 0.0)).norm() < 1e-12,
                "{tilt}: {d:?}"
            );
            let down = next_grasp_pose(&x, &GripperAction::new(0.02, 0.0, 0.004, 0.05));
            let d = down.translation.vector - x.translation.vector;
            assert!(
                (d - Vector3::new(0.0, 0.0, -0.004)).norm() < 1e-12,
                "{tilt}: {d:?}"
            );
            // The turn is about the grasp's own x, as before.
            let rel = planar_from_pose(&(x.inverse() * down));
            assert!((rel.theta_rad - 0.05).abs() < 1e-12);
            // The inverse gives the action back.
            let m = planar_from_pose(&grasp_motion(&x, 0.007, -0.003, 0.2));
            let (dy, dz, dphi) = action_for_motion(&x, &m);
            assert!((dy - 0.007).abs() < 1e-12 && (dz + 0.003).abs() < 1e-12);
            assert!((dphi - 0.2).abs() < 1e-12);
        }
        // A grasp whose x axis is vertical keeps its own frame.
        let x = Pose3::new(Vector3::zeros(), Vector3::y() * std::f64::consts::FRAC_PI_2);
        let m = grasp_motion(&x, 0.01, 0.0, 0.0);
        assert!((m.translation.vector - Vector3::new(0.0, 0.01, 0.0)).norm() < 1e-12);
    }
}
