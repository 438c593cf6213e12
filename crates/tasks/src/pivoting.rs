//! In-hand pivoting (paper Sec. 4.3, appendix B): the tool fed at an angle, a goal angle, the
//! tool brought to +-45 deg against the table (the sign towards the goal), then at most 10
//! actions; success within 4 deg, stop on a drop or an overshoot; score `|goal - achieved|`.
//!
//! Angles as in the paper: the tool's major axis against the grasp frame's z, about grasp x
//! (the `theta` of the in-hand pose). The placing grasp frame has its y along the table's x and,
//! before it is turned, its z straight down into the table; it is turned about its x so that
//! the tool axis is tilted by `tilt_rad` from the table's normal.

use crate::config::{CostWeights, PivotingConfig};
use crate::cost::{Goal, PoseFrame, TaskState};
use crate::error::Result;
use crate::rig::{Feeder, Observed, SensorRig};
use crate::score::pivoting_score_deg;
use crate::task::{EndReason, Task, place_above, start_episode};
use membrane_core::math::{Point3, UnitQuat, Vector3, planar_from_pose, planar_pose, wrap_angle};
use membrane_core::{ActionBounds, DepthCamera, InHandPose, Robot, WrenchSensor};
use membrane_observation::{Estimate, ObservationModel};
use membrane_scene::{Surface, ToolModel};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The state of one pivoting episode.
#[derive(Debug, Clone, PartialEq)]
pub struct PivotingEpisode {
    /// The goal angle, radians.
    pub goal_rad: f64,
    /// The estimated angle when the pivoting actions began, radians.
    pub start_rad: f64,
    /// The last estimated angle of a held tool (the "last stable" angle), radians.
    pub achieved_rad: f64,
    /// The in-hand position (y, z) at the start: the goal pose keeps it.
    pub start_position_m: [f64; 2],
    /// The tilt sign (+1 or -1) the tool was placed with.
    pub tilt_sign: f64,
}

impl PivotingEpisode {
    /// The score `|goal - achieved|`, degrees.
    pub fn score_deg(&self) -> f64 {
        pivoting_score_deg(self.goal_rad, self.achieved_rad)
    }
}

/// The pivoting task.
#[derive(Debug, Clone)]
pub struct PivotingTask {
    config: PivotingConfig,
    table: Surface,
}

impl PivotingTask {
    /// A task from its parameters and the table.
    pub fn new(config: PivotingConfig, table: Surface) -> Self {
        Self { config, table }
    }

    /// The shipped configuration and table.
    pub fn load_default() -> Result<Self> {
        let config = PivotingConfig::load_default()?;
        let table = Surface::load(&config.table.surface)?;
        Ok(Self::new(config, table))
    }

    /// The parameters.
    pub fn config(&self) -> &PivotingConfig {
        &self.config
    }

    /// A feeding angle, uniform in the configured range.
    pub fn sample_feed_angle(&self, rng: &mut impl Rng) -> f64 {
        let [lo, hi] = self.config.feed.angle_range_rad;
        if hi > lo {
            rng.random_range(lo..=hi)
        } else {
            lo
        }
    }

    /// A goal angle, uniform in the configured range.
    pub fn sample_goal_angle(&self, rng: &mut impl Rng) -> f64 {
        let [lo, hi] = self.config.goal.angle_range_rad;
        if hi > lo {
            rng.random_range(lo..=hi)
        } else {
            lo
        }
    }

    /// The orientation of the grasp frame that tilts a tool at in-hand angle `theta_rad` by
    /// `tilt_rad` from the table normal (about grasp x).
    pub fn placing_rotation(&self, theta_rad: f64, tilt_rad: f64) -> UnitQuat {
        let r_ws = self.table.x_world_surface.rotation;
        let y = r_ws * Vector3::x();
        let z = -(r_ws * Vector3::z());
        let x = y.cross(&z);
        let base = membrane_core::math::rotation_from_axes(&x, &y, &z);
        base * UnitQuat::from_axis_angle(&Vector3::x_axis(), tilt_rad - theta_rad)
    }

