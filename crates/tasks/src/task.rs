//! The [`Task`] abstraction both tasks implement, and what they share: the episode start
//! (references, feeding, placing, pressing onto the surface), termination reasons and the
//! task state estimate.

use crate::config::{CostWeights, StartConfig};
use crate::cost::{Goal, TaskCost, TaskState};
use crate::error::{Error, Result};
use crate::rig::{Feeder, Observed, SensorRig};
use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_core::{ActionBounds, DepthCamera, GripperAction, Robot, WrenchSensor};
use membrane_observation::{Estimate, ObservationInput, ObservationModel, Plane, WristReading};
use membrane_scene::{GripperModel, Surface, ToolModel};

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EndReason {
    /// The last goal was reached (drawing: the end of the line; pivoting: within tolerance).
    Done,
    /// The tool left the hand (no membrane is deformed any more).
    Dropped,
    /// The hand left the workspace (drawing: the tip off the board or lifted too far).
    LeftWorkspace,
    /// Pivoting: the angle went past the goal by more than the tolerance.
    Overshoot,
    /// The action budget is spent.
    MaxActions,
}

impl EndReason {
    /// A short lowercase name (`done`, `dropped`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::Done => "done",
            Self::Dropped => "dropped",
            Self::LeftWorkspace => "left_workspace",
            Self::Overshoot => "overshoot",
            Self::MaxActions => "max_actions",
        }
    }
}

/// A task: action space, cost, episode start, goals, termination.
pub trait Task {
    /// What one episode remembers (its line or goal angle, its progress).
    type Episode;

    /// `drawing` or `pivoting`.
    fn name(&self) -> &'static str;

    /// The action space.
    fn action_bounds(&self) -> ActionBounds;

    /// The cost weights.
    fn cost_weights(&self) -> CostWeights;

    /// The environment surface.
    fn surface(&self) -> &Surface;

    /// The cost for a tool held by `gripper`.
    fn cost(&self, tool: &ToolModel, gripper: &GripperModel) -> Result<TaskCost> {
        TaskCost::new(self.cost_weights(), &tool.points_tool, &gripper.x_grasp_ft)
    }

    /// Starts an episode: references with the hand empty, the tool fed, the hand placed and
    /// pressed onto the surface. Returns the episode, its first state and its estimate.
    fn start<C, W, R, F>(
        &self,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        seed: u64,
    ) -> Result<(Self::Episode, Observed, Estimate)>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder;

    /// The goals of the next `horizon` steps (one per step) from state `x`, into `out`.
    fn goals(&self, episode: &Self::Episode, x: &TaskState, horizon: usize, out: &mut Vec<Goal>);

    /// Updates the episode with a new state (its estimate, if any) after `actions` actions and
    /// says whether it has ended.
    fn update(
        &self,
        episode: &mut Self::Episode,
        observed: &Observed,
        x: Option<&TaskState>,
        actions: usize,
    ) -> Option<EndReason>;
}

/// The environment plane of a surface (world frame).
pub fn surface_plane(surface: &Surface) -> Result<Plane> {
    Ok(Plane::new(
        Point3::from(surface.x_world_surface.translation.vector),
        surface.normal_world,
    )?)
}

/// Estimates the tool pose of `observed` (full-resolution maps, contact projection onto
/// `plane_world`), warm-started from `warm`.
pub fn estimate(
    observer: &ObservationModel,
    observed: &Observed,
    plane_world: &Plane,
    warm: Option<&Pose3>,
    seed: u64,
) -> membrane_observation::Result<Estimate> {
    let mut input = ObservationInput::from_state(&observed.state, Some(plane_world));
    input.warm_start = warm.copied();
    input.wrist = observed.bias.map(|bias| WristReading {
        x_world_grasp: observed.state.x_world_grasp,
        bias,
    });
    observer.estimate(&input, seed)
}

/// Estimates the tool pose of `observed` with no surface (no contact projection) and no wrist
/// reading, warm-started from `warm`: the start's estimates in free air.
fn estimate_in_free_air(
    observer: &ObservationModel,
    observed: &Observed,
    warm: Option<&Pose3>,
    seed: u64,
) -> membrane_observation::Result<Estimate> {
    let mut input = ObservationInput::from_state(&observed.state, None);
    input.warm_start = warm.copied();
    observer.estimate(&input, seed)
}

/// The task state of an observed state and its estimate.
pub fn task_state(observed: &Observed, estimate: &Estimate) -> TaskState {
    TaskState {
        x_grasp_tool: estimate.x_grasp_tool,
        wrench_ft: observed.state.wrench,
        x_world_grasp: observed.state.x_world_grasp,
    }
}

/// The force the wrist measures along the surface normal (world frame), N.
pub fn normal_force_n(observed: &Observed, gripper: &GripperModel, normal_world: &Vector3) -> f64 {
    let x_world_ft = observed.state.x_world_grasp * gripper.x_grasp_ft;
    (x_world_ft.rotation * observed.state.wrench.force_n).dot(normal_world)
}

