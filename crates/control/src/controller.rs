//! The model-predictive controller: MPPI (`membrane-mppi`) planning through a
//! [`DynamicsModel`], the observation model and the task cost, and the pseudo-random policy.
//!
//! One control step ([`Planner::plan`]): the measured state is encoded (the tactile latent of
//! both pooled maps, or the estimated in-hand pose for tool-pose models), then MPPI rolls K
//! sampled action sequences of T steps through the dynamics; each predicted state is decoded to
//! pooled maps, its tool pose estimated by the observation model (the whole batch at once, with
//! the contact projection onto the surface seen from the predicted grasp pose, warm-started
//! from the measured estimate), and costed against the step's goal; the importance-weighted
//! update gives the action to send.

use crate::methods::Method;
use crate::{Context, bail};
use membrane_core::math::{
    Point3, Pose3, Vector6, planar_from_pose, planar_pose, pose_from_vector6, pose_to_vector6,
};
use membrane_core::robot_model::next_grasp_pose;
use membrane_core::state::{POOLED_HEIGHT, POOLED_WIDTH};
use membrane_core::{ActionBounds, DeformationMap, GripperAction, Wrench};
use membrane_dynamics::{DynamicsModel, LATENT_DIM, MAP_LEN, StateKind, ToolCloud};
use membrane_mppi::{Batch, BatchBuf, BatchMut, Covariance, Mppi, MppiConfig, RunningCost};
use membrane_observation::{Deformation, Estimate, ObservationInput, ObservationModel, Plane};
use membrane_tasks::TaskName;
use membrane_tasks::cost::{Goal, PreparedGoal, TaskCost, TaskState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The controller's settings (`assets/config/controller.toml`; the paper's Table 4).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Sampled action sequences K (the paper: 100).
    pub num_samples: usize,
    /// Planning horizon T in steps (the paper: 2).
    pub horizon: usize,
    /// MPPI temperature lambda (the paper: 0.01).
    pub lambda: f64,
    /// Standard deviation of the sampling noise per action dimension, as a fraction of that
    /// dimension's range (the paper: 0.3).
    pub noise_fraction: f64,
    /// Factor on the task cost before MPPI weighs the samples (the weights are
    /// `exp(-scale (c - c_min) / lambda)`). The paper states lambda but not the cost's units;
    /// with the object-pose loss in m^2 and lambda = 0.01, sample costs differ by 1e-5 to 1e-3
    /// and every sample would weigh almost the same.
    pub cost_scale: f64,
    /// Cost of a predicted state whose tool pose cannot be estimated (no imprint), in the
    /// object-pose loss's units (m^2): far above any reachable state's cost.
    pub failed_estimate_cost: f64,
    /// Pseudo-random policy: uniform draws tried before the last one is taken.
    pub pseudo_random_tries: usize,
    /// Re-centre the nominal sequence's grasp width on the measured width before each step
    /// (the samples still explore around it). `false` is the paper's: the nominal starts at
    /// the action space's mean width and keeps whatever the updates made of it.
    pub nominal_width_measured: bool,
    /// How the latent models' predicted states give the in-hand tool pose the cost reads:
    /// their learned readout (`head`), or the observation model on the decoded maps (`maps`,
    /// the paper's). Tool-pose models read their state either way.
    #[serde(default)]
    pub latent_readout: LatentReadout,
    /// Warm-start the estimate after each action from the planner's predicted in-hand angle
    /// (the measured estimate's position, the angle the chosen action was predicted to reach)
    /// instead of the previous estimate: where the membranes cannot tell two angles apart
    /// (a flat face turned in its own plane), the registration then keeps the angle the model
    /// expects. Methods without a prediction keep the previous estimate. `false` is the
    /// paper's.
    #[serde(default)]
    pub predicted_warm_start: bool,
    /// Per-task changes to the settings above (`[tasks.drawing]`, `[tasks.pivoting]`), applied
    /// by [`ControllerConfig::for_task`].
    #[serde(default)]
    pub tasks: TaskOverrides,
}

/// Where a latent model's predicted state gets its in-hand tool pose
/// ([`ControllerConfig::latent_readout`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LatentReadout {
    /// The model's own tool-pose block, trained against the observation model's estimates of
    /// the training states (docs/learning.md, "The pose readout").
    #[default]
    Head,
    /// The observation model on the decoded predicted pooled maps, warm-started from the
    /// measured estimate (the paper's readout).
    Maps,
}

/// The per-task tables of `controller.toml`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TaskOverrides {
    /// Changes for drawing.
    pub drawing: Option<ControllerOverride>,
    /// Changes for pivoting.
    pub pivoting: Option<ControllerOverride>,
}

