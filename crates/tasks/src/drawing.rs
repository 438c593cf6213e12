//! Drawing with a marker (paper Sec. 4.2, appendix B): a straight line on the whiteboard, goal
//! poses along it (marker perpendicular to the board, tip on the line, a goal force into the
//! board), the coverage score on a 1 px/mm mask, and the Jacobian controller of the data
//! collection.
//!
//! Frames: the board frame S (origin at the board's centre, z out of the board). For a line of
//! direction `d` in the board plane, the drawing grasp frame has y along `d` (so `dy` moves
//! along the line), z into the board (so `dz > 0` presses) and x = y x z; the marker is
//! perpendicular to the board when its axis is along grasp z (`theta = 0`).

use crate::config::{CostWeights, DrawingConfig};
use crate::cost::{Goal, PoseFrame, TaskState};
use crate::error::{Error, Result};
use crate::path::DrawingPath;
use crate::rig::{Feeder, Observed, SensorRig};
use crate::score::{BoardMask, DrawingScore, drawing_score};
use crate::task::{EndReason, Task, start_episode};
use membrane_core::math::{Matrix3, Point3, Pose3, UnitQuat, Vector3, planar_from_pose};
use membrane_core::{ActionBounds, DepthCamera, GripperAction, Robot, WrenchSensor};
use membrane_observation::{Estimate, ObservationModel};
use membrane_scene::{Surface, ToolKind, ToolModel};
use rand::Rng;

/// A straight line on the board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// Start in the board frame (x, y), metres.
    pub start_board_m: [f64; 2],
    /// Direction in the board plane from the board's x axis, radians.
    pub angle_rad: f64,
    /// Length, metres.
    pub length_m: f64,
}

impl Line {
    /// The unit direction in the board frame.
    pub fn direction(&self) -> [f64; 2] {
        [self.angle_rad.cos(), self.angle_rad.sin()]
    }

    /// The board point at arc length `s` (clamped to the line), (x, y).
    pub fn point(&self, s_m: f64) -> [f64; 2] {
        let s = s_m.clamp(0.0, self.length_m);
        let d = self.direction();
        [
            self.start_board_m[0] + s * d[0],
            self.start_board_m[1] + s * d[1],
        ]
    }

    /// The end point (x, y).
    pub fn end(&self) -> [f64; 2] {
        self.point(self.length_m)
    }
}

/// The state of one drawing episode.
#[derive(Debug, Clone, PartialEq)]
pub struct DrawingEpisode {
    /// The line being drawn.
    pub line: Line,
    /// The marker's tip in the tool frame.
    pub tip_tool: Point3,
    /// Progress of the estimated tip along the line, metres.
    pub progress_m: f64,
    /// The tip's distance from the line across it, metres (last estimate).
    pub lateral_m: f64,
}

/// The drawing task.
#[derive(Debug, Clone)]
pub struct DrawingTask {
    config: DrawingConfig,
    board: Surface,
}

impl DrawingTask {
    /// A task from its parameters and the board.
    pub fn new(config: DrawingConfig, board: Surface) -> Self {
        Self { config, board }
    }

    /// The shipped configuration and board.
    pub fn load_default() -> Result<Self> {
        let config = DrawingConfig::load_default()?;
        let board = Surface::load(&config.board.surface)?;
        Ok(Self::new(config, board))
    }

    /// The parameters.
    pub fn config(&self) -> &DrawingConfig {
        &self.config
    }

    /// The evaluation line.
    pub fn evaluation_line(&self) -> Line {
        let l = &self.config.line;
        Line {
            start_board_m: l.start_board_m,
            angle_rad: l.angle_rad,
            length_m: l.length_m,
        }
    }