/// The grasp pose that puts the tool (at in-hand pose `x_grasp_tool`) with the grasp frame's
/// orientation `rotation` so that its point `anchor_tool` lies above `point_world` and the
/// tool's lowest model point is `gap_m` above the plane through `point_world` with normal
/// `normal_world`.
pub fn place_above(
    tool: &ToolModel,
    x_grasp_tool: &Pose3,
    rotation: membrane_core::math::UnitQuat,
    anchor_tool: &Point3,
    point_world: &Point3,
    normal_world: &Vector3,
    gap_m: f64,
) -> Pose3 {
    let x_world_grasp0 = Pose3::from_parts(Vector3::zeros().into(), rotation);
    let x_world_tool0 = x_world_grasp0 * x_grasp_tool;
    let anchor = x_world_tool0 * anchor_tool;
    // Put the anchor on the plane's normal line through the point.
    let mut t = point_world.coords - anchor.coords;
    t -= normal_world * normal_world.dot(&t);
    let lowest = tool
        .points_tool
        .iter()
        .map(|p| normal_world.dot(&((x_world_tool0 * p).coords + t - point_world.coords)))
        .fold(f64::INFINITY, f64::min);
    let lowest = if lowest.is_finite() { lowest } else { 0.0 };
    t += normal_world * (gap_m - lowest);
    Pose3::from_parts(t.into(), rotation)
}

/// The set-up shared by both tasks: release, references with the hand empty, feed, estimate,
/// place with `place(estimate)`, bias the wrist sensor there, press towards the surface until
/// the wrist measures `start.press_force_n` along its normal. The tool is fed at
/// [`StartConfig::feed_width_m`]. Returns the first state and its
/// estimate.
#[allow(clippy::too_many_arguments)]
pub fn start_episode<C, W, R, F>(
    rig: &mut SensorRig<C, W, R, F>,
    tool: &ToolModel,
    observer: &ObservationModel,
    surface: &Surface,
    start: &StartConfig,
    bounds: &ActionBounds,
    in_hand: [f64; 3],
    seed: u64,
    place: impl FnOnce(&Estimate) -> Pose3,
) -> Result<(Observed, Estimate)>
where
    C: DepthCamera,
    W: WrenchSensor,
    R: Robot,
    F: Feeder,
{
    let plane = surface_plane(surface)?;
    let width = start.feed_width_m(tool.radius_m, observer.gripper(), bounds);
    rig.feeder().release()?;
    rig.capture_references(start.reference_frames)?;
    rig.feeder().feed(tool, width, in_hand)?;
    // In free air: the estimate without contact projection.
    let observed = rig.observe()?;
    let est = estimate_in_free_air(observer, &observed, None, seed)?;
    let x_world_grasp = place(&est);
    rig.feeder().move_to(&x_world_grasp)?;
    let gripper = observer.gripper().clone();
    rig.bias_wrench(gripper.payload())?;
    // The tool settles in the hand as the wrist turns: estimated again where the sensor was
    // zeroed, in free air, so that later wrenches are read against its weight there.
    let mut observed = rig.observe()?;
    if let Ok(at_bias) = estimate_in_free_air(observer, &observed, Some(&est.x_grasp_tool), seed) {
        observed.bias = Some(rig.note_bias_pose(&at_bias.x_grasp_tool)?);
    }
    let observed = press_onto_from(rig, &gripper, surface, start, width, observed)?;
    let est = estimate(observer, &observed, &plane, Some(&est.x_grasp_tool), seed)?;
    Ok((observed, est))
}

/// Presses the hand towards `surface` along its normal in `start.press_step_m` actions at
/// `width_m` until the wrist measures `start.press_force_n` along the normal (at most
/// `start.press_max_steps`); returns the state reached. The surface normal must lie near the
/// grasp plane.
pub fn press_onto<C, W, R, F>(
    rig: &mut SensorRig<C, W, R, F>,
    gripper: &GripperModel,
    surface: &Surface,
    start: &StartConfig,
    width_m: f64,
) -> Result<Observed>
where
    C: DepthCamera,
    W: WrenchSensor,
    R: Robot,
    F: Feeder,
{
    let observed = rig.observe()?;
    press_onto_from(rig, gripper, surface, start, width_m, observed)
}

/// [`press_onto`] from `observed`, the state the rig is in now.
pub fn press_onto_from<C, W, R, F>(
    rig: &mut SensorRig<C, W, R, F>,
    gripper: &GripperModel,
    surface: &Surface,
    start: &StartConfig,
    width_m: f64,
    mut observed: Observed,
) -> Result<Observed>
where
    C: DepthCamera,
    W: WrenchSensor,
    R: Robot,
    F: Feeder,
{
    let x_world_grasp = rig.grasp_pose()?;
    let n = surface.normal_world;
    let down_g = x_world_grasp.rotation.inverse() * -n;
    let planar = nalgebra::Vector2::new(down_g.y, down_g.z);
    if planar.norm() < 0.5 {
        return Err(Error::Episode {
            reason: "the surface normal must lie near the grasp plane".into(),
        });
    }
    let step = planar.normalize() * start.press_step_m;
    let (dy, dz, _) = membrane_core::robot_model::action_for_motion(
        &x_world_grasp,
        &membrane_core::InHandPose::new(step.x, step.y, 0.0),
    );
    for _ in 0..start.press_max_steps {
        if normal_force_n(&observed, gripper, &n) >= start.press_force_n {
            break;
        }
        rig.execute(GripperAction::new(width_m, dy, dz, 0.0))?;
        observed = rig.observe()?;
    }
    Ok(observed)
}