/// Settings of [`ControllerConfig`] one task changes; a missing key keeps the shared value.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerOverride {
    /// [`ControllerConfig::num_samples`].
    pub num_samples: Option<usize>,
    /// [`ControllerConfig::horizon`].
    pub horizon: Option<usize>,
    /// [`ControllerConfig::lambda`].
    pub lambda: Option<f64>,
    /// [`ControllerConfig::noise_fraction`].
    pub noise_fraction: Option<f64>,
    /// [`ControllerConfig::cost_scale`].
    pub cost_scale: Option<f64>,
    /// [`ControllerConfig::failed_estimate_cost`].
    pub failed_estimate_cost: Option<f64>,
    /// [`ControllerConfig::pseudo_random_tries`].
    pub pseudo_random_tries: Option<usize>,
    /// [`ControllerConfig::nominal_width_measured`].
    pub nominal_width_measured: Option<bool>,
    /// [`ControllerConfig::latent_readout`].
    pub latent_readout: Option<LatentReadout>,
    /// [`ControllerConfig::predicted_warm_start`].
    pub predicted_warm_start: Option<bool>,
}

impl ControllerConfig {
    /// The paper's settings.
    pub fn paper() -> Self {
        Self {
            num_samples: 100,
            horizon: 2,
            lambda: 0.01,
            noise_fraction: 0.3,
            cost_scale: 1.0e3,
            failed_estimate_cost: 1.0,
            pseudo_random_tries: 1000,
            nominal_width_measured: false,
            latent_readout: LatentReadout::Maps,
            predicted_warm_start: false,
            tasks: TaskOverrides::default(),
        }
    }

    /// The settings of `task`: the shared ones with that task's table applied (the result has
    /// no per-task tables left).
    pub fn for_task(&self, task: TaskName) -> Self {
        let o = match task {
            TaskName::Drawing => self.tasks.drawing,
            TaskName::Pivoting => self.tasks.pivoting,
        }
        .unwrap_or_default();
        Self {
            num_samples: o.num_samples.unwrap_or(self.num_samples),
            horizon: o.horizon.unwrap_or(self.horizon),
            lambda: o.lambda.unwrap_or(self.lambda),
            noise_fraction: o.noise_fraction.unwrap_or(self.noise_fraction),
            cost_scale: o.cost_scale.unwrap_or(self.cost_scale),
            failed_estimate_cost: o.failed_estimate_cost.unwrap_or(self.failed_estimate_cost),
            pseudo_random_tries: o.pseudo_random_tries.unwrap_or(self.pseudo_random_tries),
            nominal_width_measured: o
                .nominal_width_measured
                .unwrap_or(self.nominal_width_measured),
            latent_readout: o.latent_readout.unwrap_or(self.latent_readout),
            predicted_warm_start: o.predicted_warm_start.unwrap_or(self.predicted_warm_start),
            tasks: TaskOverrides::default(),
        }
    }

    /// Parses and checks a TOML text; errors name `origin` and the field.
    pub fn from_toml_str(text: &str, origin: &str) -> crate::Result<Self> {
        let c: Self =
            toml::from_str(text).with_context(|| format!("{origin}: invalid controller config"))?;
        c.validate()
            .with_context(|| format!("{origin}: invalid controller config"))?;
        Ok(c)
    }

    /// Reads a TOML file.
    pub fn load(path: &Path) -> crate::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The shipped `assets/config/controller.toml`.
    pub fn load_default() -> crate::Result<Self> {
        Self::load(&membrane_scene::assets_dir().join("config/controller.toml"))
    }

    /// The file `path` when given (a `--config` flag), else the shipped settings.
    pub fn load_or_default(path: Option<&Path>) -> crate::Result<Self> {
        match path {
            Some(p) => Self::load(p),
            None => Self::load_default(),
        }
    }

    /// Checks every field, and every task's settings.
    pub fn validate(&self) -> crate::Result<()> {
        self.validate_shared()?;
        for task in [TaskName::Drawing, TaskName::Pivoting] {
            self.for_task(task)
                .validate_shared()
                .with_context(|| format!("[tasks.{}]", task.as_str()))?;
        }
        Ok(())
    }

    fn validate_shared(&self) -> crate::Result<()> {
        if self.num_samples == 0 {
            bail!("num_samples must be at least 1");
        }
        if self.horizon == 0 || self.horizon > 50 {
            bail!("horizon must be within 1..=50, got {}", self.horizon);
        }
        if !(self.lambda.is_finite() && self.lambda > 0.0) {
            bail!("lambda must be positive, got {}", self.lambda);
        }
        if !(self.noise_fraction.is_finite() && self.noise_fraction > 0.0) {
            bail!(
                "noise_fraction must be positive, got {}",
                self.noise_fraction
            );
        }
        if !(self.cost_scale.is_finite() && self.cost_scale > 0.0) {
            bail!("cost_scale must be positive, got {}", self.cost_scale);
        }
        if !(self.failed_estimate_cost.is_finite() && self.failed_estimate_cost >= 0.0) {
            bail!("failed_estimate_cost must be finite and non-negative");
        }
        if self.pseudo_random_tries == 0 {
            bail!("pseudo_random_tries must be at least 1");
        }
        Ok(())
    }
}

