//! Task parameters from `assets/config/tasks/{drawing,pivoting}.toml`.
//!
//! Every table and key is listed in the shipped files with its unit and source; unknown keys
//! are errors naming the file and the key, so a typo never leaves a default silently in place.

use crate::error::{Error, Result};
use membrane_core::{ActionBounds, GripperAction};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The object-pose and wrench weights of the cost (appendix A.4).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostWeights {
    /// Weight of the object-pose loss (the paper: 1).
    pub pose_weight: f64,
    /// Weight of the wrench MSE (the paper's `alpha_w = 1e-4`).
    pub wrench_weight: f64,
}

/// How an episode starts: references, feeding, pressing onto the surface.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartConfig {
    /// Undeformed frames averaged into each bubble's reference before the tool is fed.
    pub reference_frames: usize,
    /// How far each membrane is pressed in by the tool when it is fed, metres: the feeding
    /// width follows from the tool's grasp radius and the gripper's width-to-gap map
    /// ([`StartConfig::feed_width_m`]).
    pub squeeze_m: f64,
    /// Gap between the tool's lowest point and the surface before pressing, metres.
    pub gap_m: f64,
    /// The press stops once the wrist measures this force along the surface normal, N.
    pub press_force_n: f64,
    /// Step of the press towards the surface, metres.
    pub press_step_m: f64,
    /// Most press steps.
    pub press_max_steps: usize,
}

impl StartConfig {
    /// The width at which `gripper` presses each membrane `squeeze_m` into a tool of grasp
    /// radius `radius_m`, clamped into the action bounds' width range.
    pub fn feed_width_m(
        &self,
        radius_m: f64,
        gripper: &membrane_scene::GripperModel,
        bounds: &ActionBounds,
    ) -> f64 {
        width_for_squeeze_m(radius_m, gripper, self.squeeze_m)
            .unwrap_or(bounds.low().grasp_width_m)
            .clamp(bounds.low().grasp_width_m, bounds.high().grasp_width_m)
    }
}

/// The grip the controller may use (planning only: collection has its own, lower floors,
/// [`DrawingCollectConfig::min_squeeze_m`] and [`PivotingCollectConfig::min_squeeze_m`]).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripConfig {
    /// The grip floor: the planner's widths (every method's, the pseudo-random policy's too)
    /// stay where each membrane is pressed at least this far into the grasped tool, metres
    /// (from the tool's grasp radius and the gripper's width-to-gap map; 0: the whole width
    /// range). Our width axis is the commanded closure (apex gap 18 mm - 0.7 w), not the
    /// paper's finger distance: at the drawing range's low end (10 mm) a 9 mm marker is held
    /// by 3.5 mm, its imprint barely passes the observation model's 3 mm threshold, and a
    /// loose marker turns in the hand instead of sliding its tip (docs/control.md).
    pub min_squeeze_m: f64,
}

impl GripConfig {
    /// `bounds` with the grip floor for a tool of grasp radius `radius_m` held by `gripper`.
    /// Where no width inside the bounds reaches the floor, the width is pinned at the bound
    /// that squeezes most.
    pub fn planning_bounds(
        &self,
        bounds: &ActionBounds,
        radius_m: f64,
        gripper: &membrane_scene::GripperModel,
    ) -> Result<ActionBounds> {
        if !radius_m.is_finite() {
            return Ok(*bounds);
        }
        match squeeze_floor_width_m(radius_m, gripper, self.min_squeeze_m) {
            None => Ok(*bounds),
            Some(w) => with_width_floor(bounds, w, gripper, "grip.min_squeeze_m"),
        }
    }
}

/// The width at which `gripper` presses each membrane `min_squeeze_m` into a tool of grasp
/// radius `radius_m`, the floor of a width range; `None` for no floor (`min_squeeze_m` 0) or
/// a gripper whose apex gap does not change with the width.
pub fn squeeze_floor_width_m(
    radius_m: f64,
    gripper: &membrane_scene::GripperModel,
    min_squeeze_m: f64,
) -> Option<f64> {
    if min_squeeze_m <= 0.0 {
        return None;
    }
    width_for_squeeze_m(radius_m, gripper, min_squeeze_m)
}