    /// The goal: the in-hand pose with the goal angle at the start's in-hand position (grasp
    /// frame), the goal force along the table normal.
    pub fn goal(&self, episode: &PivotingEpisode) -> Goal {
        let [y, z] = episode.start_position_m;
        Goal {
            frame: PoseFrame::Grasp,
            x_frame_tool: planar_pose(y, z, episode.goal_rad),
            force_world_n: self.table.normal_world * self.config.goal.force_n,
        }
    }

    /// Starts an episode with the tool fed at `feed_rad`, towards `goal_rad`, tilted with
    /// `tilt_sign` (+1 or -1; the evaluation takes the sign towards the goal, the data
    /// collection a random one).
    #[allow(clippy::too_many_arguments)]
    pub fn start_with<C, W, R, F>(
        &self,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        feed_rad: f64,
        goal_rad: f64,
        tilt_sign: Option<f64>,
        seed: u64,
    ) -> Result<(PivotingEpisode, Observed, Estimate)>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        let [py, pz] = self.config.feed.position_m;
        let c = self.config.table.contact_point_m;
        let point = self.table.x_world_surface * Point3::new(c[0], c[1], 0.0);
        let normal = self.table.normal_world;
        let tilt = self.config.goal.tilt_rad;
        let gap = self.config.start.gap_m;
        let end = Point3::new(0.0, 0.0, 0.5 * tool.length_m);
        let mut sign = 1.0;
        let (observed, est) = start_episode(
            rig,
            tool,
            observer,
            &self.table,
            &self.config.start,
            &self.config.action_bounds,
            [py, pz, feed_rad],
            seed,
            |est| {
                let theta = planar_from_pose(&est.x_grasp_tool).theta_rad;
                sign = tilt_sign.unwrap_or(if goal_rad >= theta { 1.0 } else { -1.0 });
                let rotation = self.placing_rotation(theta, sign * tilt);
                place_above(
                    tool,
                    &est.x_grasp_tool,
                    rotation,
                    &end,
                    &point,
                    &normal,
                    gap,
                )
            },
        )?;
        let InHandPose {
            y_m: y,
            z_m: z,
            theta_rad: theta,
        } = planar_from_pose(&est.x_grasp_tool);
        Ok((
            PivotingEpisode {
                goal_rad,
                start_rad: theta,
                achieved_rad: theta,
                start_position_m: [y, z],
                tilt_sign: sign,
            },
            observed,
            est,
        ))
    }
}

impl Task for PivotingTask {
    type Episode = PivotingEpisode;

    fn name(&self) -> &'static str {
        "pivoting"
    }

    fn action_bounds(&self) -> ActionBounds {
        self.config.action_bounds
    }

    fn cost_weights(&self) -> CostWeights {
        self.config.cost
    }

    fn surface(&self) -> &Surface {
        &self.table
    }

    /// The evaluation protocol: a feeding angle and a goal drawn from `seed`, the tilt's sign
    /// towards the goal.
    fn start<C, W, R, F>(
        &self,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        seed: u64,
    ) -> Result<(PivotingEpisode, Observed, Estimate)>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let feed = self.sample_feed_angle(&mut rng);
        let goal = self.sample_goal_angle(&mut rng);
        self.start_with(rig, tool, observer, feed, goal, None, seed)
    }

    fn goals(
        &self,
        episode: &PivotingEpisode,
        _x: &TaskState,
        horizon: usize,
        out: &mut Vec<Goal>,
    ) {
        out.clear();
        let g = self.goal(episode);
        out.extend(std::iter::repeat_n(g, horizon));
    }

    fn update(
        &self,
        episode: &mut PivotingEpisode,
        observed: &Observed,
        x: Option<&TaskState>,
        actions: usize,
    ) -> Option<EndReason> {
        if observed.imprint_depth_m() < self.config.episode.drop_deformation_m {
            // The last stable angle stays as it was.
            return Some(EndReason::Dropped);
        }
        if let Some(x) = x {
            let theta = planar_from_pose(&x.x_grasp_tool).theta_rad;
            episode.achieved_rad = theta;
            let err = wrap_angle(episode.goal_rad - theta);
            if err.abs() <= self.config.goal.tolerance_rad {
                return Some(EndReason::Done);
            }
            let before = wrap_angle(episode.goal_rad - episode.start_rad);
            if err.signum() != before.signum() {
                return Some(EndReason::Overshoot);
            }
        }
        (actions >= self.config.episode.max_actions).then_some(EndReason::MaxActions)
    }
}