/// Wall time per stage of one control step, seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StageTimes {
    /// Pose estimate of the measured state.
    pub measure_s: f64,
    /// Encoding the measured maps into the latent.
    pub encode_s: f64,
    /// Dynamics queries (K x T rows).
    pub dynamics_s: f64,
    /// Decoding the predicted latents into pooled maps.
    pub decode_s: f64,
    /// Pose estimation of the predicted states (imprint, ICP, contact projection), wall time.
    pub pose_estimation_s: f64,
    /// Of the pose estimation: the imprint extraction with the lazy upsampling of the pooled
    /// maps, CPU seconds summed over the threads that ran it.
    pub imprint_cpu_s: f64,
    /// Of the pose estimation: ICP, CPU seconds summed over threads.
    pub icp_cpu_s: f64,
    /// Of the pose estimation: contact detection and projection, CPU seconds summed over
    /// threads.
    pub projection_cpu_s: f64,
    /// Mean ICP iterations per predicted state's pose estimate.
    pub icp_iterations: f64,
    /// Task costs.
    pub cost_s: f64,
    /// MPPI's own work (sampling, weights, update).
    pub mppi_s: f64,
    /// Executing the action on the robot and reading the sensors.
    pub execute_s: f64,
    /// The whole control step (everything but `execute_s`).
    pub total_s: f64,
}

/// The measured state the planner starts from.
#[derive(Debug, Clone, Copy)]
pub struct Measured<'a> {
    /// Both pooled maps (25x20, left then right; NaN where no pixel was valid).
    pub pooled: [&'a DeformationMap; 2],
    /// The wrist wrench, F/T frame.
    pub wrench_ft: Wrench,
    /// The grasp pose.
    pub x_world_grasp: Pose3,
    /// The gripper width, metres.
    pub grasp_width_m: f64,
    /// The measured state's pose estimate.
    pub estimate: &'a Estimate,
}

/// The dynamics of MPPI: a [`DynamicsModel`] over f32 rows.
struct ModelDynamics {
    model: Box<dyn DynamicsModel>,
    s: Vec<f32>,
    a: Vec<f32>,
    n: Vec<f32>,
    time: Duration,
}

impl membrane_mppi::Dynamics for ModelDynamics {
    fn step(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        _t: usize,
        mut next_states: BatchMut<'_>,
    ) -> membrane_mppi::Result<()> {
        let t0 = Instant::now();
        self.s.clear();
        self.s.extend(states.as_slice().iter().map(|v| *v as f32));
        self.a.clear();
        self.a.extend(actions.as_slice().iter().map(|v| *v as f32));
        self.n.resize(self.s.len(), 0.0);
        self.model
            .predict(&self.s, &self.a, &mut self.n)
            .map_err(membrane_mppi::MppiError::model)?;
        for (o, v) in next_states.as_mut_slice().iter_mut().zip(&self.n) {
            *o = f64::from(*v);
        }
        self.time += t0.elapsed();
        Ok(())
    }
}

/// What the cost of a step needs besides the states.
struct StepCost<'a> {
    kind: StateKind,
    readout: LatentReadout,
    cost: TaskCost,
    goals: Vec<PreparedGoal>,
    codec: Option<&'a membrane_latent::Codec>,
    observer: &'a ObservationModel,
    plane_world: Plane,
    warm: Pose3,
    seed: u64,
    failed_cost: f64,
    scale: f64,
    ws: membrane_latent::Workspace,
    /// One decode workspace per rayon worker, plus one for other threads.
    ws_pool: Vec<Mutex<membrane_latent::Workspace>>,
    latents: Vec<f32>,
    maps: Vec<f32>,
    pooled: Vec<DeformationMap>,
    estimates: Vec<membrane_observation::Result<Estimate>>,
    /// In-hand angle of every row of the last step costed (NaN where no estimate).
    theta: Vec<f64>,
    decode_time: Duration,
    pose_time: Duration,
    pose_stages: membrane_observation::EstimateTimes,
    cost_time: Duration,
}

fn row_wrench(s: &[f64]) -> Wrench {
    Wrench::from_vector6(&Vector6::from_column_slice(s))
}

fn row_pose(s: &[f64]) -> Pose3 {
    pose_from_vector6(&Vector6::from_column_slice(s))
}