/// `bounds` with its width range cut at `floor_width_m` on the side that squeezes less (a
/// lower bound where a wider command closes the gap); a floor beyond the range pins the width
/// at the bound that squeezes most. `field` names the setting in errors.
fn with_width_floor(
    bounds: &ActionBounds,
    floor_width_m: f64,
    gripper: &membrane_scene::GripperModel,
    field: &str,
) -> Result<ActionBounds> {
    let (mut lo, mut hi) = (bounds.low(), bounds.high());
    let w = floor_width_m.clamp(lo.grasp_width_m, hi.grasp_width_m);
    if gripper.apex_gap_per_width < 0.0 {
        // Wider closes the gap: the floor is a lower bound.
        lo.grasp_width_m = w;
    } else {
        hi.grasp_width_m = w;
    }
    ActionBounds::new(lo, hi).map_err(|e| Error::InvalidParameter {
        field: field.into(),
        reason: e.to_string(),
    })
}

impl PivotingCollectConfig {
    /// The random actions' bounds for `tool` held by `gripper`: `bounds` with the width range
    /// cut to the widths that grip it ([`gripping_bounds`]). A tool that no width in the
    /// bounds presses `min_squeeze_m` into cannot be held: an error naming it.
    pub fn gripping_bounds(
        &self,
        bounds: &ActionBounds,
        tool: &membrane_scene::ToolModel,
        gripper: &membrane_scene::GripperModel,
    ) -> Result<ActionBounds> {
        gripping_bounds(bounds, tool, gripper, self.min_squeeze_m)
    }
}

/// Collection's random-action bounds for `tool` held by `gripper`: `bounds` with the width
/// range cut to the widths that press each membrane at least `min_squeeze_m` into the tool
/// ([`squeeze_floor_width_m`]; 0: `bounds` unchanged). A tool that no width in the bounds
/// presses that far cannot be held: an error naming it, its grasp radius and the squeeze at
/// the tightest width.
pub fn gripping_bounds(
    bounds: &ActionBounds,
    tool: &membrane_scene::ToolModel,
    gripper: &membrane_scene::GripperModel,
    min_squeeze_m: f64,
) -> Result<ActionBounds> {
    let Some(w) = squeeze_floor_width_m(tool.radius_m, gripper, min_squeeze_m) else {
        return Ok(*bounds);
    };
    let wider_closes = gripper.apex_gap_per_width < 0.0;
    let tightest_m = if wider_closes {
        bounds.high().grasp_width_m
    } else {
        bounds.low().grasp_width_m
    };
    let reachable = if wider_closes {
        w <= tightest_m
    } else {
        w >= tightest_m
    };
    if !reachable {
        // Also a NaN floor (a tool without a finite grasp radius).
        let squeeze_m = tool.radius_m - 0.5 * gripper.apex_gap_m(tightest_m);
        return Err(Error::InvalidParameter {
            field: format!("tool {}", tool.name),
            reason: format!(
                "cannot be held: its grasp radius is {:.1} mm, and the tightest width in the \
                 action bounds ({:.1} mm) presses each membrane {:.1} mm into it, less than \
                 the {:.1} mm of collect.min_squeeze_m",
                1e3 * tool.radius_m,
                1e3 * tightest_m,
                1e3 * squeeze_m,
                1e3 * min_squeeze_m
            ),
        });
    }
    with_width_floor(bounds, w, gripper, "collect.min_squeeze_m")
}

/// The commanded grasp width at which `gripper` presses each membrane `squeeze_m` into a tool
/// of grasp radius `radius_m` (the apexes `2 (radius - squeeze)` apart), unclamped; `None` for
/// a gripper whose apex gap does not change with the width.
pub fn width_for_squeeze_m(
    radius_m: f64,
    gripper: &membrane_scene::GripperModel,
    squeeze_m: f64,
) -> Option<f64> {
    gripper.width_for_apex_gap_m(2.0 * radius_m - 2.0 * squeeze_m)
}

/// Episode termination shared by both tasks.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Most actions of an episode (pivoting: the paper's 10).
    pub max_actions: usize,
    /// The tool counts as dropped when its imprint on the membranes is shallower than this,
    /// metres (read from the sensors, not the simulator: `Observed::imprint_depth_m`).
    pub drop_deformation_m: f64,
}

/// The drawing board and its workspace.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardConfig {
    /// Surface file name under `assets/urdf/surfaces/` (without `.urdf`).
    pub surface: String,
    /// The hand leaves the workspace when the estimated marker tip is further than this outside
    /// the board's rectangle, or further than `max_lift_m` above it, metres.
    pub workspace_margin_m: f64,
    /// Highest tip height above the board inside the workspace, metres.
    pub max_lift_m: f64,
}

