//! The closed loop of one episode: start, then measure, plan, act until the task ends.
//!
//! [`run_on_rig`] runs on any rig (the simulated one, or one whose sensors a test can fail);
//! [`run_episode`] builds the simulated rig. A sensor error mid-episode commands the robot to
//! hold, finishes the episode log with what was recorded, and returns the error.
//!
//! The ground truth (for the log, the failed-action count and the score) comes through
//! [`EpisodeTruth`]: the simulator's [`Oracle`], a sim bridge's ground-truth topic, or none on
//! a live robot (then a drawing's coverage is not available: the score is NaN).

use crate::controller::{Measured, Planner, PlannerParts, StageTimes};
use crate::episode::{
    DrawingTrace, EpisodeOptions, EpisodeOutcome, PivotingTrace, Runner, StepLine,
};
use crate::methods::Method;
use crate::{Context, Error, bail};
use membrane_core::clock::Clock;
use membrane_core::math::{InHandPose, Pose3, planar_from_pose, planar_pose};
use membrane_core::{CameraInfo, DepthCamera, DepthFrame, Robot, Side, WrenchSample, WrenchSensor};
use membrane_observation::{Estimate, ObservationModel, ObservationSettings};
use membrane_scene::{GripperModel, ToolModel};
use membrane_sensors::record::schema::JsonSchema;
use membrane_sensors::record::{Recorder, RecorderOptions, topics};
use membrane_sim::Oracle;
use membrane_tasks::AnyTask;
use membrane_tasks::cost::{Goal, TaskState};
use membrane_tasks::rig::{Feeder, Observed, SensorRig};
use membrane_tasks::score::BoardMask;
use membrane_tasks::task::{EndReason, Task, estimate, normal_force_n, surface_plane, task_state};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The schema of `/controller/step`: the chosen action and the predicted state of each step.
pub const CONTROLLER_STEP_SCHEMA: JsonSchema = JsonSchema {
    name: "membrane.ControllerStep",
    text: r#"{"type":"object","properties":{"step":{"type":"integer"},"method":{"type":"string"},"action":{"type":"array","items":{"type":"number"}},"cost":{"type":"number"},"predicted_theta_rad":{"type":["number","null"]},"measured_theta_rad":{"type":"number"},"estimate_fit_residual_m":{"type":"number"},"estimate_ambiguous":{"type":"boolean"},"estimate_in_contact":{"type":"boolean"},"force_n":{"type":"number"},"force_limited":{"type":"boolean"},"peak_wrist_force_n":{"type":["number","null"]},"true_theta_rad":{"type":["number","null"]},"true_tip_board_m":{"type":["array","null"],"items":{"type":"number"}},"times":{"type":"object"}}}"#,
};

/// The schema of `/episode/info`.
pub const EPISODE_INFO_SCHEMA: JsonSchema = JsonSchema {
    name: "membrane.EpisodeInfo",
    text: r#"{"type":"object","properties":{"task":{"type":"string"},"tool":{"type":"string"},"split":{"type":"string"},"method":{"type":"string"},"seed":{"type":"integer"}}}"#,
};

/// The topic of the controller's per-step record.
pub const CONTROLLER_STEP: &str = "/controller/step";

/// What only a simulated world knows about an episode: the true in-hand tool pose, whether
/// the last action failed, the board's ink. Read for the log and the score, never by the
/// controller.
pub trait EpisodeTruth {
    /// The true in-hand pose of the tool now, `None` with the hand empty or unknown.
    fn in_hand(&self) -> Option<InHandPose>;
    /// Whether the last action could not be executed (the world rejected it).
    fn last_action_failed(&self) -> bool;
    /// The ink on the board now, `None` where there is no ink to read.
    fn ink(&self) -> crate::Result<Option<BoardMask>>;
}

impl EpisodeTruth for Oracle {
    fn in_hand(&self) -> Option<InHandPose> {
        self.ground_truth().ok().and_then(|g| g.in_hand)
    }

    fn last_action_failed(&self) -> bool {
        self.world().is_ok_and(|w| w.last_action().failed)
    }

    fn ink(&self) -> crate::Result<Option<BoardMask>> {
        match self.ink_mask()? {
            Some(ink) => Ok(Some(BoardMask::from_parts(
                ink.width_px,
                ink.height_px,
                ink.resolution_m,
                ink.data,
            )?)),
            None => Ok(None),
        }
    }
}