/// Decodes `latents` into `maps` like one [`membrane_latent::Codec::decode_into`] call, in
/// parallel: whole groups of the codec's batch (16 latents) per rayon worker, each worker with
/// its own workspace from `pool` (grown to the worker count plus one for other threads).
pub fn decode_parallel(
    codec: &membrane_latent::Codec,
    latents: &[f32],
    maps: &mut [f32],
    pool: &mut Vec<Mutex<membrane_latent::Workspace>>,
) -> Result<(), membrane_latent::LatentError> {
    let n = latents.len() / LATENT_DIM;
    let threads = rayon::current_num_threads().max(1);
    let rows = 16 * n.div_ceil(16).div_ceil(threads).max(1);
    while pool.len() < threads + 1 {
        pool.push(Mutex::new(membrane_latent::Workspace::new()));
    }
    if maps.len() != n * MAP_LEN || !latents.len().is_multiple_of(LATENT_DIM) {
        // The codec names the mismatch.
        let mut ws = pool[threads].lock().unwrap_or_else(|e| e.into_inner());
        return codec.decode_into(latents, maps, &mut ws);
    }
    let pool = &*pool;
    maps.par_chunks_mut(rows * MAP_LEN)
        .zip(latents.par_chunks(rows * LATENT_DIM))
        .try_for_each(|(out, z)| {
            let i = rayon::current_thread_index().map_or(threads, |i| i % threads);
            let mut ws = pool[i].lock().unwrap_or_else(|e| e.into_inner());
            codec.decode_into(z, out, &mut ws)
        })
}

impl StepCost<'_> {
    /// The in-hand tool poses of `states` (rows of this cost's kind) reached with `actions`:
    /// decoded and estimated for latent states, read off for tool-pose states. Writes the
    /// poses into `out` (`None` where the estimate failed).
    fn tool_poses(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        t: usize,
        out: &mut Vec<Option<Pose3>>,
    ) -> crate::Result<()> {
        let n = states.n_rows();
        out.clear();
        match (self.kind, self.readout) {
            (StateKind::ToolPose, _) | (StateKind::Latent, LatentReadout::Head) => {
                let q = self.kind.tool_pose_at();
                out.extend(
                    states
                        .rows()
                        .map(|s| Some(planar_pose(s[q], s[q + 1], s[q + 2]))),
                );
            }
            (StateKind::Latent, LatentReadout::Maps) => {
                let codec = self
                    .codec
                    .context("a latent model needs the latent codec")?;
                let t0 = Instant::now();
                self.latents.clear();
                for s in states.rows() {
                    self.latents
                        .extend(s[..LATENT_DIM].iter().map(|v| *v as f32));
                }
                self.maps.resize(n * MAP_LEN, 0.0);
                decode_parallel(codec, &self.latents, &mut self.maps, &mut self.ws_pool)
                    .context("decoding predicted latents")?;
                let side = POOLED_WIDTH * POOLED_HEIGHT;
                while self.pooled.len() < 2 * n {
                    self.pooled.push(DeformationMap {
                        width: POOLED_WIDTH,
                        height: POOLED_HEIGHT,
                        data_m: vec![0.0; side],
                    });
                }
                for (k, m) in self.maps.chunks_exact(MAP_LEN).enumerate() {
                    self.pooled[2 * k].data_m.copy_from_slice(&m[..side]);
                    self.pooled[2 * k + 1].data_m.copy_from_slice(&m[side..]);
                }
                self.decode_time += t0.elapsed();
                let t1 = Instant::now();
                let dim = states.dim();
                let pose_at = dim - 6;
                let inputs: Vec<ObservationInput<'_>> = states
                    .rows()
                    .zip(actions.rows())
                    .enumerate()
                    .map(|(k, (s, a))| {
                        let x_world_grasp = row_pose(&s[pose_at..]);
                        ObservationInput {
                            deformation: Deformation::Pooled([
                                &self.pooled[2 * k],
                                &self.pooled[2 * k + 1],
                            ]),
                            grasp_width_m: a[0],
                            wrench_ft: row_wrench(&s[pose_at - 6..pose_at]),
                            plane_grasp: Some(
                                self.plane_world.transformed(&x_world_grasp.inverse()),
                            ),
                            warm_start: Some(self.warm),
                            // Predicted states: one registration, no hypotheses to tell apart.
                            wrist: None,
                        }
                    })
                    .collect();
                self.observer.estimate_batch(
                    &inputs,
                    self.seed.wrapping_add(t as u64 * 7919),
                    &mut self.estimates,
                );
                out.extend(
                    self.estimates
                        .iter()
                        .map(|e| e.as_ref().ok().map(|e| e.x_grasp_tool)),
                );
                self.pose_time += t1.elapsed();
                self.pose_stages.add(&self.observer.take_stage_times());
            }
        }
        Ok(())
    }
}

