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
use crate::path::{DrawingPath, Stroke};
use crate::rig::{Feeder, Observed, SensorRig};
use crate::score::{BoardMask, DrawingScore, drawing_score};
use crate::task::{EndReason, Task, start_episode};
use membrane_core::math::{Point3, Pose3, UnitQuat, Vector3, planar_from_pose, wrap_angle};
use membrane_core::{ActionBounds, DepthCamera, GripperAction, Robot, WrenchSensor};
use membrane_observation::{Estimate, ObservationModel};
use membrane_scene::{Surface, ToolKind, ToolModel};
use rand::Rng;

/// The ink width at which [`DrawingTask::with_path`] checks a path before a tool is known,
/// metres (each episode checks it again at its marker's width).
const MIN_CHECK_INK_WIDTH_M: f64 = 1e-3;

/// The most the hand turns about the grasp axis to put a tilted marker down upright
/// ([`DrawingTask::upright_rotation`]), radians (60 deg).
const MAX_UPRIGHT_RAD: f64 = std::f64::consts::FRAC_PI_3;

/// The most the grasp plane turns away from the path's direction to bring the tip back onto
/// it, radians (45 deg).
const MAX_PURSUIT_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// How far behind the episode's progress the tip is looked for on its stroke, metres.
const PROJECTION_BEHIND_M: f64 = 0.03;
/// How far ahead of the episode's progress the tip is looked for on its stroke, metres (three
/// of the longest forward actions).
const PROJECTION_AHEAD_M: f64 = 0.06;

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
    /// The path being drawn.
    pub path: DrawingPath,
    /// The stroke being drawn (an index into `path.strokes`).
    pub stroke: usize,
    /// The marker's tip in the tool frame.
    pub tip_tool: Point3,
    /// Progress of the estimated tip along the stroke, metres.
    pub progress_m: f64,
    /// The tip's distance from the stroke across it, metres (last estimate).
    pub lateral_m: f64,
    /// The direction of the grasp plane on the board: grasp y from the board's x axis,
    /// radians (what the wrist's last yaw set).
    pub heading_rad: f64,
    /// The arc length of the last corner of the stroke the wrist turned at (negative: none
    /// yet), metres.
    pub corner_done_m: f64,
}

impl DrawingEpisode {
    /// The stroke being drawn.
    pub fn current_stroke(&self) -> &Stroke {
        &self.path.strokes[self.stroke]
    }

    /// Whether the stroke being drawn is the path's last.
    pub fn on_last_stroke(&self) -> bool {
        self.stroke + 1 >= self.path.strokes.len()
    }
}

/// What [`DrawingTask::follow`] did between two actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FollowMove {
    /// The wrist yawed about the board normal through the estimated tip, radians.
    Yaw(f64),
    /// The wrist turned at a corner, radians: the drag's tilt undone on the board, the pen
    /// lifted, estimated again, turned and put down with its tip over the corner.
    Corner(f64),
    /// The pen rose, moved and came down at the start of the next stroke.
    PenUp,
}

/// The drawing task.
#[derive(Debug, Clone)]
pub struct DrawingTask {
    config: DrawingConfig,
    board: Surface,
    path: Option<DrawingPath>,
}

impl DrawingTask {
    /// A task from its parameters and the board.
    pub fn new(config: DrawingConfig, board: Surface) -> Self {
        Self {
            config,
            board,
            path: None,
        }
    }

    /// The same task drawing `path` wherever it drew the evaluation line ([`Task::start`],
    /// the evaluation share of data collection); the path must lie on the board.
    pub fn with_path(mut self, path: DrawingPath) -> Result<Self> {
        path.validate(self.board.extent_m, 0.0, MIN_CHECK_INK_WIDTH_M)?;
        self.path = Some(path);
        Ok(self)
    }

    /// What the task draws: the path it was given ([`DrawingTask::with_path`]) or the
    /// evaluation line as a path (`line`).
    pub fn evaluation_path(&self) -> Result<DrawingPath> {
        match &self.path {
            Some(p) => Ok(p.clone()),
            None => DrawingPath::builtin("line", &self.evaluation_line()),
        }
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
        self.grasp_rotation_along(line.angle_rad)
    }