/// The last frame and wrench sample the rig read, kept for the episode log.
#[derive(Debug, Default)]
pub struct Tap {
    infos: [Option<CameraInfo>; 2],
    infos_written: bool,
    frames: [Option<DepthFrame>; 2],
    wrench: Option<WrenchSample>,
}

/// A camera that keeps a copy of each frame it delivers in a shared [`Tap`].
pub struct TapCamera<C> {
    inner: C,
    side: Side,
    tap: Arc<Mutex<Tap>>,
}

impl<C: DepthCamera> TapCamera<C> {
    /// Wraps `inner`, the camera of `side`.
    pub fn new(inner: C, side: Side, tap: Arc<Mutex<Tap>>) -> Self {
        if let Ok(mut t) = tap.lock() {
            t.infos[side.index()] = Some(inner.camera_info().clone());
        }
        Self { inner, side, tap }
    }
}

impl<C: DepthCamera> DepthCamera for TapCamera<C> {
    fn camera_info(&self) -> &CameraInfo {
        self.inner.camera_info()
    }

    fn capture(&mut self) -> membrane_core::Result<DepthFrame> {
        let f = self.inner.capture()?;
        if let Ok(mut t) = self.tap.lock() {
            t.frames[self.side.index()] = Some(f.clone());
        }
        Ok(f)
    }
}

/// A wrench sensor that keeps a copy of each sample in a shared [`Tap`].
pub struct TapWrench<W> {
    inner: W,
    tap: Arc<Mutex<Tap>>,
}

impl<W: WrenchSensor> TapWrench<W> {
    /// Wraps `inner`.
    pub fn new(inner: W, tap: Arc<Mutex<Tap>>) -> Self {
        Self { inner, tap }
    }
}

impl<W: WrenchSensor> WrenchSensor for TapWrench<W> {
    fn frame_id(&self) -> &str {
        self.inner.frame_id()
    }

    fn read(&mut self) -> membrane_core::Result<WrenchSample> {
        let s = self.inner.read()?;
        if let Ok(mut t) = self.tap.lock() {
            t.wrench = Some(s.clone());
        }
        Ok(s)
    }

    fn bias(&mut self) -> membrane_core::Result<()> {
        self.inner.bias()
    }
}

/// The episode log.
struct Log {
    rec: Recorder,
    tap: Arc<Mutex<Tap>>,
    /// The clock of records without a sensor stamp (see [`EpisodeOptions::log_clock`]).
    clock: Option<Arc<dyn Clock>>,
}

impl Log {
    /// The stamp of a record without a sensor stamp that belongs to the state stamped
    /// `state_ns`.
    fn stamp_ns(&self, state_ns: u64) -> u64 {
        self.clock.as_ref().map_or(state_ns, |c| c.now_ns())
    }

    fn state(
        &mut self,
        observed: &Observed,
        est: Option<&Estimate>,
        oracle: Option<&dyn EpisodeTruth>,
    ) -> crate::Result<()> {
        let stamp = observed.state.stamp_ns;
        let (infos, frames, wrench) = {
            let mut t = self
                .tap
                .lock()
                .map_err(|_| Error::Invalid("episode log tap poisoned".into()))?;
            let infos = if t.infos_written {
                [None, None]
            } else {
                t.infos.clone()
            };
            t.infos_written = true;
            (infos, t.frames.clone(), t.wrench.clone())
        };
        for (side, info) in Side::BOTH.into_iter().zip(infos) {
            if let Some(info) = info {
                self.rec
                    .camera_info(&topics::bubble_camera_info(side), stamp, &info)?;
            }
        }
        for (side, f) in Side::BOTH.into_iter().zip(frames) {
            if let Some(f) = f {
                self.rec.depth_frame(&topics::bubble_depth(side), &f)?;
            }
        }
        if let Some(w) = wrench {
            self.rec.wrench(topics::WRIST_WRENCH, &w)?;
        }
        self.rec.transform(
            topics::TF,
            stamp,
            "world",
            "grasp",
            &observed.state.x_world_grasp,
        )?;
        self.rec
            .gripper_state(topics::GRIPPER_STATE, stamp, observed.state.grasp_width_m)?;
        if let Some(e) = est {
            self.rec
                .transform(topics::TF, stamp, "grasp", "tool_estimate", &e.x_grasp_tool)?;
        }
        if let Some(o) = oracle
            && let Some(q) = o.in_hand()
        {
            self.rec.transform(
                topics::GROUND_TRUTH_TOOL,
                stamp,
                "grasp",
                "tool",
                &q.to_pose(),
            )?;
        }
        Ok(())
    }
}