/// The desired line and its goals.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineConfig {
    /// Start of the line in the board frame (x, y), metres.
    pub start_board_m: [f64; 2],
    /// Direction of the line in the board plane, from the board's x axis, radians.
    pub angle_rad: f64,
    /// Length, metres (the paper: 0.6).
    pub length_m: f64,
    /// Distance between successive goal poses along the line, metres.
    pub goal_spacing_m: f64,
    /// The last goal counts as reached when the tip is this close to the end along the line.
    pub end_tolerance_m: f64,
}

/// The goal force of a task.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceGoal {
    /// Force the wrist should measure along the surface normal (the surface pushing back), N.
    pub force_n: f64,
}

/// Drawing data collection (appendix B.1).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrawingCollectConfig {
    /// Probability of a uniformly random action (the paper: 0.15).
    pub epsilon: f64,
    /// Fraction of the samples drawing the evaluation line (the paper: 2/3); the rest draw
    /// random lines.
    pub evaluation_line_fraction: f64,
    /// The Jacobian controller aims the tip this far into the board, metres (so that the
    /// impedance builds a contact force).
    pub press_depth_m: f64,
    /// Range of random line lengths, metres.
    pub random_line_length_m: [f64; 2],
    /// Samples per work block (the unit of sharding and resuming).
    pub block_samples: usize,
    /// Default samples per train tool (the paper: 800).
    pub samples_per_tool: usize,
    /// The random actions' widths stay where each membrane is pressed at least this far into
    /// the marker, metres ([`gripping_bounds`]; 0: the whole width
    /// range, the paper's). Below it a marker pushed along the board slides and turns through
    /// the fingers, and the action stops short (docs/simulator.md).
    #[serde(default)]
    pub min_squeeze_m: f64,
}

/// How the drawing task follows a path that is not a straight line (docs/control.md,
/// "Drawing a path").
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathFollowConfig {
    /// A vertex where the path turns by more than this from one segment to the next is a
    /// corner, radians: the goals stop at it and the wrist turns in place there.
    pub corner_turn_rad: f64,
    /// The tip counts as at a corner within this distance before it along the path, metres.
    pub corner_tolerance_m: f64,
    /// The pen rises this far off the board for the turn at a corner and comes down pressed
    /// as an episode starts, metres (0: the wrist turns with the tip on the board).
    #[serde(default)]
    pub corner_lift_m: f64,
    /// Between actions the wrist yaws about the board normal through the estimated tip so
    /// that the grasp plane points from the tip at the path point this far ahead of the tip's
    /// progress, metres (0: at the next goal, so that the tip runs along the path's chords).
    pub lookahead_m: f64,
    /// A yaw smaller than this is not made, radians.
    pub min_yaw_rad: f64,
    /// Between strokes the pen rises this far above the board before it moves, metres.
    pub pen_up_lift_m: f64,
    /// After a yaw the wrist measures the board's force along the normal; below this it
    /// presses the pen down again as an episode starts, N (0: never). A wrist turned with the
    /// tip pinned on the board spends the grip's friction on the twist, and the marker slides
    /// back in the hand under the board's push (docs/control.md, "Drawing a path").
    #[serde(default)]
    pub repress_force_n: f64,
    /// Where the pen is placed from the air (a corner, a stroke's start after a pen-up), the
    /// hand turns about the grasp axis against the marker's estimated in-hand angle, so that
    /// the marker comes down perpendicular to the board (false: the hand comes down upright,
    /// the marker as tilted as the drag left it in the hand; pressed so, the tip slides back
    /// along the board, inking before the point).
    #[serde(default)]
    pub upright: bool,
    /// On a curved stroke the next goal lies one `line.goal_spacing_m` ahead of the tip's
    /// progress, not at the next multiple of it along the stroke (false: the multiples, as on
    /// lines and polygons always). On the multiples the tip ran chords of 5-15 mm to its goal
    /// and stopped 7-13 mm along them: off a chord's end a tip stops off the curve, inside
    /// when short, outside when past.
    #[serde(default)]
    pub goals_from_tip: bool,
    /// On a curved stroke the goals are closer than `line.goal_spacing_m` where a straight
    /// run of that length would sag off the curve by more than this at its middle, metres
    /// (`kappa h^2 / 8`), and each action moves the hand no further along the grasp plane
    /// than that spacing (0: the spacing everywhere, the planner free within its bounds). An
    /// action is one straight run of the tip: on a 52 mm radius 10 mm runs sag 0.24 mm, a
    /// third of a fine marker's ink.
    #[serde(default)]
    pub curve_sag_m: f64,
    /// The closest the goals on a curve come, metres (the curve's spacing never falls below
    /// it, however tight the curve).
    #[serde(default)]
    pub curve_min_spacing_m: f64,
}

