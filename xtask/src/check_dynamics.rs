//! `cargo xtask check-dynamics`: how well each method's dynamics model predicts the in-hand
//! turn of the tool, against the simulator's truth, on transitions of a dataset.
//!
//! For every transition `(s_t, a_t, s_t+1)` with ground truth, each method predicts `s_t+1`
//! from the recorded `s_t` and `a_t`; its predicted in-hand angle is read off the state
//! (tool-pose models) or estimated by the observation model on the decoded predicted maps,
//! warm-started from the measured estimate at `t` (latent models: the planner's readout). The
//! predicted turn is that angle minus the measured estimate at `t`; the true turn is the
//! simulator's angle at `t+1` minus its angle at `t`. Per method and tool: R² of the predicted
//! on the true turn (1 - SS_res / SS_tot), the least-squares slope of predicted on true, the
//! median |error| and the median |true turn|. Three rows need no model: `pooled-readout` reads
//! the recorded `s_t+1`'s pooled maps as a latent model's prediction is read (what the readout
//! loses without any model or codec), `codec-readout` the same maps encoded and decoded first
//! (what the latent codec loses on top), and `perception` takes the recorded `s_t+1`'s estimate
//! (full-resolution maps): the best a model read through the observation model can do.
//!
//! Multi-step: on every chain of `--horizon` consecutive transitions of one sequence, the model
//! is rolled out from the first recorded state with the recorded actions, feeding it its own
//! predictions; at each step the predicted turn since the start is compared with the true one
//! (median |error|).
//!
//! Every transition of the files counts as held out: pass a file collected with a seed the
//! models were not trained on.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use membrane_control::controller::LatentReadout;
use membrane_control::tools::resolve_tools;
use membrane_control::{Method, Models, TaskName};
use membrane_core::math::{
    Pose3, Vector6, planar_from_pose, planar_pose, pose_from_vector6, wrap_angle,
};
use membrane_core::{DeformationMap, Wrench};
use membrane_dynamics::{DynamicsModel, LATENT_DIM, MAP_LEN, StateKind, Transitions, WRENCH_DIM};
use membrane_observation::contact::Plane;
use membrane_observation::imprint::Deformation;
use membrane_observation::model::{ObservationInput, ObservationModel};
use membrane_observation::settings::ObservationSettings;
use membrane_output::outln;
use membrane_scene::{GripperModel, ToolKind, ToolModel};
use membrane_sensors::record::McapReader;
use membrane_sensors::record::dataset::{self, DatasetReader, GroundTruthMsg, Transition};
use serde::Serialize;

use crate::train::{task_of, to_transitions};

/// Arguments of `cargo xtask check-dynamics`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// The models directory (default: the shipped `assets/models`).
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Dataset files with ground truth (`cargo xtask collect`), held out from training.
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Methods, comma separated (default: every method with a dynamics model).
    #[arg(long)]
    pub methods: Option<String>,
    /// Steps of the multi-step rollouts (collection's pivoting sequences have 5 actions).
    #[arg(long, default_value_t = 5)]
    pub horizon: usize,
    /// Tool URDFs for tools of the data that are not in the catalogue.
    #[arg(long = "tool")]
    pub tools: Vec<PathBuf>,
    /// Seed of the observation model's readout.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the report as JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// The fit of predicted on true turns over a set of transitions.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TurnFit {
    /// Transitions with a predicted turn.
    pub n: usize,
    /// Transitions whose predicted state gave no estimate.
    pub no_estimate: usize,
    /// R² of the predicted on the true turn (1 - SS_res / SS_tot).
    pub r2: f64,
    /// Least-squares slope of the predicted on the true turn.
    ///
    /// For a model that predicts the conditional mean of the turn this equals its R² (the
    /// prediction's covariance with the truth is its own variance), so it measures spread as
    /// much as bias; [`TurnFit::calibration`] is the slope a planner inverting the model needs.
    pub slope: f64,
    /// Least-squares slope of the true on the predicted turn: 1 when a predicted turn of `x`
    /// is followed on average by a true turn of `x` (the model neither under- nor
    /// over-promises), below 1 when the planner's predicted turns overshoot.
    pub calibration: f64,
    /// Median |predicted - true turn|, degrees.
    pub median_error_deg: f64,
    /// Median |true turn|, degrees.
    pub median_true_turn_deg: f64,
}

impl TurnFit {
    /// The fit of `pred` on `truth` (radians, pairs with a NaN prediction counted as no
    /// estimate).
    pub fn of(pred: &[f64], truth: &[f64]) -> Self {
        let pairs: Vec<(f64, f64)> = pred
            .iter()
            .zip(truth)
            .filter(|(p, _)| p.is_finite())
            .map(|(p, t)| (*p, *t))
            .collect();
        let n = pairs.len();
        let mean_t = pairs.iter().map(|p| p.1).sum::<f64>() / n.max(1) as f64;
        let mean_p = pairs.iter().map(|p| p.0).sum::<f64>() / n.max(1) as f64;
        let ss_tot: f64 = pairs.iter().map(|p| (p.1 - mean_t).powi(2)).sum();
        let ss_res: f64 = pairs.iter().map(|p| (p.0 - p.1).powi(2)).sum();
        let ss_pred: f64 = pairs.iter().map(|p| (p.0 - mean_p).powi(2)).sum();
        let sxy: f64 = pairs.iter().map(|p| (p.1 - mean_t) * (p.0 - mean_p)).sum();
        let (r2, slope) = if n >= 2 && ss_tot > 0.0 {
            (1.0 - ss_res / ss_tot, sxy / ss_tot)
        } else {
            (f64::NAN, f64::NAN)
        };
        let calibration = if n >= 2 && ss_pred > 0.0 {
            sxy / ss_pred
        } else {
            f64::NAN
        };
        Self {
            n,
            no_estimate: pred.len() - n,
            r2,
            slope,
            calibration,
            median_error_deg: median(pairs.iter().map(|p| (p.0 - p.1).abs())).to_degrees(),
            median_true_turn_deg: median(pairs.iter().map(|p| p.1.abs())).to_degrees(),
        }
    }
}

