//! Data collection with the paper's policies (appendix B.1), one block at a time.
//!
//! A collect run is cut into *blocks* of a fixed number of samples per tool; block `b` of a
//! tool is a deterministic function of the run's seed, the tool and `b` (the caller builds a
//! fresh, seeded world for it and passes [`block_seed`]). Blocks are the unit of sharding
//! and of resuming, so any split of the blocks over processes gives the same samples.
//!
//! - Drawing: a share `evaluation_line_fraction` of each block's samples draws the evaluation
//!   line from its fixed start with an epsilon-greedy controller (probability `epsilon` a
//!   uniformly random action, otherwise [`DrawingTask::jacobian_action`]); the rest draws random
//!   lines (random start and direction) with the same controller. The random actions' widths
//!   are drawn from the widths that grip the marker
//!   ([`gripping_bounds`](crate::config::gripping_bounds) with the drawing `[collect]` floor).
//!   Episodes end as the task says (last goal, drop, leaving the board, action budget).
//! - Pivoting: the tool fed at a random angle, brought to +-45 deg against the table (random
//!   sign), then `sequence_length` uniformly random actions, their widths drawn from the
//!   widths that grip the tool
//!   ([`PivotingCollectConfig::gripping_bounds`](crate::config::PivotingCollectConfig::gripping_bounds));
//!   a sequence in which the tool drops, an execution fails or an action stops short of its
//!   command ([`STOPPED_SHORT`]) is discarded and restarted.
//! - Drawing: an action that stops short of its command ends its episode, unrecorded.
//!
//! The summary counts every discard by its reason.

use crate::drawing::{DrawingTask, uniform_action};
use crate::error::{Error, Result};
use crate::identity::AnyTask;
use crate::path::DrawingPath;
use crate::pivoting::PivotingTask;
use crate::rig::{Feeder, Label, Labeller, Observed, SensorRig};
use crate::task::{EndReason, Task, estimate, surface_plane, task_state};
use membrane_core::math::{Pose3, planar_from_pose};
use membrane_core::{DeformationMap, DepthCamera, GripperAction, Robot, Wrench, WrenchSensor};
use membrane_observation::{Estimate, ObservationModel, item_seed};
use membrane_scene::ToolModel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;

/// Which policy produced a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Policy {
    /// Drawing the evaluation line, epsilon-greedy Jacobian controller.
    EvaluationLine,
    /// Drawing a random line, epsilon-greedy Jacobian controller.
    RandomLine,
    /// Pivoting: a sequence of uniformly random actions in contact.
    RandomSequence,
}

impl Policy {
    /// A short lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::EvaluationLine => "evaluation_line",
            Self::RandomLine => "random_line",
            Self::RandomSequence => "random_sequence",
        }
    }
}

/// One recorded state `s_t` with what the models and the summary need.
#[derive(Debug, Clone, PartialEq)]
pub struct StateRecord {
    /// Pooled deformation maps, 25x20, left then right, metres.
    pub pooled: [DeformationMap; 2],
    /// Wrist wrench, F/T frame, bias removed.
    pub wrench: Wrench,
    /// Grasp pose in the world.
    pub x_world_grasp: Pose3,
    /// Gripper width, metres.
    pub grasp_width_m: f64,
    /// Host stamp of the newest reading, ns.
    pub stamp_ns: u64,
    /// The observation model's in-hand estimate `(y, z, theta)` from the full maps, if any.
    pub estimate: Option<[f64; 3]>,
    /// Whether the observation model detected environment contact.
    pub estimate_in_contact: bool,
    /// The estimate's fit residual ([`Estimate::fit_residual_m`]), if any.
    pub estimate_fit_residual_m: Option<f64>,
    /// Whether the estimate was ambiguous ([`Estimate::ambiguous`]).
    pub estimate_ambiguous: bool,
    /// Largest full-resolution deformation over both membranes, metres.
    pub max_deformation_m: f64,
    /// Ground truth (simulation only).
    pub label: Option<Label>,
}

impl StateRecord {
    /// The record of an observed state and its estimate.
    pub fn new(observed: &Observed, estimate: Option<&Estimate>, label: Option<Label>) -> Self {
        Self {
            pooled: observed.pooled.clone(),
            wrench: observed.state.wrench,
            x_world_grasp: observed.state.x_world_grasp,
            grasp_width_m: observed.state.grasp_width_m,
            stamp_ns: observed.state.stamp_ns,
            estimate: estimate.map(|e| [e.planar.y_m, e.planar.z_m, e.planar.theta_rad]),
            estimate_in_contact: estimate.is_some_and(|e| e.in_contact),
            estimate_fit_residual_m: estimate.map(|e| e.fit_residual_m),
            estimate_ambiguous: estimate.is_some_and(|e| e.ambiguous),
            max_deformation_m: observed.max_deformation_m(),
            label,
        }
    }
}

