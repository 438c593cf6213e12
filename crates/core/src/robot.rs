//! The [`Robot`] trait: an arm with a parallel gripper that executes bounded planar actions, and
//! the robot's own safety [`RobotLimits`].

use crate::action::{BoundedAction, GripperAction};
use crate::error::{Error, Result};
use crate::math::{Pose3, Vector3};
use serde::{Deserialize, Serialize};

/// A robot arm under Cartesian impedance control with a parallel gripper.
///
/// Contract:
/// - [`Robot::grasp_pose`] is the measured pose of the grasp frame in the world (`x_world_grasp`);
///   under impedance it may lag the commanded pose.
/// - [`Robot::execute`] blocks until the motion has settled (quasi-static), then returns what
///   happened ([`StepReport`]). It takes a [`BoundedAction`], so an action has been clamped to
///   the task's [`crate::ActionBounds`] first; the robot then enforces its own
///   [`Robot::limits`] on top ([`RobotLimits::limit`]: width range, per-step motion, workspace
///   box) and, while it moves, the wrist force limit ([`RobotLimits::max_wrist_force_n`]): a
///   motion that would press harder stops where the force reaches the limit, and the report
///   says so.
/// - The displacement `(dy, dz)` is in the grasp frame's y-z plane at the start of the action and
///   `dphi` a rotation about its x axis; `grasp_width_m` is absolute
///   ([`crate::robot_model::next_grasp_pose`] is the resulting pose of a perfectly tracking robot).
/// - [`Robot::move_to`] blocks until the grasp frame has reached an absolute pose (set-up of an
///   episode); a target outside the workspace box is an error and nothing moves.
/// - [`Robot::set_width`] opens or closes the gripper (clamped to the width range), blocking.
/// - [`Robot::hold`] stops: no new targets, the robot keeps its measured pose.
pub trait Robot: Send {
    /// Measured grasp frame pose in the world frame.
    fn grasp_pose(&mut self) -> Result<Pose3>;

    /// Measured gripper width, metres.
    fn gripper_width_m(&mut self) -> Result<f64>;

    /// The robot's own safety limits, enforced on every command.
    fn limits(&self) -> RobotLimits;

    /// Executes an already bounded action (within [`Robot::limits`]) and blocks until it has
    /// settled. The grasp frame moves as [`crate::robot_model::next_grasp_pose`] says, unless
    /// the wrist force reaches [`RobotLimits::max_wrist_force_n`] on the way: the motion then
    /// stops there and the report's [`StepReport::force_limited`] is set.
    fn execute(&mut self, action: BoundedAction) -> Result<StepReport>;

    /// Moves the grasp frame to `x_world_grasp` and blocks until it has settled.
    fn move_to(&mut self, x_world_grasp: Pose3) -> Result<()>;

    /// Sets the gripper width (clamped to the limits' width range) and blocks until settled.
    fn set_width(&mut self, width_m: f64) -> Result<()>;

    /// Stops: no new targets; the robot keeps its measured pose.
    fn hold(&mut self) -> Result<()>;
}

/// What one [`Robot::execute`] did besides moving.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StepReport {
    /// The wrist force reached [`RobotLimits::max_wrist_force_n`]: the motion stopped there,
    /// short of the command.
    pub force_limited: bool,
    /// The largest wrist force the robot saw during the motion (the norm of the force after
    /// the sensor's bias), N; `None` where the robot had no biased reading to judge it by.
    pub peak_force_n: Option<f64>,
}

/// The default wrist force limit, N ([`RobotLimits::max_wrist_force_n`]).
///
/// Chosen for the Soft Bubbles' safety: twice the largest force the tasks need (pivoting
/// presses a tool into the table at about 20 N of wrist force; drawing aims at 2 N on the
/// marker tip), and the same as the ROS 2 collection's `--max-force-n`. Above it a grasped
/// tool squeezes the latex membranes against their finger plates (the jumbo marker's earlier
/// episodes ran the wrist up to 200 N).
pub const DEFAULT_MAX_WRIST_FORCE_N: f64 = 40.0;