impl RunningCost for StepCost<'_> {
    fn cost(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        t: usize,
        costs: &mut [f64],
    ) -> membrane_mppi::Result<()> {
        let mut poses = Vec::with_capacity(states.n_rows());
        self.tool_poses(states, actions, t, &mut poses)
            .map_err(|e| membrane_mppi::MppiError::model(e.to_string()))?;
        let t0 = Instant::now();
        let goal = self.goals[t.min(self.goals.len() - 1)];
        let dim = states.dim();
        let block = self.kind.block_dim();
        self.theta.clear();
        for ((s, pose), c) in states.rows().zip(&poses).zip(costs.iter_mut()) {
            match pose {
                Some(x_grasp_tool) => {
                    let state = TaskState {
                        x_grasp_tool: *x_grasp_tool,
                        wrench_ft: row_wrench(&s[block..block + 6]),
                        x_world_grasp: row_pose(&s[dim - 6..]),
                    };
                    *c = self.cost.cost(&goal, &state);
                    if !c.is_finite() {
                        *c = self.failed_cost;
                    }
                    *c *= self.scale;
                    self.theta.push(planar_from_pose(x_grasp_tool).theta_rad);
                }
                None => {
                    *c = self.failed_cost * self.scale;
                    self.theta.push(f64::NAN);
                }
            }
        }
        self.cost_time += t0.elapsed();
        Ok(())
    }
}

/// What one planning step chose.
#[derive(Debug, Clone, Copy)]
pub struct Plan {
    /// The action to send.
    pub action: GripperAction,
    /// The cost of the chosen action's predicted first state (NaN without a model).
    pub cost: f64,
    /// The in-hand angle predicted for the state the action reaches, radians.
    pub predicted_theta_rad: Option<f64>,
    /// Stage times of the step (execute time not included).
    pub times: StageTimes,
}

/// The planner of one episode.
pub struct Planner<'a> {
    inner: Inner<'a>,
    bounds: ActionBounds,
    nominal_width_measured: bool,
}

enum Inner<'a> {
    Mppi(Box<Mppi<ModelDynamics, StepCost<'a>>>),
    PseudoRandom(Box<PseudoRandom>),
}

/// Everything a planner is built from.
pub struct PlannerParts<'a> {
    /// The method.
    pub method: Method,
    /// Its dynamics (`None` for the pseudo-random policy).
    pub dynamics: Option<Box<dyn DynamicsModel>>,
    /// The latent codec (latent models).
    pub codec: Option<&'a membrane_latent::Codec>,
    /// The observation model of the grasped tool.
    pub observer: &'a ObservationModel,
    /// The task's cost for this tool.
    pub cost: TaskCost,
    /// The task surface in the world.
    pub plane_world: Plane,
    /// The task's action space.
    pub bounds: ActionBounds,
    /// The tool's model points (the tool embedding and the pseudo-random policy).
    pub points_tool: &'a [Point3],
    /// The tool's name.
    pub tool_name: &'a str,
    /// The controller settings.
    pub config: ControllerConfig,
    /// The episode's seed.
    pub seed: u64,
}

impl<'a> Planner<'a> {
    /// A planner for one episode.
    pub fn new(parts: PlannerParts<'a>) -> crate::Result<Self> {
        let lo = parts.bounds.low().to_array();
        let hi = parts.bounds.high().to_array();
        let inner = match parts.dynamics {
            None => Inner::PseudoRandom(Box::new(PseudoRandom {
                rng: ChaCha8Rng::seed_from_u64(parts.seed ^ 0x5053_5241),
                tries: parts.config.pseudo_random_tries,
                points_tool: parts.points_tool.to_vec(),
                plane_world: parts.plane_world,
            })),
            Some(mut model) => {
                let cloud = ToolCloud {
                    name: parts.tool_name.to_string(),
                    points_tool: parts
                        .points_tool
                        .iter()
                        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                        .collect(),
                };
                model
                    .set_tool(&cloud)
                    .with_context(|| format!("embedding tool {}", parts.tool_name))?;
                let kind = model.state_kind();
                let variances: Vec<f64> = (0..4)
                    .map(|i| {
                        let sd = parts.config.noise_fraction * (hi[i] - lo[i]);
                        (sd * sd).max(1e-18)
                    })
                    .collect();
                let mean: Vec<f64> = (0..4).map(|i| 0.5 * (lo[i] + hi[i])).collect();
                let horizon = parts.config.horizon;
                let config = MppiConfig {
                    num_samples: parts.config.num_samples,
                    horizon,
                    lambda: parts.config.lambda,
                    u_bounds: Some(membrane_mppi::Bounds::new(lo.to_vec(), hi.to_vec())?),
                    u_init: Some(mean.clone()),
                    initial_nominal: Some(BatchBuf::repeat_row(&mean, horizon)?),
                    seed: parts.seed,
                    ..MppiConfig::new(kind.state_dim(), Covariance::diagonal(&variances)?)
                };
                let dynamics = ModelDynamics {
                    model,
                    s: Vec::new(),
                    a: Vec::new(),
                    n: Vec::new(),
                    time: Duration::ZERO,
                };
                let cost = StepCost {
                    kind,
                    readout: parts.config.latent_readout,
                    cost: parts.cost,
                    goals: Vec::new(),
                    codec: parts.codec,
                    observer: parts.observer,
                    plane_world: parts.plane_world,
                    warm: Pose3::identity(),
                    seed: parts.seed,
                    failed_cost: parts.config.failed_estimate_cost,
                    scale: parts.config.cost_scale,
                    ws: membrane_latent::Workspace::new(),
                    ws_pool: Vec::new(),
                    latents: Vec::new(),
                    maps: Vec::new(),
                    pooled: Vec::new(),
                    estimates: Vec::new(),
                    theta: Vec::new(),
                    decode_time: Duration::ZERO,
                    pose_time: Duration::ZERO,
                    pose_stages: Default::default(),
                    cost_time: Duration::ZERO,
                };
                if kind == StateKind::Latent && parts.codec.is_none() {
                    bail!(
                        "the {} model plans in the latent and needs the latent codec",
                        parts.method
                    );
                }
                Inner::Mppi(Box::new(Mppi::new(config, dynamics, cost)?))
            }
        };
        Ok(Self {
            inner,
            bounds: parts.bounds,
            nominal_width_measured: parts.config.nominal_width_measured,
        })
    }