    /// A random line inside the board (its length within the configured range, shortened if
    /// the board is too small in that direction), for data collection.
    pub fn random_line(&self, rng: &mut impl Rng) -> Line {
        let [ex, ey] = self.board.extent_m;
        let margin = 0.05f64.min(0.25 * ex.min(ey));
        let [lo, hi] = self.config.collect.random_line_length_m;
        let angle = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let want = rng.random_range(lo..=hi);
        let (c, s) = (angle.cos(), angle.sin());
        // Longest line of this direction fitting the board less the margin.
        let fit = |extent: f64, comp: f64| {
            if comp.abs() < 1e-9 {
                f64::INFINITY
            } else {
                (extent - 2.0 * margin) / comp.abs()
            }
        };
        let length = want.min(fit(ex, c)).min(fit(ey, s)).max(0.01);
        let free_x = (ex - 2.0 * margin - length * c.abs()).max(0.0);
        let free_y = (ey - 2.0 * margin - length * s.abs()).max(0.0);
        let x_min = -0.5 * ex + margin + if c < 0.0 { length * c.abs() } else { 0.0 };
        let y_min = -0.5 * ey + margin + if s < 0.0 { length * s.abs() } else { 0.0 };
        Line {
            start_board_m: [
                x_min + rng.random_range(0.0..=1.0) * free_x,
                y_min + rng.random_range(0.0..=1.0) * free_y,
            ],
            angle_rad: angle,
            length_m: length,
        }
    }

    /// A board point in the world.
    pub fn board_to_world(&self, p: [f64; 2]) -> Point3 {
        self.board.x_world_surface * Point3::new(p[0], p[1], 0.0)
    }

    /// The drawing grasp frame's orientation for a line (see the module docs).
    pub fn grasp_rotation(&self, line: &Line) -> UnitQuat {
        let d = line.direction();
        let r_ws = self.board.x_world_surface.rotation;
        let y = r_ws * Vector3::new(d[0], d[1], 0.0);
        let z = -(r_ws * Vector3::z());
        let x = y.cross(&z);
        UnitQuat::from_matrix(&Matrix3::from_columns(&[x, y, z]))
    }

    /// The marker's tip in the tool frame.
    pub fn tip(tool: &ToolModel) -> Result<Point3> {
        match (tool.kind, tool.marker) {
            (ToolKind::Marker, Some(m)) => Ok(m.tip_tool),
            _ => Err(Error::Tool {
                tool: tool.name.clone(),
                reason: "drawing needs a marker (kind \"marker\" with a tip)".into(),
            }),
        }
    }

    /// The goal tool pose (world) with the tip at arc length `s_m`, `depth_m` into the board.
    pub fn goal_pose(&self, line: &Line, tip_tool: &Point3, s_m: f64, depth_m: f64) -> Pose3 {
        let r = self.grasp_rotation(line);
        let p = self.board_to_world(line.point(s_m)) - self.board.normal_world * depth_m;
        let t = p.coords - r * tip_tool.coords;
        Pose3::from_parts(t.into(), r)
    }

    /// The goal at arc length `s_m`: the tip on the line, the marker perpendicular, the goal
    /// force along the board normal.
    pub fn goal(&self, line: &Line, tip_tool: &Point3, s_m: f64) -> Goal {
        Goal {
            frame: PoseFrame::World,
            x_frame_tool: self.goal_pose(line, tip_tool, s_m, 0.0),
            force_world_n: self.board.normal_world * self.config.goal.force_n,
        }
    }

    /// Arc lengths of the goal poses along a line: every `goal_spacing_m`, ending at the end.
    pub fn goal_arc_lengths(&self, line: &Line) -> Vec<f64> {
        let h = self.config.line.goal_spacing_m;
        let n = (line.length_m / h).ceil() as usize;
        (1..=n).map(|k| (k as f64 * h).min(line.length_m)).collect()
    }

    /// The arc length of the next goal ahead of progress `s_m`.
    pub fn next_goal_arc(&self, line: &Line, s_m: f64) -> f64 {
        let h = self.config.line.goal_spacing_m;
        (((s_m / h).floor() + 1.0) * h).min(line.length_m)
    }

    /// The tip's position relative to a line: (progress along it, distance across it, height
    /// above the board), metres.
    pub fn tip_relative(&self, line: &Line, tip_world: &Point3) -> (f64, f64, f64) {
        let p = self
            .board
            .x_world_surface
            .inverse_transform_point(tip_world);
        let d = line.direction();
        let (rx, ry) = (p.x - line.start_board_m[0], p.y - line.start_board_m[1]);
        (rx * d[0] + ry * d[1], -rx * d[1] + ry * d[0], p.z)
    }