    /// The drawing grasp frame's orientation with grasp y along the board direction
    /// `heading_rad` (from the board's x axis), z into the board.
    pub fn grasp_rotation_along(&self, heading_rad: f64) -> UnitQuat {
        let r_ws = self.board.x_world_surface.rotation;
        let y = r_ws * Vector3::new(heading_rad.cos(), heading_rad.sin(), 0.0);
        let z = -(r_ws * Vector3::z());
        let x = y.cross(&z);
        membrane_core::math::rotation_from_axes(&x, &y, &z)
    }

    /// The grasp frame's orientation with its y axis along `heading_rad` on the board that
    /// holds a tool at in-hand pose `x_grasp_tool` perpendicular to the board: the hand turned
    /// about the grasp axis (x) against the in-hand angle, by at most `MAX_UPRIGHT_RAD` (60
    /// deg: further over, the grasp plane would point off the board and its heading with it).
    pub fn upright_rotation(&self, heading_rad: f64, x_grasp_tool: &Pose3) -> UnitQuat {
        let theta = planar_from_pose(x_grasp_tool).theta_rad;
        self.grasp_rotation_along(heading_rad)
            * UnitQuat::from_axis_angle(
                &Vector3::x_axis(),
                (-theta).clamp(-MAX_UPRIGHT_RAD, MAX_UPRIGHT_RAD),
            )
    }