    /// The action space from the next step on: a task narrows it for a step (the drawing
    /// task's shorter moves along a curve, [`membrane_tasks::drawing::DrawingTask::step_bounds`]). The
    /// sampling noise keeps the spread of the bounds the planner was built with.
    pub fn set_bounds(&mut self, bounds: ActionBounds) -> crate::Result<()> {
        if bounds == self.bounds {
            return Ok(());
        }
        if let Inner::Mppi(mppi) = &mut self.inner {
            let lo = bounds.low().to_array();
            let hi = bounds.high().to_array();
            mppi.set_u_bounds(Some(membrane_mppi::Bounds::new(lo.to_vec(), hi.to_vec())?))?;
        }
        self.bounds = bounds;
        Ok(())
    }

    /// The action space of the next step.
    pub fn bounds(&self) -> &ActionBounds {
        &self.bounds
    }

    /// The state row of a measured state for a model of `kind`.
    fn initial_state(
        kind: StateKind,
        codec: Option<&membrane_latent::Codec>,
        ws: &mut membrane_latent::Workspace,
        m: &Measured<'_>,
    ) -> crate::Result<Vec<f64>> {
        let mut row = Vec::with_capacity(kind.state_dim());
        match kind {
            StateKind::Latent => {
                let codec = codec.context("a latent model needs the latent codec")?;
                let mut maps = Vec::with_capacity(MAP_LEN);
                for side in m.pooled {
                    maps.extend(
                        side.data_m
                            .iter()
                            .map(|v| if v.is_finite() { *v } else { 0.0 }),
                    );
                }
                if maps.len() != MAP_LEN {
                    bail!("pooled maps have {} values, expected {MAP_LEN}", maps.len());
                }
                let mut z = [0.0f32; LATENT_DIM];
                codec
                    .encode_into(&maps, &mut z, ws)
                    .context("encoding the measured maps")?;
                row.extend(z.iter().map(|v| f64::from(*v)));
            }
            StateKind::ToolPose => {}
        }
        // Both kinds carry the measured in-hand pose.
        let q = m.estimate.planar;
        row.extend([q.y_m, q.z_m, q.theta_rad]);
        row.extend(m.wrench_ft.to_vector6().iter());
        row.extend(pose_to_vector6(&m.x_world_grasp).iter());
        Ok(row)
    }