fn default_max_wrist_force_n() -> f64 {
    DEFAULT_MAX_WRIST_FORCE_N
}

/// A robot's own safety limits, enforced by every [`Robot`] in addition to a task's
/// [`crate::ActionBounds`]: a box the grasp frame's origin must stay in (world frame), the
/// largest motion of one action, the gripper's width range, and the largest wrist force
/// (`max_wrist_force_n`, default [`DEFAULT_MAX_WRIST_FORCE_N`]). Validated when made and when
/// deserialised (finite, `min <= max`, positive steps, a positive force limit).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RobotLimits {
    workspace_min_world_m: Vector3,
    workspace_max_world_m: Vector3,
    max_step_m: f64,
    max_step_rad: f64,
    width_range_m: [f64; 2],
    max_wrist_force_n: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobotLimits {
    workspace_min_world_m: Vector3,
    workspace_max_world_m: Vector3,
    max_step_m: f64,
    max_step_rad: f64,
    width_range_m: [f64; 2],
    #[serde(default = "default_max_wrist_force_n")]
    max_wrist_force_n: f64,
}

impl<'de> Deserialize<'de> for RobotLimits {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let r = RawRobotLimits::deserialize(deserializer)?;
        RobotLimits::new(
            r.workspace_min_world_m,
            r.workspace_max_world_m,
            r.max_step_m,
            r.max_step_rad,
            r.width_range_m,
        )
        .and_then(|l| l.with_max_wrist_force_n(r.max_wrist_force_n))
        .map_err(serde::de::Error::custom)
    }
}