impl Default for PathFollowConfig {
    fn default() -> Self {
        Self {
            corner_turn_rad: 30f64.to_radians(),
            corner_tolerance_m: 0.003,
            corner_lift_m: 0.0,
            lookahead_m: 0.0,
            min_yaw_rad: 1e-4,
            pen_up_lift_m: 0.02,
            repress_force_n: 0.0,
            upright: false,
            goals_from_tip: false,
            curve_sag_m: 0.0,
            curve_min_spacing_m: 0.0,
        }
    }
}

/// The drawing task's parameters (`assets/config/tasks/drawing.toml`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrawingConfig {
    /// The action space (appendix A).
    pub action_bounds: ActionBounds,
    /// Board and workspace.
    pub board: BoardConfig,
    /// The desired line.
    pub line: LineConfig,
    /// Following a path (a table of its own; the defaults where it is missing).
    #[serde(default)]
    pub path: PathFollowConfig,
    /// Episode start.
    pub start: StartConfig,
    /// The grip the controller may use.
    pub grip: GripConfig,
    /// Goal force.
    pub goal: ForceGoal,
    /// Cost weights.
    pub cost: CostWeights,
    /// Termination.
    pub episode: EpisodeConfig,
    /// Data collection.
    pub collect: DrawingCollectConfig,
}

/// The table of the pivoting task.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    /// Surface file name under `assets/urdf/surfaces/` (without `.urdf`).
    pub surface: String,
    /// Where on the table (surface frame x, y) the tool is brought down, metres.
    pub contact_point_m: [f64; 2],
}

/// Feeding the tool into the hand.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedConfig {
    /// Range of the in-hand angle the tool is fed at, radians (the paper: +-45 deg).
    pub angle_range_rad: [f64; 2],
    /// In-hand position of the tool origin along grasp y and z, metres.
    pub position_m: [f64; 2],
}

/// The pivoting goal.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PivotGoalConfig {
    /// Range of goal angles, radians (the paper: +-150 deg).
    pub angle_range_rad: [f64; 2],
    /// Success when the angle is this close to the goal, radians (the paper: 4 deg).
    pub tolerance_rad: f64,
    /// Force the wrist should measure along the table normal, N.
    pub force_n: f64,
    /// The tool's tilt against the table before the pivoting actions, radians (the paper:
    /// 45 deg; its sign points towards the goal).
    pub tilt_rad: f64,
}

/// Pivoting data collection (appendix B.1).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PivotingCollectConfig {
    /// Random actions per sequence (the paper: 5).
    pub sequence_length: usize,
    /// Most discarded sequences in a row before a block fails.
    pub max_restarts: usize,
    /// Samples per work block (the unit of sharding and resuming).
    pub block_samples: usize,
    /// Default samples per train tool (the paper: 800).
    pub samples_per_tool: usize,
    /// The random actions' widths stay where each membrane is pressed at least this far into
    /// the tool, metres ([`PivotingCollectConfig::gripping_bounds`]; 0: the whole width range,
    /// the paper's). At a width that does not touch the tool the action stops short or the
    /// tool drops, and the sequence is discarded: the default gripper touches the wrench's
    /// 6 mm handle only above 17 mm of width, an 8 mm bar above 14 mm.
    #[serde(default)]
    pub min_squeeze_m: f64,
}

/// The pivoting task's parameters (`assets/config/tasks/pivoting.toml`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PivotingConfig {
    /// The action space (appendix A).
    pub action_bounds: ActionBounds,
    /// The table.
    pub table: TableConfig,
    /// Feeding.
    pub feed: FeedConfig,
    /// Episode start.
    pub start: StartConfig,
    /// The grip the controller may use.
    pub grip: GripConfig,
    /// The goal.
    pub goal: PivotGoalConfig,
    /// Cost weights.
    pub cost: CostWeights,
    /// Termination.
    pub episode: EpisodeConfig,
    /// Data collection.
    pub collect: PivotingCollectConfig,
}