    /// Plans one step from the measured state towards `goals` (one per horizon step).
    pub fn plan(&mut self, m: &Measured<'_>, goals: &[Goal]) -> crate::Result<Plan> {
        let t_start = Instant::now();
        match &mut self.inner {
            Inner::PseudoRandom(p) => {
                let action = p.sample(&self.bounds, m, goals);
                let total = t_start.elapsed().as_secs_f64();
                Ok(Plan {
                    action,
                    cost: f64::NAN,
                    predicted_theta_rad: None,
                    times: StageTimes {
                        mppi_s: total,
                        total_s: total,
                        ..StageTimes::default()
                    },
                })
            }
            Inner::Mppi(mppi) => {
                let kind = mppi.running_cost().kind;
                let t_enc = Instant::now();
                let codec = mppi.running_cost().codec;
                let mut ws = std::mem::take(&mut mppi.running_cost_mut().ws);
                let x0 = Self::initial_state(kind, codec, &mut ws, m);
                mppi.running_cost_mut().ws = ws;
                let x0 = x0?;
                let encode_s = t_enc.elapsed().as_secs_f64();
                {
                    let c = mppi.running_cost_mut();
                    c.goals = goals.iter().map(|g| c.cost.prepare(g)).collect();
                    if c.goals.is_empty() {
                        bail!("the task gave no goal");
                    }
                    c.warm = m.estimate.x_grasp_tool;
                    c.seed = c.seed.wrapping_add(1);
                    c.decode_time = Duration::ZERO;
                    c.pose_time = Duration::ZERO;
                    c.cost_time = Duration::ZERO;
                    // Estimates made outside the plan (the measured state's) are not its own.
                    c.observer.take_stage_times();
                    c.pose_stages = Default::default();
                }
                mppi.dynamics_mut().time = Duration::ZERO;
                let t_cmd = Instant::now();
                let u = if self.nominal_width_measured {
                    mppi.shift_nominal();
                    let mut nominal = mppi.nominal_actions().as_slice().to_vec();
                    let width = self
                        .bounds
                        .clamp(GripperAction::new(m.grasp_width_m, 0.0, 0.0, 0.0))
                        .get()
                        .grasp_width_m;
                    for row in nominal.chunks_exact_mut(4) {
                        row[0] = width;
                    }
                    let t = nominal.len() / 4;
                    mppi.set_nominal_actions(Batch::new(&nominal, t, 4)?)?;
                    mppi.refine(&x0)?.row(0).to_vec()
                } else {
                    mppi.command(&x0)?.row(0).to_vec()
                };
                let command_s = t_cmd.elapsed().as_secs_f64();
                let action = self
                    .bounds
                    .clamp(GripperAction::new(u[0], u[1], u[2], u[3]))
                    .get();
                // The chosen action's predicted first state.
                let t_pred = Instant::now();
                let mut next = vec![0.0; x0.len()];
                let a = [
                    action.grasp_width_m,
                    action.dy_m,
                    action.dz_m,
                    action.dphi_rad,
                ];
                membrane_mppi::Dynamics::step(
                    mppi.dynamics_mut(),
                    Batch::new(&x0, 1, x0.len())?,
                    Batch::new(&a, 1, 4)?,
                    0,
                    BatchMut::new(&mut next, 1, x0.len())?,
                )?;
                let mut cost = [0.0];
                mppi.running_cost_mut().cost(
                    Batch::new(&next, 1, x0.len())?,
                    Batch::new(&a, 1, 4)?,
                    0,
                    &mut cost,
                )?;
                let predicted = mppi
                    .running_cost()
                    .theta
                    .first()
                    .copied()
                    .filter(|v| v.is_finite());
                let predict_s = t_pred.elapsed().as_secs_f64();
                let c = mppi.running_cost();
                let dynamics_s = mppi.dynamics().time.as_secs_f64();
                let decode_s = c.decode_time.as_secs_f64();
                let pose_s = c.pose_time.as_secs_f64();
                let stages = c.pose_stages;
                let cost_s = c.cost_time.as_secs_f64();
                let total = t_start.elapsed().as_secs_f64();
                Ok(Plan {
                    action,
                    cost: cost[0] / mppi.running_cost().scale,
                    predicted_theta_rad: predicted,
                    times: StageTimes {
                        encode_s,
                        dynamics_s,
                        decode_s,
                        pose_estimation_s: pose_s,
                        imprint_cpu_s: stages.imprint_s,
                        icp_cpu_s: stages.icp_s,
                        projection_cpu_s: stages.projection_s,
                        icp_iterations: stages.icp_iterations as f64 / stages.count.max(1) as f64,
                        cost_s,
                        mppi_s: (command_s + predict_s - dynamics_s - decode_s - pose_s - cost_s)
                            .max(0.0),
                        total_s: total,
                        ..StageTimes::default()
                    },
                })
            }
        }
    }
}

/// The pseudo-random policy (appendix A.5): uniform actions from the action space, kept only
/// when they move towards the goal (drawing: the marker held rigidly gets closer to the next
/// goal pose; pivoting: the tool's lowest point is pushed into the table), by rejection
/// sampling.
struct PseudoRandom {
    rng: ChaCha8Rng,
    tries: usize,
    points_tool: Vec<Point3>,
    plane_world: Plane,
}