/// Mixed into the seed of the estimate after a wrist move between actions.
const FOLLOW_SEED: u64 = 0x464f_4c4c_4f57;

enum EpisodeState {
    Drawing(membrane_tasks::drawing::DrawingEpisode),
    Pivoting(membrane_tasks::pivoting::PivotingEpisode),
}

impl Runner {
    /// Plays one episode of `tool` with `method` on the simulated backend, calling `on_step`
    /// after every step.
    pub fn run(
        &self,
        tool: &ToolModel,
        method: Method,
        options: &EpisodeOptions,
        on_step: &mut dyn FnMut(&StepLine),
    ) -> crate::Result<EpisodeOutcome> {
        run_episode(self, tool, method, options, on_step)
    }
}

/// Plays one episode on the simulated backend (see [`Runner::run`]).
pub fn run_episode(
    runner: &Runner,
    tool: &ToolModel,
    method: Method,
    options: &EpisodeOptions,
    on_step: &mut dyn FnMut(&StepLine),
) -> crate::Result<EpisodeOutcome> {
    let task = runner.load_task()?;
    let gripper = GripperModel::load_default()?;
    let (parts, oracle) = crate::sim_rig::build_parts(task.surface(), &gripper, options.seed)?;
    let tap = Arc::new(Mutex::new(Tap::default()));
    let [left, right] = parts.cameras;
    let mut rig = SensorRig::new(
        [
            TapCamera::new(left, Side::Left, tap.clone()),
            TapCamera::new(right, Side::Right, tap.clone()),
        ],
        TapWrench::new(parts.wrench, tap.clone()),
        parts.robot,
        parts.feeder,
        task.action_bounds(),
    );
    run_on_rig(
        runner,
        &mut rig,
        Some(&oracle),
        tap,
        tool,
        method,
        options,
        on_step,
    )
}