/// The directory of the shipped task files, `assets/config/tasks/`.
pub fn tasks_config_dir() -> PathBuf {
    membrane_scene::assets_dir().join("config").join("tasks")
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::Config {
        path: path.to_owned(),
        reason: format!("cannot read: {e}"),
    })
}

fn parse<T: serde::de::DeserializeOwned>(path: &Path, text: &str) -> Result<T> {
    toml::from_str(text).map_err(|e: toml::de::Error| Error::Config {
        path: path.to_owned(),
        reason: e.to_string().trim_end().to_owned(),
    })
}

fn bad(path: &Path, key: &str, reason: impl std::fmt::Display) -> Error {
    Error::Config {
        path: path.to_owned(),
        reason: format!("key `{key}`: {reason}"),
    }
}

fn check_finite(path: &Path, key: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(bad(path, key, "must be finite"))
    }
}

fn check_positive(path: &Path, key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(path, key, format!("must be positive, got {v}")))
    }
}

fn check_non_negative(path: &Path, key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(path, key, format!("must be >= 0, got {v}")))
    }
}

fn check_range(path: &Path, key: &str, r: [f64; 2]) -> Result<()> {
    if r.iter().all(|v| v.is_finite()) && r[0] <= r[1] {
        Ok(())
    } else {
        Err(bad(
            path,
            key,
            format!("must be finite with low <= high, got {r:?}"),
        ))
    }
}

fn check_bounds(path: &Path, b: &ActionBounds) -> Result<()> {
    let lo = b.low().to_array();
    let hi = b.high().to_array();
    let names = ["grasp_width_m", "dy_m", "dz_m", "dphi_rad"];
    for i in 0..4 {
        if !(lo[i].is_finite() && hi[i].is_finite() && lo[i] <= hi[i]) {
            return Err(bad(
                path,
                &format!("action_bounds.{}", names[i]),
                format!(
                    "low {} and high {} must be finite, low <= high",
                    lo[i], hi[i]
                ),
            ));
        }
    }
    if lo[0] <= 0.0 {
        return Err(bad(
            path,
            "action_bounds.low.grasp_width_m",
            "must be positive",
        ));
    }
    Ok(())
}

fn check_common(
    path: &Path,
    start: &StartConfig,
    cost: &CostWeights,
    episode: &EpisodeConfig,
) -> Result<()> {
    if start.reference_frames == 0 {
        return Err(bad(path, "start.reference_frames", "must be at least 1"));
    }
    check_positive(path, "start.squeeze_m", start.squeeze_m)?;
    check_non_negative(path, "start.gap_m", start.gap_m)?;
    check_non_negative(path, "start.press_force_n", start.press_force_n)?;
    check_positive(path, "start.press_step_m", start.press_step_m)?;
    check_non_negative(path, "cost.pose_weight", cost.pose_weight)?;
    check_non_negative(path, "cost.wrench_weight", cost.wrench_weight)?;
    if episode.max_actions == 0 {
        return Err(bad(path, "episode.max_actions", "must be at least 1"));
    }
    check_non_negative(
        path,
        "episode.drop_deformation_m",
        episode.drop_deformation_m,
    )?;
    Ok(())
}