    /// The desired line as a mask of the board at `resolution_m`, as wide as the ink.
    pub fn desired_mask(
        &self,
        line: &Line,
        ink_width_m: f64,
        resolution_m: f64,
    ) -> Result<BoardMask> {
        let mut mask = BoardMask::empty(self.board.extent_m, resolution_m)?;
        mask.stroke(line.start_board_m, line.end(), ink_width_m);
        Ok(mask)
    }

    /// Scores the ink on the board against a line drawn by `tool`.
    pub fn score(&self, line: &Line, tool: &ToolModel, ink: &BoardMask) -> Result<DrawingScore> {
        let width = match tool.marker {
            Some(m) => m.ink_width_m,
            None => {
                return Err(Error::Tool {
                    tool: tool.name.clone(),
                    reason: "not a marker".into(),
                });
            }
        };
        let goal = self.desired_mask(line, width, ink.resolution_m)?;
        drawing_score(ink, &goal)
    }

    /// The built-in path `name` (`membrane_tasks::path::BUILTIN_NAMES`; `line` is
    /// [`DrawingTask::evaluation_line`]).
    pub fn builtin_path(&self, name: &str) -> Result<DrawingPath> {
        DrawingPath::builtin(name, &self.evaluation_line())
    }

    /// Checks that `tool` can draw `path` on this board ([`DrawingPath::validate`] at the
    /// marker's ink width, every point on the board).
    pub fn check_path(&self, path: &DrawingPath, tool: &ToolModel) -> Result<()> {
        let width = Self::ink_width(tool)?;
        path.validate(self.board.extent_m, 0.0, width)
    }

    /// The desired drawing of `path` as a mask of the board at `resolution_m`, as wide as the
    /// ink (the same flattened strokes the path was checked on; pen-up moves are not in it).
    pub fn path_mask(
        &self,
        path: &DrawingPath,
        ink_width_m: f64,
        resolution_m: f64,
    ) -> Result<BoardMask> {
        path.mask(self.board.extent_m, ink_width_m, resolution_m)
    }

    /// Scores the ink on the board against `path` drawn by `tool`: the paper's coverage and
    /// precision on the path's mask.
    pub fn score_path(
        &self,
        path: &DrawingPath,
        tool: &ToolModel,
        ink: &BoardMask,
    ) -> Result<DrawingScore> {
        let width = Self::ink_width(tool)?;
        let goal = self.path_mask(path, width, ink.resolution_m)?;
        drawing_score(ink, &goal)
    }

    fn ink_width(tool: &ToolModel) -> Result<f64> {
        tool.marker
            .map(|m| m.ink_width_m)
            .ok_or_else(|| Error::Tool {
                tool: tool.name.clone(),
                reason: "not a marker".into(),
            })
    }

    /// The Jacobian controller of the data collection: assuming the marker is held rigidly at
    /// its estimated in-hand pose, the action (inside the bounds, width kept) that brings it
    /// closest to the next goal, the tip `press_depth_m` into the board.
    pub fn jacobian_action(
        &self,
        line: &Line,
        tip_tool: &Point3,
        progress_m: f64,
        x_world_grasp: &Pose3,
        x_grasp_tool: &Pose3,
        width_m: f64,
    ) -> GripperAction {
        let s = self.next_goal_arc(line, progress_m);
        let target = self.goal_pose(line, tip_tool, s, self.config.collect.press_depth_m);
        let x_target_grasp = target * x_grasp_tool.inverse();
        let rel = x_world_grasp.inverse() * x_target_grasp;
        let (dy, dz, dphi) =
            membrane_core::robot_model::action_for_motion(x_world_grasp, &planar_from_pose(&rel));
        self.config
            .action_bounds
            .clamp(GripperAction::new(width_m, dy, dz, dphi))
            .get()
    }

    /// A uniformly random action inside the bounds.
    pub fn random_action(&self, rng: &mut impl Rng) -> GripperAction {
        uniform_action(&self.config.action_bounds, rng)
    }