/// Plays one episode on `rig` (its sensors wrapped in [`TapCamera`] / [`TapWrench`] sharing
/// `tap` when the episode is recorded); `oracle` gives the simulated ground truth and ink
/// (without it a drawing's coverage is NaN: unavailable).
#[allow(clippy::too_many_arguments)]
pub fn run_on_rig<C, W, R, F>(
    runner: &Runner,
    rig: &mut SensorRig<C, W, R, F>,
    oracle: Option<&dyn EpisodeTruth>,
    tap: Arc<Mutex<Tap>>,
    tool: &ToolModel,
    method: Method,
    options: &EpisodeOptions,
    on_step: &mut dyn FnMut(&StepLine),
) -> crate::Result<EpisodeOutcome>
where
    C: DepthCamera,
    W: WrenchSensor,
    R: Robot,
    F: Feeder,
{
    let t_start = Instant::now();
    if tool.kind != runner.task.tool_kind() {
        bail!(
            "tool {} is a {:?} tool; the {} task needs {:?} tools",
            tool.name,
            tool.kind,
            runner.task,
            runner.task.tool_kind()
        );
    }
    let task = runner.load_task()?;
    let gripper = GripperModel::load_default()?;
    let settings = match &runner.observation {
        Some(s) => s.clone(),
        None => ObservationSettings::load_default()?,
    };
    let observer =
        ObservationModel::with_nominal_rest(tool, gripper.clone(), settings.config_for(&tool.name))
            .with_context(|| format!("observation model of {}", tool.name))?;
    let plane = surface_plane(task.surface())?;
    let seed = options.seed;

    let mut log = match &options.record {
        Some(path) => Some(open_log(
            path,
            &gripper,
            rig,
            tap.clone(),
            options.log_clock.clone(),
            runner,
            tool,
            method,
            seed,
        )?),
        None => None,
    };

    // The start protocol of the task.
    let started = match &task {
        AnyTask::Drawing(t) => t
            .start(rig, tool, &observer, seed)
            .map(|(e, o, est)| (EpisodeState::Drawing(e), o, est)),
        AnyTask::Pivoting(t) => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0050_4956_4f54);
            let feed = t.sample_feed_angle(&mut rng);
            let goal = t.sample_goal_angle(&mut rng);
            t.start_with(rig, tool, &observer, feed, goal, None, seed)
                .map(|(e, o, est)| (EpisodeState::Pivoting(e), o, est))
        }
    };
    let (mut episode, mut observed, mut est) = match started {
        Ok(v) => v,
        Err(e) => {
            let err = Error::from(e).context(format!(
                "starting the {} episode of {}",
                runner.task, tool.name
            ));
            return Err(abort(rig, log, err));
        }
    };
    if let Some(l) = &mut log
        && let Err(e) = l.state(&observed, Some(&est), oracle)
    {
        return Err(abort(rig, log, e));
    }

    let cost = match &task {
        AnyTask::Drawing(t) => t.cost(tool, &gripper)?,
        AnyTask::Pivoting(t) => t.cost(tool, &gripper)?,
    };
    let dynamics = runner.models.dynamics(method)?;
    let planning_bounds =
        task.grip()
            .planning_bounds(&task.action_bounds(), tool.radius_m, &gripper)?;
    let mut planner = Planner::new(PlannerParts {
        method,
        dynamics,
        codec: runner.models.codec(),
        observer: &observer,
        cost,
        plane_world: plane,
        bounds: planning_bounds,
        points_tool: &tool.points_tool,
        tool_name: &tool.name,
        config: runner.config,
        seed,
    })?;

    let max_actions = options.max_actions;
    let mut steps = Vec::new();
    let mut goals: Vec<Goal> = Vec::new();
    let mut failed_actions = 0usize;
    let mut tip_board = Vec::new();
    let mut x: Option<TaskState> = Some(task_state(&observed, &est));
    let mut warm: Pose3 = est.x_grasp_tool;
    let mut end = EndReason::MaxActions;
    let mut actions = 0usize;
    let drawing_tip = match &episode {
        EpisodeState::Drawing(e) => Some(e.tip_tool),
        EpisodeState::Pivoting(_) => None,
    };
    loop {
        if let Some(m) = max_actions
            && actions >= m
        {
            break;
        }
        let xs = x.unwrap_or_else(|| task_state(&observed, &est));
        match (&task, &episode) {
            (AnyTask::Drawing(t), EpisodeState::Drawing(e)) => {
                t.goals(e, &xs, runner.config.horizon, &mut goals);
                // Along a tight curve each action is one short straight run of the tip.
                if let Err(err) = planner.set_bounds(t.step_bounds(e, &planning_bounds)) {
                    return Err(abort(
                        rig,
                        log,
                        err.context(format!("bounding step {actions}")),
                    ));
                }
            }
            (AnyTask::Pivoting(t), EpisodeState::Pivoting(e)) => {
                t.goals(e, &xs, runner.config.horizon, &mut goals)
            }
            _ => unreachable!("task and episode kinds match"),
        }
        let measured = Measured {
            pooled: [&observed.pooled[0], &observed.pooled[1]],
            wrench_ft: observed.state.wrench,
            x_world_grasp: observed.state.x_world_grasp,
            grasp_width_m: observed.state.grasp_width_m,
            estimate: &est,
        };
        let plan = match planner.plan(&measured, &goals) {
            Ok(p) => p,
            Err(e) => {
                return Err(abort(
                    rig,
                    log,
                    e.context(format!("planning step {actions}")),
                ));
            }
        };
        let t_exec = Instant::now();
        if let Some(l) = &mut log {
            let stamp = l.stamp_ns(observed.state.stamp_ns);
            let _ = l.rec.action(topics::ACTION, stamp, &plan.action);
        }
        let step_report = match rig.execute_reported(plan.action) {
            Ok((_, r)) => r,
            Err(e) => {
                return Err(abort(
                    rig,
                    log,
                    Error::from(e).context(format!("executing action {actions}")),
                ));
            }
        };
        if oracle.is_some_and(|o| o.last_action_failed()) {
            failed_actions += 1;
        }
        actions += 1;
        observed = match rig.observe() {
            Ok(o) => o,
            Err(e) => {
                return Err(abort(
                    rig,
                    log,
                    Error::from(e).context(format!("reading the sensors after action {actions}")),
                ));
            }
        };
        if runner.config.predicted_warm_start
            && let Some(theta) = plan.predicted_theta_rad.filter(|t| t.is_finite())
        {
            let q = planar_from_pose(&warm);
            warm = planar_pose(q.y_m, q.z_m, theta);
        }
        let new_est = estimate(
            &observer,
            &observed,
            &plane,
            Some(&warm),
            seed.wrapping_add(actions as u64),
        )
        .ok();
        let execute_s = t_exec.elapsed().as_secs_f64();
        if let Some(e) = &new_est {
            est = *e;
            warm = e.x_grasp_tool;
            x = Some(task_state(&observed, e));
        } else {
            x = None;
        }
        if let Some(l) = &mut log
            && let Err(e) = l.state(&observed, new_est.as_ref(), oracle)
        {
            return Err(abort(rig, log, e));
        }
        // The simulator's truth after the action (log, display, overlay; never the planner).
        let in_hand = oracle.and_then(|o| o.in_hand());
        let mut true_tip = None;
        if let (Some(q), Some(tip)) = (in_hand, drawing_tip)
            && let AnyTask::Drawing(t) = &task
        {
            let tip_world = observed.state.x_world_grasp * q.to_pose() * tip;
            let p = t
                .surface()
                .x_world_surface
                .inverse_transform_point(&tip_world);
            tip_board.push([p.x, p.y]);
            true_tip = Some([p.x, p.y, p.z]);
        }
        let force_n = normal_force_n(&observed, &gripper, &task.surface().normal_world);
        let line = StepLine {
            step: actions - 1,
            action: [
                plan.action.grasp_width_m,
                plan.action.dy_m,
                plan.action.dz_m,
                plan.action.dphi_rad,
            ],
            cost: plan.cost,
            predicted_theta_rad: plan.predicted_theta_rad,
            measured_theta_rad: planar_from_pose(&est.x_grasp_tool).theta_rad,
            estimate_fit_residual_m: est.fit_residual_m,
            estimate_ambiguous: est.ambiguous,
            estimate_in_contact: est.in_contact,
            force_n,
            force_limited: step_report.force_limited,
            peak_wrist_force_n: step_report.peak_force_n,
            true_theta_rad: in_hand.map(|q| q.theta_rad),
            true_tip_board_m: true_tip,
            times: StageTimes {
                execute_s,
                ..plan.times
            },
        };
        if let Some(l) = &mut log {
            let mut v = serde_json::to_value(&line)?;
            v["method"] = serde_json::Value::String(method.name().into());
            let stamp = l.stamp_ns(observed.state.stamp_ns);
            let _ = l
                .rec
                .json(CONTROLLER_STEP, &CONTROLLER_STEP_SCHEMA, stamp, &v);
        }
        on_step(&line);
        steps.push(line);
        let ended = match (&task, &mut episode) {
            (AnyTask::Drawing(t), EpisodeState::Drawing(e)) => {
                t.update(e, &observed, x.as_ref(), actions)
            }
            (AnyTask::Pivoting(t), EpisodeState::Pivoting(e)) => {
                t.update(e, &observed, x.as_ref(), actions)
            }
            _ => unreachable!("task and episode kinds match"),
        };
        if let Some(r) = ended {
            end = r;
            break;
        }
        // Drawing: between actions the wrist follows the path (a yaw, a corner, a pen-up move
        // to the next stroke), from a fresh estimate only.
        if let (AnyTask::Drawing(t), EpisodeState::Drawing(e), Some(_)) = (&task, &mut episode, &x)
        {
            let moved = match t.follow(
                e,
                rig,
                tool,
                &observer,
                &observed,
                &est,
                seed.wrapping_add(actions as u64) ^ FOLLOW_SEED,
            ) {
                Ok(m) => m,
                Err(err) => {
                    return Err(abort(
                        rig,
                        log,
                        Error::from(err)
                            .context(format!("following the path after action {actions}")),
                    ));
                }
            };
            if let Some((_, o, new_est)) = moved {
                observed = o;
                est = new_est;
                warm = est.x_grasp_tool;
                let xs = task_state(&observed, &est);
                if let Some(l) = &mut log
                    && let Err(err) = l.state(&observed, Some(&est), oracle)
                {
                    return Err(abort(rig, log, err));
                }
                let ended = t.update(e, &observed, Some(&xs), actions);
                x = Some(xs);
                if let Some(r) = ended {
                    end = r;
                    break;
                }
            }
        }
    }

    let (score, precision, drawing, pivoting) = match (&task, &episode) {
        (AnyTask::Drawing(_), EpisodeState::Drawing(_)) if oracle.is_none() => {
            // A live robot: no ink to read, so no coverage.
            (f64::NAN, None, None, None)
        }
        (AnyTask::Drawing(t), EpisodeState::Drawing(e)) => {
            let ink = oracle
                .map(|o| o.ink())
                .transpose()?
                .flatten()
                .context("the board's ground truth has no ink mask")?;
            let s = t.score_path(&e.path, tool, &ink)?;
            let width = tool.marker.map(|m| m.ink_width_m).unwrap_or(0.0);
            let desired = t.path_mask(&e.path, width, ink.resolution_m)?;
            (
                s.coverage,
                Some(s.precision),
                Some(DrawingTrace {
                    path: e.path.clone(),
                    desired,
                    ink,
                    tip_board_m: tip_board,
                }),
                None,
            )
        }
        (AnyTask::Pivoting(_), EpisodeState::Pivoting(e)) => {
            let true_rad = oracle.and_then(|o| o.in_hand()).map(|q| q.theta_rad);
            (
                e.score_deg(),
                None,
                None,
                Some(PivotingTrace {
                    goal_rad: e.goal_rad,
                    start_rad: e.start_rad,
                    achieved_rad: e.achieved_rad,
                    true_rad,
                }),
            )
        }
        _ => unreachable!("task and episode kinds match"),
    };
    if let Some(l) = log {
        l.rec.finish()?;
    }
    Ok(EpisodeOutcome {
        task: runner.task,
        tool: tool.name.clone(),
        method,
        seed,
        score,
        precision,
        end: end.name(),
        actions,
        failed_actions,
        steps,
        drawing,
        pivoting,
        wall_s: t_start.elapsed().as_secs_f64(),
    })
}