impl PseudoRandom {
    fn sample(&mut self, bounds: &ActionBounds, m: &Measured<'_>, goals: &[Goal]) -> GripperAction {
        let lo = bounds.low().to_array();
        let hi = bounds.high().to_array();
        let x_grasp_tool = m.estimate.x_grasp_tool;
        let world_tool = |x_world_grasp: &Pose3| x_world_grasp * x_grasp_tool;
        let lowest = |x_world_tool: &Pose3| {
            self.points_tool
                .iter()
                .map(|p| self.plane_world.signed_distance(&(x_world_tool * p)))
                .fold(f64::INFINITY, f64::min)
        };
        let goal = goals.first().copied();
        let now_tool = world_tool(&m.x_world_grasp);
        let now_height = lowest(&now_tool);
        let mut last = GripperAction::new(lo[0], 0.0, 0.0, 0.0);
        for _ in 0..self.tries {
            let a = GripperAction::from_array(std::array::from_fn(|i| {
                if hi[i] > lo[i] {
                    self.rng.random_range(lo[i]..=hi[i])
                } else {
                    lo[i]
                }
            }));
            last = a;
            let next_tool = world_tool(&next_grasp_pose(&m.x_world_grasp, &a));
            let accept = match goal {
                Some(g) if g.frame == membrane_tasks::cost::PoseFrame::World => {
                    // Drawing: the tool moves towards the goal pose.
                    let d_now =
                        (now_tool.translation.vector - g.x_frame_tool.translation.vector).norm();
                    let d_next =
                        (next_tool.translation.vector - g.x_frame_tool.translation.vector).norm();
                    d_next < d_now
                }
                // Pivoting: push against the table.
                _ => lowest(&next_tool) < now_height,
            };
            if accept {
                return a;
            }
        }
        last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parallel_decode_gives_the_maps_of_one_serial_call() {
        let models = crate::Models::load(
            &crate::default_models_dir(),
            crate::TaskName::Drawing,
            &[Method::BubbleDynamics],
        )
        .unwrap();
        let codec = models.codec().unwrap();
        let mut pool = Vec::new();
        for n in [1usize, 15, 16, 17, 100, 200] {
            let latents: Vec<f32> = (0..n * LATENT_DIM)
                .map(|i| ((i * 7919 % 1000) as f32 / 500.0) - 1.0)
                .collect();
            let mut serial = vec![0.0; n * MAP_LEN];
            codec
                .decode_into(
                    &latents,
                    &mut serial,
                    &mut membrane_latent::Workspace::new(),
                )
                .unwrap();
            let mut parallel = vec![0.0; n * MAP_LEN];
            decode_parallel(codec, &latents, &mut parallel, &mut pool).unwrap();
            assert!(
                serial
                    .iter()
                    .zip(&parallel)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{n} latents"
            );
        }
        let mut short = vec![0.0; 3];
        assert!(decode_parallel(codec, &[0.0; LATENT_DIM], &mut short, &mut pool).is_err());
    }

    #[test]
    fn the_shipped_config_is_the_papers_and_bad_keys_name_the_file() {
        let shipped = ControllerConfig::load_default().unwrap();
        let paper = ControllerConfig::paper();
        assert_eq!(
            (shipped.num_samples, shipped.horizon),
            (paper.num_samples, paper.horizon)
        );
        assert_eq!(shipped.lambda, paper.lambda);
        // The one departure in the sampling (docs/control.md): less noise than the paper's.
        assert!(shipped.noise_fraction > 0.0 && shipped.noise_fraction < paper.noise_fraction);
        let text =
            std::fs::read_to_string(membrane_scene::assets_dir().join("config/controller.toml"))
                .unwrap();
        let err = ControllerConfig::from_toml_str(&format!("{text}\nhorizn = 3\n"), "my.toml")
            .unwrap_err();
        let msg = format!("{err:#}");
        assert!(msg.contains("my.toml") && msg.contains("horizn"), "{msg}");
        let bad = text.replace("lambda = 0.01", "lambda = -1.0");
        let msg = format!(
            "{:#}",
            ControllerConfig::from_toml_str(&bad, "my.toml").unwrap_err()
        );
        assert!(msg.contains("lambda"), "{msg}");
    }

    #[test]
    fn a_task_table_changes_only_that_task_and_is_checked() {
        let base = "num_samples = 100\nhorizon = 2\nlambda = 0.01\nnoise_fraction = 0.05\n\
                    cost_scale = 1e3\nfailed_estimate_cost = 1.0\npseudo_random_tries = 10\n\
                    nominal_width_measured = false\n";
        let c = ControllerConfig::from_toml_str(
            &format!("{base}[tasks.pivoting]\nnoise_fraction = 0.3\nhorizon = 3\n"),
            "my.toml",
        )
        .unwrap();
        let pivoting = c.for_task(TaskName::Pivoting);
        assert_eq!((pivoting.noise_fraction, pivoting.horizon), (0.3, 3));
        assert_eq!(pivoting.cost_scale, 1e3);
        assert_eq!(pivoting.tasks, TaskOverrides::default());
        let drawing = c.for_task(TaskName::Drawing);
        assert_eq!((drawing.noise_fraction, drawing.horizon), (0.05, 2));
        for (table, key) in [
            ("[tasks.pivoting]\nnoise_fractoin = 0.3\n", "noise_fractoin"),
            ("[tasks.drawing]\nnoise_fraction = -1.0\n", "tasks.drawing"),
            ("[tasks.stacking]\nhorizon = 3\n", "stacking"),
        ] {
            let err =
                ControllerConfig::from_toml_str(&format!("{base}{table}"), "my.toml").unwrap_err();
            let msg = format!("{err:#}");
            assert!(msg.contains("my.toml") && msg.contains(key), "{msg}");
        }
    }
}
