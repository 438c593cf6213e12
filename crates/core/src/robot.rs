//! The [`Robot`] trait: an arm with a parallel gripper that executes bounded planar actions.

use crate::action::{ActionBounds, BoundedAction, GripperAction};
use crate::error::Result;
use crate::math::Pose3;

/// A robot arm under Cartesian impedance control with a parallel gripper.
///
/// Contract:
/// - [`Robot::grasp_pose`] is the measured pose of the grasp frame in the world (`x_world_grasp`);
///   under impedance it may lag the commanded pose.
/// - [`Robot::execute`] blocks until the motion has settled (quasi-static), then returns. It takes
///   a [`BoundedAction`], so actions are always clamped to [`Robot::action_bounds`] first; use
///   [`Robot::act`] to clamp and execute in one call.
/// - The displacement `(dy, dz)` is in the grasp frame's y-z plane at the start of the action and
///   `dphi` a rotation about its x axis; `grasp_width_m` is absolute.
pub trait Robot: Send {
    /// Measured grasp frame pose in the world frame.
    fn grasp_pose(&mut self) -> Result<Pose3>;

    /// Measured gripper width, metres.
    fn gripper_width_m(&mut self) -> Result<f64>;

    /// The bounds this robot clamps actions to.
    fn action_bounds(&self) -> ActionBounds;

    /// Executes an already bounded action and blocks until it has settled.
    fn execute(&mut self, action: BoundedAction) -> Result<()>;

    /// Clamps `action` to [`Robot::action_bounds`], executes it and returns what was executed.
    fn act(&mut self, action: GripperAction) -> Result<GripperAction> {
        let bounded = self.action_bounds().clamp(action);
        self.execute(bounded)?;
        Ok(bounded.get())
    }
}