impl DrawingConfig {
    /// Parses and validates TOML text; `path` names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let c: Self = parse(path, text)?;
        c.validate(path)?;
        Ok(c)
    }

    /// Loads and validates a file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_toml_str(&read(path)?, path)
    }

    /// The shipped `assets/config/tasks/drawing.toml`.
    pub fn load_default() -> Result<Self> {
        Self::load(&tasks_config_dir().join("drawing.toml"))
    }

    fn validate(&self, path: &Path) -> Result<()> {
        check_bounds(path, &self.action_bounds)?;
        check_common(path, &self.start, &self.cost, &self.episode)?;
        check_non_negative(path, "grip.min_squeeze_m", self.grip.min_squeeze_m)?;
        check_non_negative(
            path,
            "board.workspace_margin_m",
            self.board.workspace_margin_m,
        )?;
        check_positive(path, "board.max_lift_m", self.board.max_lift_m)?;
        let l = &self.line;
        check_finite(path, "line.start_board_m", l.start_board_m[0])?;
        check_finite(path, "line.start_board_m", l.start_board_m[1])?;
        check_finite(path, "line.angle_rad", l.angle_rad)?;
        check_positive(path, "line.length_m", l.length_m)?;
        check_positive(path, "line.goal_spacing_m", l.goal_spacing_m)?;
        check_non_negative(path, "line.end_tolerance_m", l.end_tolerance_m)?;
        let f = &self.path;
        check_non_negative(path, "path.corner_turn_rad", f.corner_turn_rad)?;
        check_non_negative(path, "path.corner_tolerance_m", f.corner_tolerance_m)?;
        check_non_negative(path, "path.corner_lift_m", f.corner_lift_m)?;
        check_non_negative(path, "path.lookahead_m", f.lookahead_m)?;
        check_non_negative(path, "path.min_yaw_rad", f.min_yaw_rad)?;
        check_positive(path, "path.pen_up_lift_m", f.pen_up_lift_m)?;
        check_non_negative(path, "path.repress_force_n", f.repress_force_n)?;
        check_non_negative(path, "path.curve_sag_m", f.curve_sag_m)?;
        check_non_negative(path, "path.curve_min_spacing_m", f.curve_min_spacing_m)?;
        check_non_negative(path, "goal.force_n", self.goal.force_n)?;
        let c = &self.collect;
        if !(0.0..=1.0).contains(&c.epsilon) {
            return Err(bad(path, "collect.epsilon", "must lie in [0, 1]"));
        }
        if !(0.0..=1.0).contains(&c.evaluation_line_fraction) {
            return Err(bad(
                path,
                "collect.evaluation_line_fraction",
                "must lie in [0, 1]",
            ));
        }
        check_non_negative(path, "collect.press_depth_m", c.press_depth_m)?;
        check_non_negative(path, "collect.min_squeeze_m", c.min_squeeze_m)?;
        check_range(path, "collect.random_line_length_m", c.random_line_length_m)?;
        check_positive(
            path,
            "collect.random_line_length_m",
            c.random_line_length_m[0],
        )?;
        if c.block_samples == 0 {
            return Err(bad(path, "collect.block_samples", "must be at least 1"));
        }
        Ok(())
    }
}

impl PivotingConfig {
    /// Parses and validates TOML text; `path` names the source in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let c: Self = parse(path, text)?;
        c.validate(path)?;
        Ok(c)
    }

    /// Loads and validates a file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_toml_str(&read(path)?, path)
    }

    /// The shipped `assets/config/tasks/pivoting.toml`.
    pub fn load_default() -> Result<Self> {
        Self::load(&tasks_config_dir().join("pivoting.toml"))
    }

    fn validate(&self, path: &Path) -> Result<()> {
        check_bounds(path, &self.action_bounds)?;
        check_common(path, &self.start, &self.cost, &self.episode)?;
        check_non_negative(path, "grip.min_squeeze_m", self.grip.min_squeeze_m)?;
        check_finite(path, "table.contact_point_m", self.table.contact_point_m[0])?;
        check_finite(path, "table.contact_point_m", self.table.contact_point_m[1])?;
        check_range(path, "feed.angle_range_rad", self.feed.angle_range_rad)?;
        check_finite(path, "feed.position_m", self.feed.position_m[0])?;
        check_finite(path, "feed.position_m", self.feed.position_m[1])?;
        check_range(path, "goal.angle_range_rad", self.goal.angle_range_rad)?;
        check_positive(path, "goal.tolerance_rad", self.goal.tolerance_rad)?;
        check_non_negative(path, "goal.force_n", self.goal.force_n)?;
        check_positive(path, "goal.tilt_rad", self.goal.tilt_rad)?;
        check_non_negative(path, "collect.min_squeeze_m", self.collect.min_squeeze_m)?;
        let c = &self.collect;
        if c.sequence_length == 0 {
            return Err(bad(path, "collect.sequence_length", "must be at least 1"));
        }
        if c.block_samples == 0 {
            return Err(bad(path, "collect.block_samples", "must be at least 1"));
        }
        Ok(())
    }
}

/// A gripper action from an array `[width, dy, dz, dphi]` (helper for configs and policies).
pub fn action(a: [f64; 4]) -> GripperAction {
    GripperAction::from_array(a)
}