    /// The board direction of a grasp pose's y axis (from the board's x axis), radians.
    pub fn heading_of(&self, x_world_grasp: &Pose3) -> f64 {
        let y =
            self.board.x_world_surface.rotation.inverse() * (x_world_grasp.rotation * Vector3::y());
        y.y.atan2(y.x)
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

    /// The goal tool pose (world) with the tip at arc length `s_m` of the episode's stroke,
    /// `depth_m` into the board, the grasp plane along the episode's heading.
    pub fn goal_pose(&self, episode: &DrawingEpisode, s_m: f64, depth_m: f64) -> Pose3 {
        let r = self.grasp_rotation_along(episode.heading_rad);
        let p =
            self.board_to_world(self.goal_point(episode, s_m)) - self.board.normal_world * depth_m;
        let t = p.coords - r * episode.tip_tool.coords;
        Pose3::from_parts(t.into(), r)
    }

    /// The board point the tip aims at for arc length `s_m` of the episode's stroke: on a curve,
    /// moved out so that the tip's straight runs from goal to goal (one action each, about
    /// `goal_spacing_m` long) lie on the curve on average ([`Stroke::chord_point_at`], between
    /// the corners either side); on a straight stretch, the stroke's own point.
    pub fn goal_point(&self, episode: &DrawingEpisode, s_m: f64) -> [f64; 2] {
        let stroke = episode.current_stroke();
        let lo = episode.corner_done_m.max(0.0);
        let hi = self.stop_arc(episode);
        stroke.chord_point_at(s_m, self.spacing(episode), lo, hi)
    }

    /// The goal at arc length `s_m`: the tip on the stroke, the marker perpendicular, the goal
    /// force along the board normal.
    pub fn goal(&self, episode: &DrawingEpisode, s_m: f64) -> Goal {
        Goal {
            frame: PoseFrame::World,
            x_frame_tool: self.goal_pose(episode, s_m, 0.0),
            force_world_n: self.board.normal_world * self.config.goal.force_n,
        }
    }

    /// Where the goals of the episode's stroke stop for now: the next corner the wrist has not
    /// turned at, or the stroke's end, metres of arc.
    pub fn stop_arc(&self, episode: &DrawingEpisode) -> f64 {
        let stroke = episode.current_stroke();
        stroke
            .corners_m(self.config.path.corner_turn_rad)
            .into_iter()
            .find(|&c| c > episode.corner_done_m + 1e-9)
            .unwrap_or_else(|| stroke.length_m())
    }

    /// The arc length of the next goal ahead of the episode's progress, no further than
    /// [`DrawingTask::stop_arc`]: every `goal_spacing_m` along the stroke, or, on a curved
    /// stroke with `[path] goals_from_tip`, one spacing ahead of the tip's progress (so that
    /// every chord the tip runs to its goal is one spacing long, the length the curve's goal
    /// offset is made for).
    pub fn next_goal_arc(&self, episode: &DrawingEpisode) -> f64 {
        let h = self.config.line.goal_spacing_m;
        let path = &self.config.path;
        let s = if path.goals_from_tip && episode.current_stroke().is_curved(path.corner_turn_rad) {
            episode.progress_m.max(0.0) + self.spacing(episode)
        } else {
            ((episode.progress_m / h).floor() + 1.0) * h
        };
        s.min(self.stop_arc(episode))
    }

    /// The goals' spacing ahead of the episode's progress, metres: `line.goal_spacing_m`, or
    /// on a curved stroke with `[path] curve_sag_m` set, [`DrawingTask::curve_spacing`] there
    /// (between the corners either side).
    pub fn spacing(&self, episode: &DrawingEpisode) -> f64 {
        let lo = episode.corner_done_m.max(0.0);
        let hi = self.stop_arc(episode);
        self.curve_spacing(episode.current_stroke(), episode.progress_m, lo, hi)
    }

    /// The spacing of the goals on `stroke` ahead of arc length `s_m`, metres: the largest, up
    /// to `line.goal_spacing_m`, whose straight run sags off the curve there by no more than
    /// `path.curve_sag_m` (`kappa h^2 / 8 <= sag`), never below `path.curve_min_spacing_m`.
    /// The curvature is read inside `[lo_m, hi_m]` ([`Stroke::curvature_ahead`]). Lines,
    /// polygons, and every stroke with `curve_sag_m` 0 get `line.goal_spacing_m`.
    pub fn curve_spacing(&self, stroke: &Stroke, s_m: f64, lo_m: f64, hi_m: f64) -> f64 {
        let path = &self.config.path;
        if path.curve_sag_m <= 0.0 || !stroke.is_curved(path.corner_turn_rad) {
            return self.config.line.goal_spacing_m;
        }
        self.curved_spacing(stroke, s_m, lo_m, hi_m)
    }

    /// [`DrawingTask::curve_spacing`] on a stroke known to be curved, with `curve_sag_m` set.
    fn curved_spacing(&self, stroke: &Stroke, s_m: f64, lo_m: f64, hi_m: f64) -> f64 {
        let h = self.config.line.goal_spacing_m;
        let path = &self.config.path;
        let kappa = stroke.curvature_ahead(s_m, h, lo_m, hi_m);
        if kappa < 1e-6 {
            return h;
        }
        (8.0 * path.curve_sag_m / kappa)
            .sqrt()
            .clamp(path.curve_min_spacing_m.min(h), h)
    }

    /// The action space of the episode's next step within `bounds` (the planner's): on a
    /// curved stroke with `[path] curve_sag_m` set, the hand moves no further along the grasp
    /// plane than the goals' spacing there ([`DrawingTask::spacing`]), so that each of the
    /// tip's straight runs is about one spacing; elsewhere `bounds` itself.
    pub fn step_bounds(&self, episode: &DrawingEpisode, bounds: &ActionBounds) -> ActionBounds {
        let path = &self.config.path;
        let curved = episode.current_stroke().is_curved(path.corner_turn_rad);
        let h = self.spacing(episode);
        let (low, mut high) = (bounds.low(), bounds.high());
        if path.curve_sag_m <= 0.0 || !curved || h >= high.dy_m {
            return *bounds;
        }
        high.dy_m = h.max(low.dy_m);
        ActionBounds::new(low, high).unwrap_or(*bounds)
    }

    /// The tip's position relative to the episode's stroke near its progress: (progress along
    /// it, distance across it, height above the board), metres.
    pub fn tip_relative(&self, episode: &DrawingEpisode, tip_world: &Point3) -> (f64, f64, f64) {
        let p = self
            .board
            .x_world_surface
            .inverse_transform_point(tip_world);
        let s = episode.progress_m;
        let (along, across) = episode.current_stroke().project(
            [p.x, p.y],
            s - PROJECTION_BEHIND_M,
            s + PROJECTION_AHEAD_M,
        );
        (along, across, p.z)
    }

    /// The actions an episode drawing `path` may take: `episode.max_actions` for a path as
    /// long as the evaluation line, in proportion for a longer one (a curve drawn in shorter
    /// steps counted longer by as much).
    pub fn action_budget(&self, path: &DrawingPath) -> usize {
        let n = self.config.episode.max_actions;
        let scaled = (n as f64 * self.budget_length_m(path) / self.config.line.length_m).ceil();
        if scaled.is_finite() && scaled > n as f64 {
            scaled as usize
        } else {
            n
        }
    }

    /// The length the action budget is made for, metres: the strokes' length, where a curve's
    /// goals are closer than `line.goal_spacing_m` ([`DrawingTask::curve_spacing`]) counted
    /// in goal spacings (each millimetre of the curve as `goal_spacing_m / spacing` of them),
    /// so that a curve drawn in shorter steps gets as many more actions.
    fn budget_length_m(&self, path: &DrawingPath) -> f64 {
        let h = self.config.line.goal_spacing_m;
        let turn = self.config.path.corner_turn_rad;
        path.strokes
            .iter()
            .map(|stroke| {
                let len = stroke.length_m();
                if self.config.path.curve_sag_m <= 0.0 || !stroke.is_curved(turn) {
                    return len;
                }
                let mut bounds = vec![0.0];
                bounds.extend(stroke.corners_m(turn));
                bounds.push(len);
                let step = 1e-3;
                let n = (len / step).ceil().max(1.0) as usize;
                let ds = len / n as f64;
                (0..n)
                    .map(|i| {
                        let s = (i as f64 + 0.5) * ds;
                        let k = bounds
                            .partition_point(|&b| b <= s)
                            .clamp(1, bounds.len() - 1);
                        ds * h / self.curved_spacing(stroke, s, bounds[k - 1], bounds[k])
                    })
                    .sum()
            })
            .sum()
    }

    /// A new episode drawing `path` with the marker tip `tip_tool`, at its first stroke's
    /// start, the grasp plane along that stroke's first segment.
    pub fn episode_on(path: DrawingPath, tip_tool: Point3) -> DrawingEpisode {
        let heading_rad = path.strokes[0].direction_at_rad(0.0);
        DrawingEpisode {
            path,
            stroke: 0,
            tip_tool,
            progress_m: 0.0,
            lateral_m: 0.0,
            heading_rad,
            corner_done_m: f64::NEG_INFINITY,
        }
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
    /// closest to the episode's next goal, the tip `press_depth_m` into the board.
    pub fn jacobian_action(
        &self,
        episode: &DrawingEpisode,
        x_world_grasp: &Pose3,
        x_grasp_tool: &Pose3,
        width_m: f64,
    ) -> GripperAction {
        let s = self.next_goal_arc(episode);
        let target = self.goal_pose(episode, s, self.config.collect.press_depth_m);
        let x_target_grasp = target * x_grasp_tool.inverse();
        let rel = x_world_grasp.inverse() * x_target_grasp;
        let (dy, dz, dphi) =
            membrane_core::robot_model::action_for_motion(x_world_grasp, &planar_from_pose(&rel));
        self.config
            .action_bounds
            .clamp(GripperAction::new(width_m, dy, dz, dphi))
            .get()
    }

    /// Starts an episode drawing `path` (checked first, [`DrawingTask::check_path`]): the hand
    /// placed with the tip above the first stroke's start and the grasp plane along it, then
    /// pressed onto the board.
    pub fn start_path<C, W, R, F>(
        &self,
        path: DrawingPath,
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
        self.check_path(&path, tool)?;
        let mut episode = Self::episode_on(path, tip);
        let rotation = self.grasp_rotation_along(episode.heading_rad);
        let start_point = self.board_to_world(episode.current_stroke().point_at(0.0));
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
        let x = crate::task::task_state(&observed, &est);
        let _ = self.update(&mut episode, &observed, Some(&x), 0);
        episode.progress_m = episode.progress_m.max(0.0);
        Ok((episode, observed, est))
    }

    /// The wrist's move between two actions that keeps the grasp plane on the path, if one is
    /// due, made on `rig` (a robot motion outside the action space, as a robot yaws its wrist
    /// between steps; docs/control.md, "Drawing a path"):
    ///
    /// - at the end of a stroke that is not the last: the pen rises `path.pen_up_lift_m`, moves
    ///   above the next stroke's start with the grasp plane along it, and comes down as an
    ///   episode starts (pressed until the wrist measures `start.press_force_n`);
    /// - at a corner (the tip within `path.corner_tolerance_m` of it): the hand moves back over
    ///   the tip by the drag's tilt of the marker, the pen rises `path.corner_lift_m` (with
    ///   `corner_lift_m` 0 the wrist turns on the board about the estimated tip instead), is
    ///   estimated again, turns to the next segment's direction with the tip over the corner,
    ///   and comes down pressed;
    /// - otherwise a yaw about the board normal through the estimated tip to the direction from
    ///   it to the next goal on the path (or the one after, where the tip is within half a goal
    ///   spacing of it; with `path.lookahead_m` > 0, the path point that far ahead of the tip's
    ///   progress), when it exceeds `path.min_yaw_rad`, then the pen pressed down again where
    ///   the board's force fell under `path.repress_force_n`. The tip thus runs along the
    ///   path's chords and back onto the path where it strayed across it; a straight line,
    ///   which the grasp plane contains, never yaws.
    ///
    /// Returns the move and the state after it with its estimate (warm-started from `est`);
    /// `None` when no move was due.
    #[allow(clippy::too_many_arguments)]
    pub fn follow<C, W, R, F>(
        &self,
        episode: &mut DrawingEpisode,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        observed: &Observed,
        est: &Estimate,
        seed: u64,
    ) -> Result<Option<(FollowMove, Observed, Estimate)>>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        let cfg = self.config.path;
        let stroke_len = episode.current_stroke().length_m();
        let x_world_grasp = observed.state.x_world_grasp;
        let tip_world = x_world_grasp * est.x_grasp_tool * episode.tip_tool;
        let plane = crate::task::surface_plane(&self.board)?;
        let done_stroke = episode.progress_m >= stroke_len - self.config.line.end_tolerance_m;
        let mv = if done_stroke && !episode.on_last_stroke() {
            let reach_m = self.undo_reach_m(episode.current_stroke(), stroke_len, tool)?;
            episode.stroke += 1;
            episode.progress_m = 0.0;
            episode.corner_done_m = f64::NEG_INFINITY;
            episode.heading_rad = episode.current_stroke().direction_at_rad(0.0);
            let start = episode.current_stroke().point_at(0.0);
            // As at a corner: lifted where the drag tilts the marker, the tilt springs back
            // and the tip runs on past the stroke's end, inking.
            self.undo_and_place(
                rig,
                tool,
                observer,
                episode,
                est,
                &x_world_grasp,
                &tip_world,
                reach_m,
                start,
                self.config.path.pen_up_lift_m,
            )?;
            FollowMove::PenUp
        } else if done_stroke {
            return Ok(None);
        } else {
            let stop = self.stop_arc(episode);
            let stroke = episode.current_stroke().clone();
            let at_corner =
                stop < stroke_len && episode.progress_m >= stop - cfg.corner_tolerance_m;
            let (target, corner) = if at_corner {
                episode.corner_done_m = stop;
                episode.progress_m = episode.progress_m.max(stop);
                (stroke.direction_at_rad(stop), true)
            } else {
                let b = self
                    .board
                    .x_world_surface
                    .inverse_transform_point(&tip_world);
                let from = [b.x, b.y];
                let h = self.spacing(episode);
                let away = |s: f64| {
                    let p = self.goal_point(episode, s);
                    (
                        [p[0] - from[0], p[1] - from[1]],
                        (p[0] - from[0]).hypot(p[1] - from[1]),
                    )
                };
                let (d, len) = if cfg.lookahead_m > 0.0 {
                    away((episode.progress_m + cfg.lookahead_m).min(stop))
                } else {
                    // The goal the planner aims at next, or the one after where the tip is
                    // nearly there: the tip then runs along the path's chord to it.
                    let g = self.next_goal_arc(episode);
                    match away(g) {
                        (_, len) if len < 0.5 * h => away((g + h).min(stop)),
                        v => v,
                    }
                };
                // Never more than `MAX_PURSUIT_RAD` off the path's own direction: a tip that
                // ran past its goal must not turn the pen back.
                let along = stroke.direction_at_rad(episode.progress_m.clamp(0.0, stop));
                if len < 1e-4 {
                    (along, false)
                } else {
                    let off = wrap_angle(d[1].atan2(d[0]) - along);
                    (along + off.clamp(-MAX_PURSUIT_RAD, MAX_PURSUIT_RAD), false)
                }
            };
            let heading = self.heading_of(&x_world_grasp);
            let yaw = wrap_angle(target - heading);
            episode.heading_rad = target;
            if yaw.abs() < cfg.min_yaw_rad {
                return Ok(None);
            }
            let n = self.board.normal_world;
            if corner && cfg.corner_lift_m > 0.0 {
                // Off the board for the turn: on it, the true tip swings round the estimated
                // one by what the estimate has wrong, and that swing is ink. First, on the
                // board, the hand moves back over the tip by what the drag has tilted the
                // marker (lifted as it is, the tilt springs back and the tip runs on past the
                // corner, inking); then it is lifted, estimated again where it has settled,
                // and put down with its tip over the corner (where the last action carried it
                // past or short of it).
                let reach_m = self.undo_reach_m(&stroke, stop, tool)?;
                self.undo_and_place(
                    rig,
                    tool,
                    observer,
                    episode,
                    est,
                    &x_world_grasp,
                    &tip_world,
                    reach_m,
                    stroke.point_at(stop),
                    cfg.corner_lift_m,
                )?;
            } else {
                let r = UnitQuat::from_axis_angle(&nalgebra::Unit::new_normalize(n), yaw);
                let t =
                    tip_world.coords + r * (x_world_grasp.translation.vector - tip_world.coords);
                rig.robot()
                    .move_to(Pose3::from_parts(t.into(), r * x_world_grasp.rotation))?;
                if cfg.repress_force_n > 0.0 {
                    let after = rig.observe()?;
                    if crate::task::normal_force_n(&after, observer.gripper(), &n)
                        < cfg.repress_force_n
                    {
                        self.press_down(rig, observer)?;
                    }
                }
            }
            if corner {
                FollowMove::Corner(yaw)
            } else {
                FollowMove::Yaw(yaw)
            }
        };
        let observed = rig.observe()?;
        let est =
            crate::task::estimate(observer, &observed, &plane, Some(&est.x_grasp_tool), seed)?;
        Ok(Some((mv, observed, est)))
    }

    /// How far the hand may move back on the board before the pen is lifted at arc length
    /// `at_m` of `stroke` (its end, or a corner), metres: where the marker is tilted far, the
    /// move drags the tip back with it along the stroke's direction there, and on a curve of
    /// curvature `kappa` a straight drag of `d` leaves the curve by `kappa d^2 / 2`; it is
    /// kept within half the ink width, `d <= sqrt(w / kappa)` (unbounded on a straight end).
    fn undo_reach_m(&self, stroke: &Stroke, at_m: f64, tool: &ToolModel) -> Result<f64> {
        let kappa = stroke.curvature_before(at_m, self.config.line.goal_spacing_m);
        let w = Self::ink_width(tool)?;
        Ok(if kappa > 1e-6 {
            (w / kappa).sqrt()
        } else {
            f64::INFINITY
        })
    }

    /// Moves the hand, on the board, back over the tip by what the drag has tilted the marker
    /// in the hand (the estimate's in-hand angle; the marker upright at angle 0), parallel to
    /// the board, by at most `reach_m` ([`DrawingTask::undo_reach_m`]), from the measured hand
    /// pose `x_world_grasp`; then [`DrawingTask::place_from_air`] at `point_board` from
    /// `lift_m` up: the move at a corner and at a stroke's end, where the tilt would otherwise
    /// spring back in the air and the tip run on past the point, inking.
    #[allow(clippy::too_many_arguments)]
    fn undo_and_place<C, W, R, F>(
        &self,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        episode: &DrawingEpisode,
        est: &Estimate,
        x_world_grasp: &Pose3,
        tip_world: &Point3,
        reach_m: f64,
        point_board: [f64; 2],
        lift_m: f64,
    ) -> Result<()>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        let n = self.board.normal_world;
        let q = est.planar;
        let upright = membrane_core::InHandPose::new(q.y_m, q.z_m, 0.0).to_pose();
        let tip_upright = x_world_grasp * upright * episode.tip_tool;
        let back = tip_world - tip_upright;
        let back = back - n * n.dot(&back);
        let len = back.norm();
        let back = if len > reach_m {
            back * (reach_m / len)
        } else {
            back
        };
        rig.robot().move_to(Pose3::from_parts(
            (x_world_grasp.translation.vector + back).into(),
            x_world_grasp.rotation,
        ))?;
        self.place_from_air(
            rig,
            tool,
            observer,
            episode,
            &est.x_grasp_tool,
            point_board,
            lift_m,
        )
    }