/// One method's (or the perception row's) figures on one task.
#[derive(Debug, Clone, Serialize)]
pub struct MethodReport {
    /// The method, or `perception` for the recorded next states.
    pub method: String,
    /// Over every tool.
    pub all: TurnFit,
    /// Per tool.
    pub tools: BTreeMap<String, TurnFit>,
    /// Median |predicted - true turn since the chain's start| after 1..=horizon steps, degrees
    /// (empty for the perception row).
    pub multi_step_median_error_deg: Vec<f64>,
    /// Chains of the multi-step rollouts.
    pub chains: usize,
    /// Why the observation model gave no estimate on predicted states (one step and
    /// rollouts), by the error's leading text.
    pub readout_failures: BTreeMap<String, usize>,
    /// How far the read in-hand angle jumps between neighbouring actions (absent for the rows
    /// without a model).
    pub smoothness: Option<Smoothness>,
}

/// Jumps of the read in-hand angle of the predicted state between an action and its
/// neighbours 1 mm (along y, along z) and 1 deg (about x) away, from the same state.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Smoothness {
    /// Pairs of neighbouring actions where both predicted states gave an estimate.
    pub pairs: usize,
    /// Pairs where exactly one of the two gave an estimate.
    pub one_failed: usize,
    /// Median |jump|, degrees.
    pub median_jump_deg: f64,
    /// 95th percentile of |jump|, degrees.
    pub p95_jump_deg: f64,
    /// Largest |jump|, degrees.
    pub max_jump_deg: f64,
    /// Share of the pairs whose jump exceeds 5 deg.
    pub share_above_5_deg: f64,
}

/// The neighbours of an action `[width, dy, dz, dphi]`: 1 mm along y and z, 1 deg about x.
const NEIGHBOURS: [[f32; 4]; 3] = [
    [0.0, 0.001, 0.0, 0.0],
    [0.0, 0.0, 0.001, 0.0],
    [0.0, 0.0, 0.0, std::f32::consts::PI / 180.0],
];

/// Rows per tool the smoothness check takes (evenly spaced).
const SMOOTHNESS_ROWS: usize = 40;

/// Up to `n` of `rows`, drawn without replacement (seeded by `seed`), in their order: every
/// step of the sequences has its share, which an even stride through 5-action sequences would
/// not give.
fn pick_rows(rows: &[usize], n: usize, seed: u64) -> Vec<usize> {
    use rand_xoshiro::rand_core::{RngCore, SeedableRng};
    let mut rng = rand_xoshiro::SplitMix64::seed_from_u64(seed);
    let mut pool = rows.to_vec();
    let n = n.min(pool.len());
    for i in 0..n {
        let j = i + (rng.next_u64() % (pool.len() - i) as u64) as usize;
        pool.swap(i, j);
    }
    pool.truncate(n);
    pool.sort_unstable();
    pool
}

fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((q * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)]
}

/// The report of one task.
#[derive(Debug, Clone, Serialize)]
pub struct TaskReport {
    /// The task.
    pub task: String,
    /// Transitions with ground truth and estimates.
    pub transitions: usize,
    /// Per method, then `perception`.
    pub methods: Vec<MethodReport>,
}

fn median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// One task's transitions with the true in-hand angle at `t` and `t+1` of each row.
struct TaskRows {
    data: Transitions,
    truth_t: Vec<f64>,
    truth_t1: Vec<f64>,
}