/// One transition `(s_t, z, a_t, s_t+1)` (the tool `z` is the block's).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Episode (or pivoting sequence) within the block.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// The policy.
    pub policy: Policy,
    /// The action executed (after clamping).
    pub action: GripperAction,
    /// `s_t`.
    pub t: StateRecord,
    /// `s_t+1`.
    pub t1: StateRecord,
}

/// What one block produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct BlockOutcome {
    /// The samples, in order.
    pub samples: Vec<Sample>,
    /// Episodes (or sequences) started.
    pub episodes: u32,
    /// Discarded episodes or sequences, by reason.
    pub discarded: BTreeMap<String, u32>,
    /// How the kept episodes ended, by reason.
    pub ends: BTreeMap<String, u32>,
}

impl BlockOutcome {
    fn discard(&mut self, reason: &str) {
        *self.discarded.entry(reason.to_owned()).or_default() += 1;
    }

    fn end(&mut self, reason: &str) {
        *self.ends.entry(reason.to_owned()).or_default() += 1;
    }
}

/// The seed of block `block` of `tool` in a run with seed `seed`.
pub fn block_seed(seed: u64, tool: &str, block: usize) -> u64 {
    item_seed(membrane_scene::catalogue::tool_seed(seed, tool), block)
}

/// Mixed into the seed of the estimate after a wrist move between actions.
const FOLLOW_SEED: u64 = 0x464f_4c4c_4f57;

/// The discard reason of an action that the simulated world stopped short of its command
/// (its ground truth's `converged` is false: a substep found no equilibrium).
pub const STOPPED_SHORT: &str = "stopped_short";

/// Most drawing episodes in a row that may keep no sample (a failed set-up, or a first action
/// that was stopped or failed) before a block gives up.
const MAX_EMPTY_EPISODES: u32 = 50;