    /// The pen lifted by `lift_m`, estimated again in the air, moved with its tip above
    /// `point_board` and the grasp plane along the episode's heading, brought down and pressed:
    /// the pen-up move to a stroke's start, and the turn at a corner.
    #[allow(clippy::too_many_arguments)]
    fn place_from_air<C, W, R, F>(
        &self,
        rig: &mut SensorRig<C, W, R, F>,
        tool: &ToolModel,
        observer: &ObservationModel,
        episode: &DrawingEpisode,
        x_grasp_tool: &Pose3,
        point_board: [f64; 2],
        lift_m: f64,
    ) -> Result<()>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        let normal = self.board.normal_world;
        let lift = lift_m;
        let here = rig.grasp_pose()?;
        let up = Pose3::from_parts(
            (here.translation.vector + normal * lift).into(),
            here.rotation,
        );
        rig.robot().move_to(up)?;
        // Off the board the tool settles in the hand (a marker tilted by the drag turns back):
        // place it from where it is now.
        let plane = crate::task::surface_plane(&self.board)?;
        let lifted = rig.observe()?;
        let x_grasp_tool =
            crate::task::estimate(observer, &lifted, &plane, Some(x_grasp_tool), 0)?.x_grasp_tool;
        let target = self.board_to_world(point_board);
        let rotation = if self.config.path.upright {
            self.upright_rotation(episode.heading_rad, &x_grasp_tool)
        } else {
            self.grasp_rotation_along(episode.heading_rad)
        };
        let above = crate::task::place_above(
            tool,
            &x_grasp_tool,
            rotation,
            &episode.tip_tool,
            &target,
            &normal,
            lift,
        );
        rig.robot().move_to(above)?;
        let down = Pose3::from_parts(
            (above.translation.vector - normal * (lift - self.config.start.gap_m)).into(),
            above.rotation,
        );
        rig.robot().move_to(down)?;
        self.press_down(rig, observer)
    }

    /// Presses the pen onto the board at the width it has, as an episode starts.
    fn press_down<C, W, R, F>(
        &self,
        rig: &mut SensorRig<C, W, R, F>,
        observer: &ObservationModel,
    ) -> Result<()>
    where
        C: DepthCamera,
        W: WrenchSensor,
        R: Robot,
        F: Feeder,
    {
        let width = rig.width_m()?;
        crate::task::press_onto(
            rig,
            observer.gripper(),
            &self.board,
            &self.config.start,
            width,
        )?;
        Ok(())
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
        self.start_path(self.evaluation_path()?, rig, tool, observer, seed)
    }

    fn goals(&self, episode: &DrawingEpisode, _x: &TaskState, horizon: usize, out: &mut Vec<Goal>) {
        out.clear();
        let h = self.spacing(episode);
        let first = self.next_goal_arc(episode);
        let stop = self.stop_arc(episode);
        for k in 0..horizon {
            let s = (first + k as f64 * h).min(stop);
            out.push(self.goal(episode, s));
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
            let (s, lateral, height) = self.tip_relative(episode, &tip);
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
            if episode.on_last_stroke()
                && episode.progress_m
                    >= episode.current_stroke().length_m() - self.config.line.end_tolerance_m
            {
                return Some(EndReason::Done);
            }
        }
        (actions >= self.action_budget(&episode.path)).then_some(EndReason::MaxActions)
    }
}