/// Reads the transitions that have ground truth (an in-hand pose at both states) and
/// estimates, grouped by task.
fn load(paths: &[PathBuf]) -> Result<BTreeMap<String, TaskRows>> {
    struct Acc {
        records: Vec<Transition>,
        truths: Vec<(f64, f64)>,
        tools: BTreeMap<String, Vec<[f32; 3]>>,
    }
    let mut by_task: BTreeMap<String, Acc> = BTreeMap::new();
    let mut episodes: HashMap<(usize, String, u64, u32), u32> = HashMap::new();
    for (file, path) in paths.iter().enumerate() {
        let mut truth: HashMap<u64, (f64, f64)> = HashMap::new();
        for m in McapReader::open(path).with_context(|| format!("opening {}", path.display()))? {
            let m = m.with_context(|| format!("reading {}", path.display()))?;
            if m.channel.topic != dataset::GROUND_TRUTH {
                continue;
            }
            let g: GroundTruthMsg = serde_json::from_slice(&m.data).with_context(|| {
                format!("{}: a {} message", path.display(), dataset::GROUND_TRUTH)
            })?;
            if let (Some(a), Some(b)) = (g.t.and_then(|l| l.in_hand), g.t1.and_then(|l| l.in_hand))
            {
                truth.insert(g.index, (a[2], b[2]));
            }
        }
        if truth.is_empty() {
            bail!(
                "{}: no ground truth ({}): check-dynamics needs a simulated dataset",
                path.display(),
                dataset::GROUND_TRUTH
            );
        }
        let mut reader =
            DatasetReader::open(path).with_context(|| format!("opening {}", path.display()))?;
        while let Some(t) = reader.next() {
            let mut t = t.with_context(|| format!("reading {}", path.display()))?;
            let Some(&gt) = truth.get(&t.index) else {
                continue;
            };
            if t.estimate_t
                .iter()
                .chain(&t.estimate_t1)
                .any(|v| !v.is_finite())
            {
                continue;
            }
            let tool = reader.tools().get(&t.tool).with_context(|| {
                format!(
                    "{}: transition {} before its block header",
                    path.display(),
                    t.index
                )
            })?;
            let acc = by_task.entry(task_of(&tool.kind)).or_insert_with(|| Acc {
                records: Vec::new(),
                truths: Vec::new(),
                tools: BTreeMap::new(),
            });
            acc.tools.entry(t.tool.clone()).or_insert_with(|| {
                tool.points_tool
                    .chunks_exact(3)
                    .map(|p| [p[0], p[1], p[2]])
                    .collect()
            });
            let next_id = episodes.len() as u32;
            t.episode = *episodes
                .entry((file, t.tool.clone(), t.block, t.episode))
                .or_insert(next_id);
            acc.records.push(t);
            acc.truths.push(gt);
        }
    }
    let mut out = BTreeMap::new();
    for (task, acc) in by_task {
        let (data, dropped) = to_transitions(acc.records, &acc.tools)?;
        debug_assert_eq!(dropped, 0, "rows without estimates were left out above");
        out.insert(
            task,
            TaskRows {
                data,
                truth_t: acc.truths.iter().map(|t| t.0).collect(),
                truth_t1: acc.truths.iter().map(|t| t.1).collect(),
            },
        );
    }
    Ok(out)
}

/// Reads the in-hand angle of predicted states: off the state's tool-pose block, or for latent
/// models read [`LatentReadout::Maps`] by the observation model on the decoded maps.
struct Readout<'a> {
    codec: Option<&'a membrane_latent::Codec>,
    observer: &'a ObservationModel,
    plane_world: Plane,
    seed: u64,
    ws: membrane_latent::Workspace,
    /// Why readouts failed: the error's text up to its first number or colon, with a count.
    failures: BTreeMap<String, usize>,
}

impl Readout<'_> {
    /// The in-hand pose of each state row read `way` (`None` where no estimate), warm-started
    /// from `warm` (one per row); `widths` are the rows' gripper widths.
    fn poses(
        &mut self,
        kind: StateKind,
        way: LatentReadout,
        states: &[f32],
        widths: &[f32],
        warm: &[Pose3],
    ) -> Result<Vec<Option<Pose3>>> {
        let sd = kind.state_dim();
        if kind == StateKind::ToolPose || way == LatentReadout::Head {
            let q = kind.tool_pose_at();
            return Ok(states
                .chunks_exact(sd)
                .map(|s| {
                    Some(planar_pose(
                        f64::from(s[q]),
                        f64::from(s[q + 1]),
                        f64::from(s[q + 2]),
                    ))
                })
                .collect());
        }
        let codec = self
            .codec
            .context("a latent model needs the latent codec")?;
        let latents: Vec<f32> = states
            .chunks_exact(sd)
            .flat_map(|s| s[..LATENT_DIM].iter().copied())
            .collect();
        let mut maps = vec![0.0f32; widths.len() * MAP_LEN];
        codec
            .decode_into(&latents, &mut maps, &mut self.ws)
            .context("decoding predicted latents")?;
        Ok(self.estimate(&maps, states, sd, widths, warm))
    }

    /// Estimates on pooled `maps` (rows of `2 x 20 x 25`) with each state row's wrench and
    /// grasp pose.
    fn estimate(
        &mut self,
        maps: &[f32],
        states: &[f32],
        sd: usize,
        widths: &[f32],
        warm: &[Pose3],
    ) -> Vec<Option<Pose3>> {
        let side = MAP_LEN / 2;
        let block = sd - WRENCH_DIM - 6;
        let pooled: Vec<DeformationMap> = maps
            .chunks_exact(side)
            .map(|m| DeformationMap {
                width: 25,
                height: 20,
                data_m: m.to_vec(),
            })
            .collect();
        let inputs: Vec<ObservationInput<'_>> = states
            .chunks_exact(sd)
            .enumerate()
            .map(|(k, s)| {
                let v = |r: &[f32]| Vector6::from_iterator(r.iter().map(|x| f64::from(*x)));
                let x_world_grasp = pose_from_vector6(&v(&s[sd - 6..]));
                ObservationInput {
                    deformation: Deformation::Pooled([&pooled[2 * k], &pooled[2 * k + 1]]),
                    grasp_width_m: f64::from(widths[k]),
                    wrench_ft: Wrench::from_vector6(&v(&s[block..block + WRENCH_DIM])),
                    plane_grasp: Some(self.plane_world.transformed(&x_world_grasp.inverse())),
                    warm_start: Some(warm[k]),
                    wrist: None,
                }
            })
            .collect();
        let mut out = Vec::new();
        self.observer.estimate_batch(&inputs, self.seed, &mut out);
        out.into_iter()
            .map(|e| match e {
                Ok(e) => Some(e.x_grasp_tool),
                Err(e) => {
                    let text = e.to_string();
                    let cut = text
                        .find(|c: char| c == ':' || c.is_ascii_digit())
                        .unwrap_or(text.len());
                    *self
                        .failures
                        .entry(text[..cut].trim().to_owned())
                        .or_default() += 1;
                    None
                }
            })
            .collect()
    }
}