impl RobotLimits {
    /// Limits from the workspace box's corners (world frame), the largest translation
    /// (`max_step_m`, in the grasp plane) and rotation (`max_step_rad`) of one action, and the
    /// gripper's `[min, max]` width; an error names the first invalid field. The wrist force
    /// limit is [`DEFAULT_MAX_WRIST_FORCE_N`] ([`RobotLimits::with_max_wrist_force_n`] sets
    /// another).
    pub fn new(
        workspace_min_world_m: Vector3,
        workspace_max_world_m: Vector3,
        max_step_m: f64,
        max_step_rad: f64,
        width_range_m: [f64; 2],
    ) -> Result<Self> {
        let bad = |field: &str, reason: String| Error::InvalidParameter {
            field: format!("robot_limits.{field}"),
            reason,
        };
        for k in 0..3 {
            let (lo, hi) = (workspace_min_world_m[k], workspace_max_world_m[k]);
            if !(lo.is_finite() && hi.is_finite()) || lo > hi {
                return Err(bad(
                    "workspace_min_world_m",
                    format!("axis {k}: [{lo}, {hi}] is not a finite interval"),
                ));
            }
        }
        for (field, v) in [("max_step_m", max_step_m), ("max_step_rad", max_step_rad)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("{v} is not finite and positive")));
            }
        }
        let [w0, w1] = width_range_m;
        if !(w0.is_finite() && w1.is_finite() && w0 >= 0.0 && w0 <= w1) {
            return Err(bad(
                "width_range_m",
                format!("[{w0}, {w1}] is not a finite, non-negative interval"),
            ));
        }
        Ok(Self {
            workspace_min_world_m,
            workspace_max_world_m,
            max_step_m,
            max_step_rad,
            width_range_m,
            max_wrist_force_n: DEFAULT_MAX_WRIST_FORCE_N,
        })
    }

    /// The same limits with the wrist force limit `max_wrist_force_n` (N, the norm of the
    /// wrist's force after its bias; positive, `f64::INFINITY` for none); an error names the
    /// field.
    pub fn with_max_wrist_force_n(mut self, max_wrist_force_n: f64) -> Result<Self> {
        if max_wrist_force_n.is_nan() || max_wrist_force_n <= 0.0 {
            return Err(Error::InvalidParameter {
                field: "robot_limits.max_wrist_force_n".into(),
                reason: format!("{max_wrist_force_n} is not a positive force"),
            });
        }
        self.max_wrist_force_n = max_wrist_force_n;
        Ok(self)
    }

    /// Limits that never bind within `reach_m` of the world origin: a cube of half-side
    /// `reach_m`, steps of `reach_m` and `pi` rad, widths 0 to 1 m, no force limit (tests and
    /// set-up; [`RobotLimits::with_max_wrist_force_n`] adds one).
    pub fn reach(reach_m: f64) -> Result<Self> {
        Self::new(
            Vector3::repeat(-reach_m),
            Vector3::repeat(reach_m),
            reach_m,
            std::f64::consts::PI,
            [0.0, 1.0],
        )?
        .with_max_wrist_force_n(f64::INFINITY)
    }

    /// The workspace box's lower corner, world frame, metres.
    pub fn workspace_min_world_m(&self) -> Vector3 {
        self.workspace_min_world_m
    }

    /// The workspace box's upper corner, world frame, metres.
    pub fn workspace_max_world_m(&self) -> Vector3 {
        self.workspace_max_world_m
    }

    /// Largest translation of one action in the grasp plane, metres.
    pub fn max_step_m(&self) -> f64 {
        self.max_step_m
    }

    /// Largest rotation of one action about the grasp axis, radians.
    pub fn max_step_rad(&self) -> f64 {
        self.max_step_rad
    }

    /// The gripper's `[min, max]` width, metres.
    pub fn width_range_m(&self) -> [f64; 2] {
        self.width_range_m
    }

    /// The largest force the wrist may measure (the norm of its force after the sensor's
    /// bias: what the environment and the tool add to the unloaded hand), N. A motion that
    /// would exceed it stops where the force reaches it ([`Robot::execute`]).
    pub fn max_wrist_force_n(&self) -> f64 {
        self.max_wrist_force_n
    }

    /// Whether a wrist force of `force_n` (N, after the bias) exceeds the force limit.
    pub fn force_exceeded(&self, force_n: f64) -> bool {
        force_n > self.max_wrist_force_n
    }

    /// Whether a grasp frame origin lies in the workspace box.
    pub fn contains(&self, p_world_m: &Vector3) -> bool {
        (0..3).all(|k| {
            p_world_m[k] >= self.workspace_min_world_m[k]
                && p_world_m[k] <= self.workspace_max_world_m[k]
        })
    }

    /// The part of `action`, started at `x_world_grasp`, that the robot executes: the width
    /// clamped to its range, the rotation to `max_step_rad`, the translation scaled down to
    /// `max_step_m` and then to where the straight move leaves the workspace box (a start
    /// outside the box only moves back towards it). Non-finite components become zero motion
    /// (or the current width's clamp to the range).
    pub fn limit(&self, x_world_grasp: &Pose3, action: &GripperAction) -> GripperAction {
        let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
        let [w0, w1] = self.width_range_m;
        let width = if action.grasp_width_m.is_finite() {
            action.grasp_width_m.clamp(w0, w1)
        } else {
            w0
        };
        let dphi = finite(action.dphi_rad).clamp(-self.max_step_rad, self.max_step_rad);
        let (mut dy, mut dz) = (finite(action.dy_m), finite(action.dz_m));
        let len = dy.hypot(dz);
        if len > self.max_step_m {
            let s = self.max_step_m / len;
            dy *= s;
            dz *= s;
        }
        let p0 = x_world_grasp.translation.vector;
        let delta = crate::robot_model::action_frame(x_world_grasp) * Vector3::new(0.0, dy, dz);
        let mut s = 1.0f64;
        for k in 0..3 {
            let (lo, hi) = (self.workspace_min_world_m[k], self.workspace_max_world_m[k]);
            if delta[k] > 0.0 {
                s = s.min(((hi - p0[k]) / delta[k]).max(0.0));
            } else if delta[k] < 0.0 {
                s = s.min(((lo - p0[k]) / delta[k]).max(0.0));
            }
        }
        GripperAction::new(width, s * dy, s * dz, dphi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> RobotLimits {
        RobotLimits::new(
            Vector3::new(-0.5, -0.5, 0.0),
            Vector3::new(0.5, 0.5, 1.0),
            0.01,
            0.1,
            [0.005, 0.04],
        )
        .unwrap()
    }

    #[test]
    fn limit_clamps_width_step_and_rotation() {
        let l = limits();
        let a = l.limit(
            &Pose3::translation(0.0, 0.0, 0.5),
            &GripperAction::new(0.1, 0.03, 0.04, -1.0),
        );
        assert_eq!(a.grasp_width_m, 0.04);
        assert!((a.dy_m.hypot(a.dz_m) - 0.01).abs() < 1e-12);
        assert!((a.dy_m / a.dz_m - 0.75).abs() < 1e-12);
        assert_eq!(a.dphi_rad, -0.1);
        let nan = l.limit(
            &Pose3::identity(),
            &GripperAction::new(f64::NAN, f64::NAN, 0.0, f64::INFINITY),
        );
        assert_eq!(nan, GripperAction::new(0.005, 0.0, 0.0, 0.0));
    }

    #[test]
    fn limit_stops_at_the_workspace_box() {
        let l = limits();
        // 4 mm above the floor of the box, moving 10 mm down (+dz is straight down,
        // `robot_model::action_frame`).
        let a = l.limit(
            &Pose3::translation(0.0, 0.0, 0.004),
            &GripperAction::new(0.02, 0.0, 0.01, 0.0),
        );
        assert!((a.dz_m - 0.004).abs() < 1e-12, "{a:?}");
        // Moving up is not restricted.
        let up = l.limit(
            &Pose3::translation(0.0, 0.0, 0.004),
            &GripperAction::new(0.02, 0.0, -0.01, 0.0),
        );
        assert!((up.dz_m + 0.01).abs() < 1e-12);
        assert!(l.contains(&Vector3::new(0.0, 0.0, 0.5)));
        assert!(!l.contains(&Vector3::new(0.0, 0.0, -0.1)));
    }

    #[test]
    fn invalid_limits_are_errors_naming_the_field() {
        let z = Vector3::zeros();
        let e = RobotLimits::new(z, z, f64::NAN, 0.1, [0.0, 0.1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("robot_limits.max_step_m"), "{e}");
        let e = RobotLimits::new(z, z, 0.01, 0.1, [0.1, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("robot_limits.width_range_m"), "{e}");
        let e = RobotLimits::new(Vector3::x(), z, 0.01, 0.1, [0.0, 0.1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("workspace"), "{e}");
        let e = limits()
            .with_max_wrist_force_n(-1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("robot_limits.max_wrist_force_n"), "{e}");
    }

    #[test]
    fn the_force_limit_defaults_and_reads_from_toml() {
        assert_eq!(limits().max_wrist_force_n(), DEFAULT_MAX_WRIST_FORCE_N);
        assert_eq!(
            RobotLimits::reach(1.0).unwrap().max_wrist_force_n(),
            f64::INFINITY
        );
        let base = "workspace_min_world_m = [-1.0, -1.0, 0.0]\nworkspace_max_world_m = [1.0, 1.0, 1.0]\nmax_step_m = 0.02\nmax_step_rad = 0.2\nwidth_range_m = [0.0, 0.1]\n";
        let l: RobotLimits = toml::from_str(base).unwrap();
        assert_eq!(l.max_wrist_force_n(), DEFAULT_MAX_WRIST_FORCE_N);
        let l: RobotLimits = toml::from_str(&format!("{base}max_wrist_force_n = 25.0\n")).unwrap();
        assert_eq!(l.max_wrist_force_n(), 25.0);
        assert!(l.force_exceeded(25.5) && !l.force_exceeded(25.0));
        let e = toml::from_str::<RobotLimits>(&format!("{base}max_wrist_force_n = 0.0\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("max_wrist_force_n"), "{e}");
    }
}