    /// Starts an episode on `line` (the public [`Task::start`] draws the evaluation line).
    pub fn start_on<C, W, R, F>(
        &self,
        line: Line,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        seed: u64,
    ) -> Result<(DrawingEpisode, Observed, Estimate)>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        let tip = Self::tip(tool)?;
        let rotation = self.grasp_rotation(&line);
        let start_point = self.board_to_world(line.start_board_m);
        let normal = self.board.normal_world;
        let gap = self.config.start.gap_m;
        let (observed, est) = start_episode(
            rig,
            tool,
            observer,
            &self.board,
            &self.config.start,
            &self.config.action_bounds,
            [0.0, 0.0, 0.0],
            seed,
            |est| {
                crate::task::place_above(
                    tool,
                    &est.x_grasp_tool,
                    rotation,
                    &tip,
                    &start_point,
                    &normal,
                    gap,
                )
            },
        )?;
        let mut episode = DrawingEpisode {
            line,
            tip_tool: tip,
            progress_m: 0.0,
            lateral_m: 0.0,
        };
        let x = crate::task::task_state(&observed, &est);
        let _ = self.update(&mut episode, &observed, Some(&x), 0);
        episode.progress_m = episode.progress_m.max(0.0);
        Ok((episode, observed, est))
    }

    fn tip_of(&self, x: &TaskState, tip_tool: &Point3) -> Point3 {
        x.x_world_grasp * x.x_grasp_tool * tip_tool
    }
}

/// A uniformly random action inside `bounds`.
pub fn uniform_action(bounds: &ActionBounds, rng: &mut impl Rng) -> GripperAction {
    let lo = bounds.low().to_array();
    let hi = bounds.high().to_array();
    GripperAction::from_array(std::array::from_fn(|i| {
        if hi[i] > lo[i] {
            rng.random_range(lo[i]..=hi[i])
        } else {
            lo[i]
        }
    }))
}

impl Task for DrawingTask {
    type Episode = DrawingEpisode;

    fn name(&self) -> &'static str {
        "drawing"
    }

    fn action_bounds(&self) -> ActionBounds {
        self.config.action_bounds
    }

    fn cost_weights(&self) -> CostWeights {
        self.config.cost
    }

    fn surface(&self) -> &Surface {
        &self.board
    }

    fn start<C, W, R, F>(
        &self,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        seed: u64,
    ) -> Result<(DrawingEpisode, Observed, Estimate)>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        self.start_on(self.evaluation_line(), rig, tool, observer, seed)
    }

    fn goals(&self, episode: &DrawingEpisode, _x: &TaskState, horizon: usize, out: &mut Vec<Goal>) {
        out.clear();
        let h = self.config.line.goal_spacing_m;
        let first = self.next_goal_arc(&episode.line, episode.progress_m);
        for k in 0..horizon {
            let s = (first + k as f64 * h).min(episode.line.length_m);
            out.push(self.goal(&episode.line, &episode.tip_tool, s));
        }
    }

    fn update(
        &self,
        episode: &mut DrawingEpisode,
        observed: &Observed,
        x: Option<&TaskState>,
        actions: usize,
    ) -> Option<EndReason> {
        if observed.imprint_depth_m() < self.config.episode.drop_deformation_m {
            return Some(EndReason::Dropped);
        }
        if let Some(x) = x {
            let tip = self.tip_of(x, &episode.tip_tool);
            let (s, lateral, height) = self.tip_relative(&episode.line, &tip);
            episode.progress_m = episode.progress_m.max(s);
            episode.lateral_m = lateral;
            let b = self.board.x_world_surface.inverse_transform_point(&tip);
            let m = self.config.board.workspace_margin_m;
            let [ex, ey] = self.board.extent_m;
            if b.x.abs() > 0.5 * ex + m
                || b.y.abs() > 0.5 * ey + m
                || height > self.config.board.max_lift_m
            {
                return Some(EndReason::LeftWorkspace);
            }
            if episode.progress_m >= episode.line.length_m - self.config.line.end_tolerance_m {
                return Some(EndReason::Done);
            }
        }
        (actions >= self.config.episode.max_actions).then_some(EndReason::MaxActions)
    }
}