fn theta_of(pose: &Option<Pose3>) -> f64 {
    pose.as_ref()
        .map_or(f64::NAN, |p| planar_from_pose(p).theta_rad)
}

/// The first state rows of `rows` for a model of `kind`.
fn initial_states(
    kind: StateKind,
    d: &Transitions,
    latents: Option<&[f32]>,
    rows: &[usize],
) -> Vec<f32> {
    let mut state = Vec::with_capacity(rows.len() * kind.state_dim());
    for &r in rows {
        if let (Some(l), StateKind::Latent) = (latents, kind) {
            state.extend_from_slice(&l[r * LATENT_DIM..(r + 1) * LATENT_DIM]);
        }
        // Every state carries the measured in-hand pose.
        state.extend_from_slice(&d.tool_pose_t[r * 3..r * 3 + 3]);
        state.extend_from_slice(&d.wrench_t[r * 6..r * 6 + 6]);
        state.extend_from_slice(&d.pose_t[r * 6..r * 6 + 6]);
    }
    state
}

fn actions_of(d: &Transitions, rows: &[usize]) -> Vec<f32> {
    rows.iter()
        .flat_map(|&r| d.action[r * 4..r * 4 + 4].iter().copied())
        .collect()
}

fn estimate_pose(d: &Transitions, r: usize, next: bool) -> Pose3 {
    let q = if next {
        &d.tool_pose_next
    } else {
        &d.tool_pose_t
    };
    planar_pose(
        f64::from(q[r * 3]),
        f64::from(q[r * 3 + 1]),
        f64::from(q[r * 3 + 2]),
    )
}

/// The predicted turns (`poses`' angle minus the measured estimate at `t`) and the true turns
/// of `tool_rows`.
fn one_step_turns(
    rows: &TaskRows,
    tool_rows: &[usize],
    poses: &[Option<Pose3>],
) -> (Vec<f64>, Vec<f64>) {
    let d = &rows.data;
    let pred = poses
        .iter()
        .zip(tool_rows)
        .map(|(p, &r)| wrap_angle(theta_of(p) - f64::from(d.tool_pose_t[r * 3 + 2])))
        .collect();
    let truth = tool_rows
        .iter()
        .map(|&r| wrap_angle(rows.truth_t1[r] - rows.truth_t[r]))
        .collect();
    (pred, truth)
}