/// Collects `n_samples` samples of one block; `progress` is called with the number of samples
/// kept so far whenever it grows.
#[allow(clippy::too_many_arguments)]
pub fn collect_block<C, W, R, F, L>(
    task: &AnyTask,
    rig: &mut SensorRig<C, W, R, F>,
    labeller: &mut L,
    tool: &ToolModel,
    observer: &ObservationModel,
    seed: u64,
    n_samples: usize,
    progress: &mut dyn FnMut(usize),
) -> Result<BlockOutcome>
where
    C: DepthCamera,
    W: WrenchSensor,
    R: Robot,
    F: Feeder,
    L: Labeller,
{
    match task {
        AnyTask::Drawing(t) => {
            drawing_block(t, rig, labeller, tool, observer, seed, n_samples, progress)
        }
        AnyTask::Pivoting(t) => {
            pivoting_block(t, rig, labeller, tool, observer, seed, n_samples, progress)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn drawing_block<C, W, R, F, L>(
    task: &DrawingTask,
    rig: &mut SensorRig<C, W, R, F>,
    labeller: &mut L,
    tool: &ToolModel,
    observer: &ObservationModel,
    seed: u64,
    n: usize,
    progress: &mut dyn FnMut(usize),
) -> Result<BlockOutcome>
where
    C: DepthCamera,
    W: WrenchSensor,
    R: Robot,
    F: Feeder,
    L: Labeller,
{
    let cfg = task.config().collect;
    let drop_m = task.config().episode.drop_deformation_m;
    let plane = surface_plane(task.surface())?;
    DrawingTask::tip(tool)?;
    // At loose widths a marker pushed along the board slides and turns through the fingers.
    let bounds = crate::config::gripping_bounds(
        &task.config().action_bounds,
        tool,
        observer.gripper(),
        cfg.min_squeeze_m,
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n_eval = (cfg.evaluation_line_fraction * n as f64).round() as usize;
    let mut out = BlockOutcome::default();
    let mut n_eval_done = 0usize;
    let mut failures = 0u32;
    while out.samples.len() < n {
        let policy = if n_eval_done < n_eval {
            Policy::EvaluationLine
        } else {
            Policy::RandomLine
        };
        let path = match policy {
            Policy::EvaluationLine => task.evaluation_path()?,
            _ => DrawingPath::builtin("line", &task.random_line(&mut rng))?,
        };
        let ep_seed: u64 = rng.random();
        let episode_index = out.episodes;
        out.episodes += 1;
        let (mut ep, obs, est) = match task.start_path(path, rig, tool, observer, ep_seed) {
            Ok(v) => v,
            Err(e) => {
                failures += 1;
                out.discard("setup_failed");
                if failures > MAX_EMPTY_EPISODES {
                    return Err(Error::Episode {
                        reason: format!(
                            "{} drawing episodes in a row kept no sample for tool {} (last: the \
                             set-up failed: {e})",
                            failures, tool.name
                        ),
                    });
                }
                continue;
            }
        };
        let kept_before = out.samples.len();
        let mut rec = StateRecord::new(&obs, Some(&est), labeller.label());
        let mut q: Option<Pose3> = Some(est.x_grasp_tool);
        let mut x_world_grasp = obs.state.x_world_grasp;
        let mut width = obs.state.grasp_width_m;
        for step in 0.. {
            let greedy = rng.random::<f64>() >= cfg.epsilon;
            let random = uniform_action(&bounds, &mut rng);
            let action = match (greedy, q) {
                (true, Some(q)) => task.jacobian_action(&ep, &x_world_grasp, &q, width),
                _ => random,
            };
            let executed = match rig.execute_reported(action) {
                Ok((a, r)) if !r.force_limited => a,
                // The robot stopped short at its wrist force limit: the action recorded would
                // not be the motion made. The step is not recorded and the episode ends.
                Ok(_) => {
                    out.discard("force_limited");
                    break;
                }
                Err(_) => {
                    out.discard("execution_failed");
                    break;
                }
            };
            let obs1 = match rig.observe() {
                Ok(o) => o,
                Err(_) => {
                    // The step's state cannot be read (on a live robot: a hold, a force limit,
                    // a stream down): the step is not recorded and the episode ends.
                    out.discard("execution_failed");
                    break;
                }
            };
            let est1 = estimate(
                observer,
                &obs1,
                &plane,
                q.as_ref(),
                item_seed(ep_seed, step + 1),
            )
            .ok();
            let label1 = labeller.label();
            if label1.is_some_and(|l| !l.converged) {
                // The world stopped the action short of its command (no equilibrium on the
                // way): not the motion the action says. Not recorded; the episode ends, its
                // earlier transitions stand.
                out.discard(STOPPED_SHORT);
                break;
            }
            let rec1 = StateRecord::new(&obs1, est1.as_ref(), label1);
            out.samples.push(Sample {
                episode: episode_index,
                step: step as u32,
                policy,
                action: executed,
                t: rec,
                t1: rec1.clone(),
            });
            if policy == Policy::EvaluationLine {
                n_eval_done += 1;
            }
            progress(out.samples.len());
            let x1 = est1.as_ref().map(|e| task_state(&obs1, e));
            // The drawing task's own check reads the largest pooled deformation, which the
            // cameras' noise at the footprint's rim keeps above the threshold after a drop;
            // the imprint does not (see `Observed::imprint_depth_m`).
            let end = task
                .update(&mut ep, &obs1, x1.as_ref(), step + 1)
                .or_else(|| (obs1.imprint_depth_m() < drop_m).then_some(EndReason::Dropped));
            if let Some(end) = end {
                out.end(end.name());
                break;
            }
            // Between actions the wrist follows the path (a yaw, a corner, a pen-up move): the
            // next sample starts from the state after it.
            let (obs1, est1, rec1) = match &est1 {
                Some(e) => match task.follow(
                    &mut ep,
                    rig,
                    tool,
                    observer,
                    &obs1,
                    e,
                    item_seed(ep_seed, step + 1) ^ FOLLOW_SEED,
                ) {
                    Ok(Some((_, o, e))) => {
                        let r = StateRecord::new(&o, Some(&e), labeller.label());
                        (o, Some(e), r)
                    }
                    Ok(None) => (obs1, est1, rec1),
                    Err(_) => {
                        out.end("follow_failed");
                        break;
                    }
                },
                None => (obs1, est1, rec1),
            };
            rec = rec1;
            q = est1.map(|e| e.x_grasp_tool);
            x_world_grasp = obs1.state.x_world_grasp;
            width = obs1.state.grasp_width_m;
            if out.samples.len() >= n {
                out.end("block_full");
                break;
            }
            if policy == Policy::EvaluationLine && n_eval_done >= n_eval {
                // The evaluation-line share of the block is full: random lines from here.
                out.end("share_full");
                break;
            }
        }
        if out.samples.len() > kept_before {
            failures = 0;
        } else {
            // The first action was stopped (the force limit, an equilibrium the world did not
            // find) or failed: nothing of the episode is data.
            failures += 1;
            if failures > MAX_EMPTY_EPISODES {
                return Err(Error::Episode {
                    reason: format!(
                        "{} drawing episodes in a row kept no sample for tool {} (discarded so \
                         far: {:?})",
                        failures, tool.name, out.discarded
                    ),
                });
            }
        }
    }
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn pivoting_block<C, W, R, F, L>(
    task: &PivotingTask,
    rig: &mut SensorRig<C, W, R, F>,
    labeller: &mut L,
    tool: &ToolModel,
    observer: &ObservationModel,
    seed: u64,
    n: usize,
    progress: &mut dyn FnMut(usize),
) -> Result<BlockOutcome>
where
    C: DepthCamera,
    W: WrenchSensor,
    R: Robot,
    F: Feeder,
    L: Labeller,
{
    let cfg = task.config().collect;
    let drop_m = task.config().episode.drop_deformation_m;
    let plane = surface_plane(task.surface())?;
    // At widths that do not touch the tool its actions stop short or drop it.
    let bounds = cfg.gripping_bounds(&task.config().action_bounds, tool, observer.gripper())?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = BlockOutcome::default();
    let mut restarts = 0usize;
    while out.samples.len() < n {
        let feed = task.sample_feed_angle(&mut rng);
        let goal = task.sample_goal_angle(&mut rng);
        let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let ep_seed: u64 = rng.random();
        let episode_index = out.episodes;
        out.episodes += 1;
        let give_up = |restarts: usize, why: &str| -> Result<()> {
            if restarts > cfg.max_restarts {
                return Err(Error::Episode {
                    reason: format!(
                        "{restarts} pivoting sequences in a row were discarded for tool {} (last: {why})",
                        tool.name
                    ),
                });
            }
            Ok(())
        };
        let (_ep, obs, est) =
            match task.start_with(rig, tool, observer, feed, goal, Some(sign), ep_seed) {
                Ok(v) => v,
                Err(e) => {
                    restarts += 1;
                    out.discard("setup_failed");
                    give_up(restarts, &e.to_string())?;
                    continue;
                }
            };
        let mut rec = StateRecord::new(&obs, Some(&est), labeller.label());
        let mut q = Some(est.x_grasp_tool);
        let mut pending = Vec::with_capacity(cfg.sequence_length);
        let mut failed: Option<&str> = None;
        for step in 0..cfg.sequence_length {
            let action = uniform_action(&bounds, &mut rng);
            let executed = match rig.execute_reported(action) {
                Ok((a, r)) if !r.force_limited => a,
                // Stopped short at the wrist force limit: not the motion the action says.
                Ok(_) => {
                    failed = Some("force_limited");
                    break;
                }
                Err(_) => {
                    failed = Some("execution_failed");
                    break;
                }
            };
            let obs1 = match rig.observe() {
                Ok(o) => o,
                Err(_) => {
                    failed = Some("execution_failed");
                    break;
                }
            };
            let est1 = estimate(
                observer,
                &obs1,
                &plane,
                q.as_ref(),
                item_seed(ep_seed, step + 1),
            )
            .ok();
            let label1 = labeller.label();
            if label1.is_some_and(|l| !l.converged) {
                // The world stopped the action short of its command: the recorded turn would
                // not be the action's. Not data.
                failed = Some(STOPPED_SHORT);
                break;
            }
            let rec1 = StateRecord::new(&obs1, est1.as_ref(), label1);
            pending.push(Sample {
                episode: episode_index,
                step: step as u32,
                policy: Policy::RandomSequence,
                action: executed,
                t: rec,
                t1: rec1.clone(),
            });
            if obs1.imprint_depth_m() < drop_m {
                failed = Some(EndReason::Dropped.name());
                break;
            }
            rec = rec1;
            q = est1.map(|e| e.x_grasp_tool);
        }
        if let Some(why) = failed {
            restarts += 1;
            out.discard(why);
            give_up(restarts, why)?;
            continue;
        }
        restarts = 0;
        let room = n - out.samples.len();
        out.end(if pending.len() > room {
            "block_full"
        } else {
            "sequence_done"
        });
        out.samples.extend(pending.into_iter().take(room));
        progress(out.samples.len());
    }
    Ok(out)
}

/// The in-hand angle of a pose, radians (helper for summaries).
pub fn in_hand_angle(x_grasp_tool: &Pose3) -> f64 {
    planar_from_pose(x_grasp_tool).theta_rad
}