/// Holds the robot, finishes the log with what it has, and returns the error.
fn abort<C: DepthCamera, W: WrenchSensor, R: Robot, F: Feeder>(
    rig: &mut SensorRig<C, W, R, F>,
    log: Option<Log>,
    err: Error,
) -> Error {
    let mut err = err;
    if let Err(e) = rig.robot().hold() {
        err = err.context(format!("and holding the robot failed too: {e}"));
    }
    if let Some(l) = log
        && let Err(e) = l.rec.finish()
    {
        err = err.context(format!("and finishing the episode log failed: {e}"));
    }
    err
}

#[allow(clippy::too_many_arguments)]
fn open_log<C: DepthCamera, W: WrenchSensor, R: Robot, F: Feeder>(
    path: &Path,
    gripper: &GripperModel,
    rig: &mut SensorRig<C, W, R, F>,
    tap: Arc<Mutex<Tap>>,
    clock: Option<Arc<dyn Clock>>,
    runner: &Runner,
    tool: &ToolModel,
    method: Method,
    seed: u64,
) -> crate::Result<Log> {
    let mut rec = Recorder::create(path, RecorderOptions::default())
        .with_context(|| format!("creating the episode log {}", path.display()))?;
    // Before the first state: the clock's time, else the simulated backend's start.
    let start_ns = clock.as_ref().map_or(0, |c| c.now_ns());
    let width = rig.width_m().unwrap_or(0.02);
    for side in Side::BOTH {
        rec.transform(
            topics::TF,
            start_ns,
            "grasp",
            side.camera_frame_id(),
            &gripper.x_grasp_camera(side, width),
        )?;
    }
    let info = serde_json::json!({
        "task": runner.task.as_str(),
        "tool": tool.name,
        "split": format!("{:?}", tool.split).to_lowercase(),
        "method": method.name(),
        "seed": seed,
    });
    rec.json(topics::EPISODE_INFO, &EPISODE_INFO_SCHEMA, start_ns, &info)?;
    Ok(Log { rec, tap, clock })
}