/// One method's figures: one step over every row of every tool, and the rollouts.
#[allow(clippy::too_many_arguments)]
fn check_method(
    name: &str,
    way: LatentReadout,
    model: &mut dyn DynamicsModel,
    rows: &TaskRows,
    latents: Option<&[f32]>,
    readouts: &mut [Readout<'_>],
    horizon: usize,
) -> Result<MethodReport> {
    let d = &rows.data;
    let kind = model.state_kind();
    let sd = kind.state_dim();
    let mut pred_all = Vec::new();
    let mut true_all = Vec::new();
    let mut tools = BTreeMap::new();
    let mut errors_by_step = vec![Vec::new(); horizon];
    let mut chains_total = 0;
    let mut jumps: Vec<f64> = Vec::new();
    let mut one_failed = 0usize;
    for readout in readouts.iter_mut() {
        readout.failures.clear();
    }
    for (tool, readout) in readouts.iter_mut().enumerate() {
        let tool_rows: Vec<usize> = (0..d.len())
            .filter(|&r| d.tool[r] as usize == tool)
            .collect();
        if tool_rows.is_empty() {
            continue;
        }
        model.set_tool(&d.tools[tool])?;
        // One step.
        let state = initial_states(kind, d, latents, &tool_rows);
        let action = actions_of(d, &tool_rows);
        let mut next = vec![0.0f32; state.len()];
        model.predict(&state, &action, &mut next)?;
        let widths: Vec<f32> = tool_rows.iter().map(|&r| d.action[r * 4]).collect();
        let warm: Vec<Pose3> = tool_rows
            .iter()
            .map(|&r| estimate_pose(d, r, false))
            .collect();
        let poses = readout.poses(kind, way, &next, &widths, &warm)?;
        let (pred, truth) = one_step_turns(rows, &tool_rows, &poses);
        tools.insert(d.tools[tool].name.clone(), TurnFit::of(&pred, &truth));
        pred_all.extend(pred);
        true_all.extend(truth);
        // Smoothness: a few rows, each action against its neighbours.
        let picked = pick_rows(&tool_rows, SMOOTHNESS_ROWS, tool as u64);
        if !picked.is_empty() {
            let state = initial_states(kind, d, latents, &picked);
            let base = actions_of(d, &picked);
            let widths: Vec<f32> = picked.iter().map(|&r| d.action[r * 4]).collect();
            let warm: Vec<Pose3> = picked.iter().map(|&r| estimate_pose(d, r, false)).collect();
            let mut next = vec![0.0f32; state.len()];
            model.predict(&state, &base, &mut next)?;
            let at_base = readout.poses(kind, way, &next, &widths, &warm)?;
            for delta in NEIGHBOURS {
                let moved: Vec<f32> = base
                    .chunks_exact(4)
                    .flat_map(|a| (0..4).map(move |i| a[i] + delta[i]))
                    .collect();
                model.predict(&state, &moved, &mut next)?;
                let at_moved = readout.poses(kind, way, &next, &widths, &warm)?;
                for (a, b) in at_base.iter().zip(&at_moved) {
                    match (a, b) {
                        (Some(_), Some(_)) => {
                            jumps.push(wrap_angle(theta_of(b) - theta_of(a)).abs().to_degrees())
                        }
                        (None, None) => {}
                        _ => one_failed += 1,
                    }
                }
            }
        }
        // Rollouts.
        let chains = d.sequences(&tool_rows, horizon);
        if chains.is_empty() {
            continue;
        }
        chains_total += chains.len();
        let first: Vec<usize> = chains.iter().map(|c| c[0]).collect();
        let mut state = initial_states(kind, d, latents, &first);
        let mut warm: Vec<Pose3> = first.iter().map(|&r| estimate_pose(d, r, false)).collect();
        let mut next = vec![0.0f32; state.len()];
        for (h, errors) in errors_by_step.iter_mut().enumerate() {
            let step: Vec<usize> = chains.iter().map(|c| c[h]).collect();
            let action = actions_of(d, &step);
            model.predict(&state, &action, &mut next)?;
            let widths: Vec<f32> = step.iter().map(|&r| d.action[r * 4]).collect();
            let poses = readout.poses(kind, way, &next, &widths, &warm)?;
            for (k, (p, c)) in poses.iter().zip(&chains).enumerate() {
                let (r0, rh) = (c[0], c[h]);
                let pred = theta_of(p) - f64::from(d.tool_pose_t[r0 * 3 + 2]);
                let truth = rows.truth_t1[rh] - rows.truth_t[r0];
                if pred.is_finite() {
                    errors.push(wrap_angle(pred - truth).abs());
                }
                if let Some(p) = p {
                    warm[k] = *p;
                }
            }
            std::mem::swap(&mut state, &mut next);
            debug_assert_eq!(state.len(), chains.len() * sd);
        }
    }
    let mut readout_failures = BTreeMap::new();
    for readout in readouts.iter() {
        for (k, v) in &readout.failures {
            *readout_failures.entry(k.clone()).or_default() += v;
        }
    }
    let smoothness = Some(Smoothness {
        pairs: jumps.len(),
        one_failed,
        median_jump_deg: median(jumps.iter().copied()),
        p95_jump_deg: percentile(&jumps, 0.95),
        max_jump_deg: jumps.iter().copied().fold(f64::NAN, f64::max),
        share_above_5_deg: jumps.iter().filter(|&&j| j > 5.0).count() as f64
            / jumps.len().max(1) as f64,
    });
    Ok(MethodReport {
        smoothness,
        readout_failures,
        method: name.to_owned(),
        all: TurnFit::of(&pred_all, &true_all),
        tools,
        multi_step_median_error_deg: errors_by_step
            .into_iter()
            .map(|e| median(e.into_iter()).to_degrees())
            .collect(),
        chains: chains_total,
    })
}

/// The pooled-readout row: the recorded next state's pooled maps read as the planner reads a
/// predicted state (no model, no codec): what the readout itself loses. With `through_codec`,
/// the `codec-readout` row: the same maps encoded and decoded first, the best a latent model
/// read this way can do.
fn check_pooled(
    rows: &TaskRows,
    readouts: &mut [Readout<'_>],
    through_codec: bool,
) -> Result<MethodReport> {
    let d = &rows.data;
    let mut tools = BTreeMap::new();
    let (mut pred_all, mut true_all) = (Vec::new(), Vec::new());
    let mut readout_failures = BTreeMap::new();
    for (tool, readout) in readouts.iter_mut().enumerate() {
        readout.failures.clear();
        let tool_rows: Vec<usize> = (0..d.len())
            .filter(|&r| d.tool[r] as usize == tool)
            .collect();
        if tool_rows.is_empty() {
            continue;
        }
        let mut states = Vec::new();
        let mut maps = Vec::new();
        for &r in &tool_rows {
            states.extend_from_slice(&d.tool_pose_next[r * 3..r * 3 + 3]);
            states.extend_from_slice(&d.wrench_next[r * 6..r * 6 + 6]);
            states.extend_from_slice(&d.pose_next[r * 6..r * 6 + 6]);
            maps.extend_from_slice(&d.maps_next[r * MAP_LEN..(r + 1) * MAP_LEN]);
        }
        if through_codec {
            let codec = readout
                .codec
                .context("the codec-readout row needs the latent codec")?;
            let mut z = vec![0.0f32; tool_rows.len() * LATENT_DIM];
            codec
                .encode_into(&maps, &mut z, &mut readout.ws)
                .context("encoding the recorded next maps")?;
            codec
                .decode_into(&z, &mut maps, &mut readout.ws)
                .context("decoding the recorded next maps")?;
        }
        let widths: Vec<f32> = tool_rows.iter().map(|&r| d.action[r * 4]).collect();
        let warm: Vec<Pose3> = tool_rows
            .iter()
            .map(|&r| estimate_pose(d, r, false))
            .collect();
        let sd = StateKind::ToolPose.state_dim();
        let poses = readout.estimate(&maps, &states, sd, &widths, &warm);
        let (pred, truth) = one_step_turns(rows, &tool_rows, &poses);
        tools.insert(d.tools[tool].name.clone(), TurnFit::of(&pred, &truth));
        pred_all.extend(pred);
        true_all.extend(truth);
        for (k, v) in &readout.failures {
            *readout_failures.entry(k.clone()).or_default() += v;
        }
    }
    Ok(MethodReport {
        method: if through_codec {
            "codec-readout"
        } else {
            "pooled-readout"
        }
        .into(),
        all: TurnFit::of(&pred_all, &true_all),
        tools,
        multi_step_median_error_deg: Vec::new(),
        chains: 0,
        readout_failures,
        smoothness: None,
    })
}

/// The perception row: the recorded next state's estimate in place of a prediction.
fn check_perception(rows: &TaskRows) -> MethodReport {
    let d = &rows.data;
    let turn = |r: usize| {
        (
            wrap_angle(f64::from(
                d.tool_pose_next[r * 3 + 2] - d.tool_pose_t[r * 3 + 2],
            )),
            wrap_angle(rows.truth_t1[r] - rows.truth_t[r]),
        )
    };
    let mut tools = BTreeMap::new();
    for (tool, cloud) in d.tools.iter().enumerate() {
        let (p, t): (Vec<f64>, Vec<f64>) = (0..d.len())
            .filter(|&r| d.tool[r] as usize == tool)
            .map(turn)
            .unzip();
        if !p.is_empty() {
            tools.insert(cloud.name.clone(), TurnFit::of(&p, &t));
        }
    }
    let (p, t): (Vec<f64>, Vec<f64>) = (0..d.len()).map(turn).unzip();
    MethodReport {
        method: "perception".into(),
        all: TurnFit::of(&p, &t),
        tools,
        multi_step_median_error_deg: Vec::new(),
        chains: 0,
        readout_failures: BTreeMap::new(),
        smoothness: None,
    }
}

fn tool_model(name: &str, kind: ToolKind, given: &[ToolModel]) -> Result<ToolModel> {
    if let Some(t) = given.iter().find(|t| t.name == name) {
        return Ok(t.clone());
    }
    resolve_tools(name, kind)
        .with_context(|| format!("tool {name:?} of the data (pass its URDF with --tool)"))?
        .pop()
        .with_context(|| format!("no tool {name:?}"))
}

/// Checks every task of `args.data` and returns the reports.
pub fn check(args: &CheckArgs) -> Result<Vec<TaskReport>> {
    if args.horizon == 0 {
        bail!("--horizon must be at least 1");
    }
    let dir = args
        .models
        .clone()
        .unwrap_or_else(membrane_control::models::default_models_dir);
    let mut given: Vec<ToolModel> = Vec::new();
    for p in &args.tools {
        for kind in [ToolKind::Pivot, ToolKind::Marker] {
            if let Ok(mut t) = resolve_tools(&p.display().to_string(), kind) {
                given.append(&mut t);
                break;
            }
        }
    }
    let gripper = GripperModel::load_default()?;
    let settings = ObservationSettings::load_default()?;
    let mut reports = Vec::new();
    for (task, rows) in load(&args.data)? {
        let task_name: TaskName = task.parse()?;
        let methods: Vec<Method> = match &args.methods {
            Some(spec) => Method::parse_list(spec, task_name)?,
            None => vec![
                Method::BubbleDynamics,
                Method::Linear,
                Method::ObjectPose,
                Method::Fixed,
                Method::Jacobian,
            ],
        };
        let models = Models::load(&dir, task_name, &methods)?;
        let any_task = task_name.load()?;
        let plane_world = membrane_tasks::task::surface_plane(any_task.surface())?;
        let observers: Vec<ObservationModel> = rows
            .data
            .tools
            .iter()
            .map(|t| {
                let tool = tool_model(&t.name, task_name.tool_kind(), &given)?;
                Ok(ObservationModel::with_nominal_rest(
                    &tool,
                    gripper.clone(),
                    settings.config_for(&tool.name),
                )?)
            })
            .collect::<Result<_>>()?;
        let mut readouts: Vec<Readout<'_>> = observers
            .iter()
            .map(|observer| Readout {
                codec: models.codec(),
                observer,
                plane_world,
                seed: args.seed,
                ws: membrane_latent::Workspace::new(),
                failures: BTreeMap::new(),
            })
            .collect();
        let latents = match models.codec() {
            Some(codec) => {
                let mut z = vec![0.0f32; rows.data.len() * LATENT_DIM];
                codec
                    .encode_into(
                        &rows.data.maps_t,
                        &mut z,
                        &mut membrane_latent::Workspace::new(),
                    )
                    .context("encoding the recorded maps")?;
                Some(z)
            }
            None => None,
        };
        let mut reports_task = Vec::new();
        for &m in &methods {
            let Some(mut model) = models.dynamics(m)? else {
                continue;
            };
            let ways: &[(LatentReadout, &str)] = match model.state_kind() {
                StateKind::Latent => &[(LatentReadout::Head, ""), (LatentReadout::Maps, "/maps")],
                StateKind::ToolPose => &[(LatentReadout::Head, "")],
            };
            for &(way, suffix) in ways {
                reports_task.push(check_method(
                    &format!("{}{suffix}", m.name()),
                    way,
                    model.as_mut(),
                    &rows,
                    latents.as_deref(),
                    &mut readouts,
                    args.horizon,
                )?);
            }
        }
        if models.codec().is_some() {
            reports_task.push(check_pooled(&rows, &mut readouts, false)?);
            reports_task.push(check_pooled(&rows, &mut readouts, true)?);
        }
        reports_task.push(check_perception(&rows));
        reports.push(TaskReport {
            task,
            transitions: rows.data.len(),
            methods: reports_task,
        });
    }
    Ok(reports)
}

fn print(reports: &[TaskReport]) {
    for r in reports {
        outln!(
            "{}: {} transitions with ground truth",
            r.task,
            r.transitions
        );
        outln!("one step, predicted against true in-hand turn:");
        outln!(
            "{:<16} {:<18} {:>5} {:>7} {:>7} {:>7} {:>10} {:>10} {:>5}",
            "method",
            "tool",
            "n",
            "R2",
            "slope",
            "calib",
            "med err",
            "med turn",
            "none"
        );
        for m in &r.methods {
            for (tool, f) in m
                .tools
                .iter()
                .chain(std::iter::once((&"all".to_string(), &m.all)))
            {
                outln!(
                    "{:<16} {:<18} {:>5} {:>7.2} {:>7.2} {:>7.2} {:>8.1} ° {:>8.1} ° {:>5}",
                    m.method,
                    tool,
                    f.n,
                    f.r2,
                    f.slope,
                    f.calibration,
                    f.median_error_deg,
                    f.median_true_turn_deg,
                    f.no_estimate
                );
            }
        }
        outln!("rollouts, median |predicted - true turn since the start| by step:");
        for m in r
            .methods
            .iter()
            .filter(|m| !m.multi_step_median_error_deg.is_empty())
        {
            let steps: Vec<String> = m
                .multi_step_median_error_deg
                .iter()
                .map(|e| format!("{e:.1}"))
                .collect();
            outln!(
                "{:<16} {} chains: {} deg",
                m.method,
                m.chains,
                steps.join(" / ")
            );
        }
        outln!("smoothness, |jump| of the read angle between actions 1 mm / 1 deg apart:");
        for m in &r.methods {
            if let Some(sm) = &m.smoothness {
                outln!(
                    "{:<16} {} pairs: median {:.2}, p95 {:.2}, max {:.1} deg; {:.1} % above 5 deg; {} pairs with one estimate failed",
                    m.method,
                    sm.pairs,
                    sm.median_jump_deg,
                    sm.p95_jump_deg,
                    sm.max_jump_deg,
                    100.0 * sm.share_above_5_deg,
                    sm.one_failed
                );
            }
        }
        for m in r.methods.iter().filter(|m| !m.readout_failures.is_empty()) {
            let why: Vec<String> = m
                .readout_failures
                .iter()
                .map(|(k, v)| format!("{v} x {k:?}"))
                .collect();
            outln!(
                "{:<16} no estimate on predicted states: {}",
                m.method,
                why.join(", ")
            );
        }
    }
}

/// Runs `cargo xtask check-dynamics`.
pub fn run(args: &CheckArgs) -> Result<()> {
    let reports = check(args)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&reports)?);
    } else {
        print(&reports);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn the_fit_is_the_hand_computed_one() {
        // truth 1, 2, 3, 6 (mean 3, SS_tot 14); pred 1.5, 2, 2.5, 5.
        let truth = [1.0, 2.0, 3.0, 6.0].map(f64::to_radians);
        let pred = [1.5, 2.0, 2.5, 5.0, f64::NAN].map(f64::to_radians);
        let f = TurnFit::of(&pred, &truth);
        assert_eq!((f.n, f.no_estimate), (4, 1));
        // SS_res = 0.25 + 0 + 0.25 + 1 = 1.5; R2 = 1 - 1.5 / 14.
        assert!((f.r2 - (1.0 - 1.5 / 14.0)).abs() < 1e-12, "{f:?}");
        // Sxy = (-2)(-1.25) + (-1)(-0.75) + 0 + 3(2.25) = 10; slope 10 / 14.
        assert!((f.slope - 10.0 / 14.0).abs() < 1e-12, "{f:?}");
        // Spred = 1.5625 + 0.5625 + 0.0625 + 5.0625 = 7.25; calibration 10 / 7.25.
        assert!((f.calibration - 10.0 / 7.25).abs() < 1e-12, "{f:?}");
        // |errors| 0.5, 0, 0.5, 1: median 0.5; |truth| median 2.5.
        assert!(
            (f.median_error_deg - 0.5).abs() < 1e-9 && (f.median_true_turn_deg - 2.5).abs() < 1e-9
        );
    }

    #[derive(Parser)]
    struct Collect {
        #[command(flatten)]
        args: crate::collect::CollectArgs,
    }

    /// The estimates' in-hand angle and the truth's at `t` and `t+1`, read from the file
    /// without the crate's reader.
    fn by_hand(path: &std::path::Path) -> Vec<(String, [f64; 4])> {
        let mut truth = HashMap::new();
        let mut rows = Vec::new();
        for m in McapReader::open(path).unwrap() {
            let m = m.unwrap();
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            match m.channel.topic.as_str() {
                dataset::GROUND_TRUTH => {
                    let angle = |s: &str| v[s]["in_hand"][2].as_f64();
                    if let (Some(a), Some(b)) = (angle("t"), angle("t1")) {
                        truth.insert(v["index"].as_u64().unwrap(), (a, b));
                    }
                }
                dataset::TRANSITION => rows.push(v),
                _ => {}
            }
        }
        rows.iter()
            .filter_map(|v| {
                let (a, b) = *truth.get(&v["index"].as_u64().unwrap())?;
                let est = |s: &str| v[s]["estimate"][2].as_f64();
                Some((
                    v["tool"].as_str()?.to_owned(),
                    [est("t")?, est("t1")?, a, b],
                ))
            })
            .collect()
    }

    #[test]
    fn checks_a_tiny_dataset_as_a_hand_computation_does() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("piv.mcap");
        let c = Collect::parse_from(
            [
                "collect",
                "--task",
                "pivoting",
                "--tools",
                "brush,wrench",
                "--samples",
                "12",
                "--seed",
                "5",
                "--block-samples",
                "6",
                "--threads",
                "2",
                "--quiet",
                "--out",
            ]
            .into_iter()
            .map(String::from)
            .chain([out.display().to_string()]),
        );
        crate::collect::run(c.args).unwrap();
        let args = CheckArgs {
            models: None,
            data: vec![out.clone()],
            methods: Some("bubble-dynamics,object-pose,jacobian".into()),
            horizon: 1,
            tools: Vec::new(),
            seed: 0,
            json: true,
        };
        let reports = check(&args).unwrap();
        assert_eq!(reports.len(), 1);
        let r = &reports[0];
        assert_eq!(r.task, "pivoting");
        let rows = by_hand(&out);
        assert_eq!(r.transitions, rows.len());
        assert!(rows.len() >= 9, "{}", rows.len());
        let names: Vec<&str> = r.methods.iter().map(|m| m.method.as_str()).collect();
        assert_eq!(
            names,
            [
                "bubble-dynamics",
                "bubble-dynamics/maps",
                "object-pose",
                "jacobian",
                "pooled-readout",
                "codec-readout",
                "perception"
            ]
        );
        // The shipped bubble dynamics' learned readout on these fixed states: every row read,
        // and neighbouring actions (1 mm, 1 deg apart) read in-hand angles at most 5 deg apart
        // (issue 28's smoothness figure; the world's own turn moves by at most 1.6 deg for such
        // a nudge, `crates/sim/examples/action_smoothness.rs`).
        let bd = &r.methods[0];
        assert_eq!(bd.all.n, rows.len());
        let sm = bd.smoothness.as_ref().unwrap();
        assert_eq!(sm.pairs, 3 * rows.len().min(SMOOTHNESS_ROWS));
        assert!(sm.max_jump_deg <= 5.0, "{sm:?}");
        assert_eq!(sm.share_above_5_deg, 0.0);
        // The paper's readout of the same predictions goes through the decoded maps.
        assert_eq!(
            r.methods[1].all.n + r.methods[1].all.no_estimate,
            rows.len()
        );
        let perception = &r.methods[6];
        for tool in ["brush", "wrench"] {
            let (p, t): (Vec<f64>, Vec<f64>) = rows
                .iter()
                .filter(|(n, _)| n == tool)
                .map(|(_, v)| {
                    (
                        wrap_angle((v[1] as f32 - v[0] as f32) as f64),
                        wrap_angle(v[3] - v[2]),
                    )
                })
                .unzip();
            let n = p.len() as f64;
            let mt = t.iter().sum::<f64>() / n;
            let ss_tot: f64 = t.iter().map(|x| (x - mt).powi(2)).sum();
            let ss_res: f64 = p.iter().zip(&t).map(|(a, b)| (a - b).powi(2)).sum();
            let got = &perception.tools[tool];
            assert_eq!(got.n, p.len());
            assert!(
                (got.r2 - (1.0 - ss_res / ss_tot)).abs() < 1e-6,
                "{tool}: {got:?}"
            );
        }
        // Every tool-pose model reads every row; with one-step rollouts the chains are the
        // rows and the rollout's error is the one-step error.
        for m in &r.methods[2..4] {
            assert_eq!(m.all.n, rows.len());
            assert_eq!(m.chains, rows.len());
            assert!(m.all.r2.is_finite() && m.all.slope.is_finite());
            assert!(
                (m.multi_step_median_error_deg[0] - m.all.median_error_deg).abs() < 1e-9,
                "{m:?}"
            );
        }
        // The Jacobian model keeps the tool still in the world while it touches: 1 mm of
        // motion does not turn it in the hand, 1 deg of wrist turn turns it by 1 deg (or by
        // nothing when it does not touch).
        let sm = r.methods[3].smoothness.as_ref().unwrap();
        assert_eq!(sm.pairs, 3 * rows.len().min(SMOOTHNESS_ROWS));
        assert!(sm.max_jump_deg <= 1.0 + 1e-4, "{sm:?}");
        assert_eq!(sm.share_above_5_deg, 0.0);
        assert!(perception.smoothness.is_none());
        // JSON round trip of the report.
        let json = serde_json::to_value(&reports).unwrap();
        assert_eq!(json[0]["methods"][2]["method"], "object-pose");
    }
}
