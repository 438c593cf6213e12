//! Training of the learned models: normalisation from the training rows, seeded
//! initialisation and shuffling, Adam (no weight decay), the weights of the lowest validation
//! loss kept, early stopping, and an optional multi-step (rollout) loss.
//!
//! The multi-step loss with `k` steps trains on chains of `k` consecutive transitions: step
//! `j > 0` starts from the model's own predicted latent (or tool pose) and wrench of step
//! `j - 1`, with the recorded grasp pose and action of that row; the loss is the mean of the
//! steps' losses. Validation is always one-step.

use std::time::Instant;

use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::codec::LatentCodec;
use crate::error::CandleContext;
use crate::learned::{LearnedDynamics, LearnedKind, LearnedParts, ModelMeta};
use crate::nn::{LinearT, Mlp};
use crate::norm::Normaliser;
use crate::object_pose::{PoseLossStats, object_pose_loss_stats, object_pose_loss_tensor};
use crate::pointnet::PointNet;
use crate::robot_model::{GraspFrame, next_grasp_pose_vector6};
use crate::{
    ACTION_DIM, EMBEDDING_DIM, Error, LATENT_DIM, MAP_LEN, POSE_DIM, Result, StateKind,
    TOOL_POSE_DIM, TrainConfig, Transitions, WRENCH_DIM,
};

/// Latents of every transition's maps at t and t+1 (`n x 15` each).
#[derive(Debug, Clone, PartialEq)]
pub struct Latents {
    /// Latent of `maps_t`.
    pub t: Vec<f32>,
    /// Latent of `maps_next`.
    pub next: Vec<f32>,
}

/// Encodes all maps of `data` with the (frozen) codec, in chunks.
pub fn encode_latents(
    codec: &dyn LatentCodec,
    data: &Transitions,
    device: &Device,
) -> Result<Latents> {
    let enc = |maps: &[f32]| -> Result<Vec<f32>> {
        let mut out = Vec::with_capacity(maps.len() / MAP_LEN * LATENT_DIM);
        for chunk in maps.chunks(512 * MAP_LEN) {
            let t = Tensor::from_slice(chunk, (chunk.len() / MAP_LEN, MAP_LEN), device)
                .ctx("maps tensor")?;
            let z = codec.encode(&t).ctx("encoding maps")?;
            out.extend(crate::nn::flat(&z)?);
        }
        Ok(out)
    };
    Ok(Latents {
        t: enc(&data.maps_t)?,
        next: enc(&data.maps_next)?,
    })
}

/// One-step validation losses (means over the validation rows).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ValLosses {
    /// The weighted training objective on the validation rows.
    pub loss: f64,
    /// MSE of the predicted vs encoded next latent (latent models).
    pub latent_mse: Option<f64>,
    /// MSE of the decoded predicted maps vs the recorded next maps, square metres.
    pub map_mse_m2: Option<f64>,
    /// Object-pose loss (eq. 1) of the predicted vs observed next tool pose (the object-pose
    /// model's state, the latent models' readout).
    pub pose_loss_m2: Option<f64>,
    /// MSE of the predicted next wrench.
    pub wrench_mse: f64,
    /// MSE of the predicted next grasp pose (position + axis-angle).
    pub grasp_pose_mse: f64,
}

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// 0-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's batches.
    pub train_loss: f64,
    /// Validation losses after the epoch.
    pub val: ValLosses,
    /// Whether these are the best validation weights so far.
    pub is_best: bool,
}

/// What a training run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// The model trained.
    pub kind: LearnedKind,
    /// Every epoch.
    pub epochs: Vec<EpochStats>,
    /// The epoch whose weights were kept.
    pub best_epoch: usize,
    /// Its validation losses.
    pub best: ValLosses,
    /// Whether early stopping ended the run.
    pub stopped_early: bool,
    /// Wall time, seconds.
    pub wall_s: f64,
}

/// What training reads.
#[derive(Clone, Copy)]
pub struct TrainInput<'a> {
    /// All transitions of the task.
    pub data: &'a Transitions,
    /// Training rows.
    pub train: &'a [usize],
    /// Validation rows.
    pub val: &'a [usize],
    /// The frozen tactile codec (latent models).
    pub codec: Option<&'a dyn LatentCodec>,
    /// The codec's latents of every row (see [`encode_latents`]; latent models).
    pub latents: Option<&'a Latents>,
    /// The frozen, pre-trained PointNet.
    pub pointnet: &'a PointNet,
}

fn rows(a: &[f32], dim: usize, idx: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(idx.len() * dim);
    for &i in idx {
        out.extend_from_slice(&a[i * dim..(i + 1) * dim]);
    }
    out
}

/// Interleaves column blocks of equal row count into one row-major array.
fn hcat(blocks: &[(&[f32], usize)], n: usize) -> Vec<f32> {
    let width: usize = blocks.iter().map(|b| b.1).sum();
    let mut out = Vec::with_capacity(n * width);
    for i in 0..n {
        for &(a, d) in blocks {
            out.extend_from_slice(&a[i * d..(i + 1) * d]);
        }
    }
    out
}

struct Tensors {
    state_n: Tensor,
    action_n: Tensor,
    block_t: Tensor,
    block_next: Tensor,
    wrench_t: Tensor,
    wrench_next: Tensor,
    /// The grasp-pose inputs at t ([`GraspFrame::features`]).
    pose_in: Tensor,
    pose_model: Tensor,
    pose_next: Tensor,
    maps_next: Option<Tensor>,
    tool: Tensor,
    tool_feats: Tensor,
    tool_stats: Tensor,
    in_mean: Tensor,
    in_std: Tensor,
    out_mean: Tensor,
    out_std: Tensor,
}

struct Prediction {
    block: Tensor,
    wrench: Tensor,
    pose: Tensor,
}

struct Setup<'a> {
    kind: LearnedKind,
    bd: usize,
    sd: usize,
    correct: bool,
    cfg: &'a TrainConfig,
    codec: Option<&'a dyn LatentCodec>,
    t: Tensors,
    /// Divisors of the state, wrench, grasp-pose and readout terms (see
    /// `LossWeights::normalise_terms`).
    scales: [f64; 4],
}

/// The no-change errors of the training rows: state term (decoded maps or object pose),
/// wrench, grasp pose against the robot action model, and the tool-pose readout (object pose;
/// latent models); 1 where a term has no spread.
fn term_scales(
    data: &Transitions,
    rows_idx: &[usize],
    kind: LearnedKind,
    pose_model: &[f32],
    normalise: bool,
) -> [f64; 4] {
    if !normalise || rows_idx.is_empty() {
        return [1.0; 4];
    }
    let mse = |a: &[f32], b: &[f32], d: usize| -> f64 {
        let mut s = 0.0;
        for &i in rows_idx {
            for j in 0..d {
                s += f64::from(a[i * d + j] - b[i * d + j]).powi(2);
            }
        }
        s / (rows_idx.len() * d) as f64
    };
    let tool_pose = || {
        let stats: Vec<PoseLossStats> = data
            .tools
            .iter()
            .map(|t| PoseLossStats::of(&t.points_tool))
            .collect();
        let q = |a: &[f32], i: usize| [a[i * 3], a[i * 3 + 1], a[i * 3 + 2]];
        rows_idx
            .iter()
            .map(|&i| {
                object_pose_loss_stats(
                    q(&data.tool_pose_t, i),
                    q(&data.tool_pose_next, i),
                    &stats[data.tool[i] as usize],
                )
            })
            .sum::<f64>()
            / rows_idx.len() as f64
    };
    let (state, readout) = match kind.state_kind() {
        StateKind::Latent => (mse(&data.maps_t, &data.maps_next, MAP_LEN), tool_pose()),
        StateKind::ToolPose => (tool_pose(), 1.0),
    };
    let wrench = mse(&data.wrench_t, &data.wrench_next, WRENCH_DIM);
    let pose = mse(pose_model, &data.pose_next, POSE_DIM);
    let floor = |v: f64| if v.is_finite() && v > 1e-20 { v } else { 1.0 };
    [floor(state), floor(wrench), floor(pose), floor(readout)]
}

impl Setup<'_> {
    fn step(
        &self,
        head: &LinearT,
        mlp: &Mlp,
        ids: &Tensor,
        state_n: &Tensor,
        block: &Tensor,
        wrench: &Tensor,
    ) -> candle_core::Result<Prediction> {
        let t = &self.t;
        let feats = t
            .tool_feats
            .index_select(&t.tool.index_select(ids, 0)?, 0)?;
        let embed = head.forward(&feats)?;
        let x = Tensor::cat(&[state_n, &embed, &t.action_n.index_select(ids, 0)?], 1)?;
        let o = mlp
            .forward(&x)?
            .broadcast_mul(&t.out_std)?
            .broadcast_add(&t.out_mean)?;
        let (bd, kind) = (self.bd, self.kind);
        let ob = o.narrow(1, 0, bd)?;
        let ow = o.narrow(1, bd, WRENCH_DIM)?;
        let (block, wrench) = if kind.residual() {
            ((block + ob)?, (wrench + ow)?)
        } else {
            (ob, ow)
        };
        let mut pose = t.pose_model.index_select(ids, 0)?;
        if self.correct {
            pose = (pose + o.narrow(1, bd + WRENCH_DIM, POSE_DIM)?)?;
        }
        Ok(Prediction {
            block,
            wrench,
            pose,
        })
    }

    /// Losses of one step's prediction against rows `ids`: (objective, state term, latent mse,
    /// wrench mse, grasp pose mse, tool-pose readout loss (latent models; 0 otherwise)).
    fn losses(&self, p: &Prediction, ids: &Tensor) -> candle_core::Result<[Tensor; 6]> {
        let t = &self.t;
        let mse = |a: &Tensor, b: &Tensor| (a - b)?.sqr()?.mean_all();
        let block_next = t.block_next.index_select(ids, 0)?;
        let stats = || t.tool_stats.index_select(&t.tool.index_select(ids, 0)?, 0);
        let (state_term, latent_mse, readout) = match self.kind.state_kind() {
            StateKind::Latent => {
                let codec = self
                    .codec
                    .ok_or_else(|| candle_core::Error::Msg("no codec".into()))?;
                let z = p.block.narrow(1, 0, LATENT_DIM)?;
                let maps = codec.decode(&z)?;
                let target = t
                    .maps_next
                    .as_ref()
                    .ok_or_else(|| candle_core::Error::Msg("no maps".into()))?
                    .index_select(ids, 0)?;
                let readout = object_pose_loss_tensor(
                    &p.block.narrow(1, LATENT_DIM, TOOL_POSE_DIM)?,
                    &block_next.narrow(1, LATENT_DIM, TOOL_POSE_DIM)?,
                    &stats()?,
                )?;
                (
                    mse(&maps, &target)?,
                    mse(&z, &block_next.narrow(1, 0, LATENT_DIM)?)?,
                    readout,
                )
            }
            StateKind::ToolPose => {
                let l = object_pose_loss_tensor(&p.block, &block_next, &stats()?)?;
                (l.clone(), l.clone(), l.zeros_like()?)
            }
        };
        let w = mse(&p.wrench, &t.wrench_next.index_select(ids, 0)?)?;
        let r = mse(&p.pose, &t.pose_next.index_select(ids, 0)?)?;
        let l = self.cfg.loss;
        let [s1, s2, s3, s4] = self.scales;
        let mut obj = ((&state_term * (l.a1 / s1))? + (&w * (l.a2 / s2))?)?;
        if self.correct {
            obj = (obj + (&r * (l.a3 / s3))?)?;
        }
        if self.kind.state_kind() == StateKind::Latent {
            obj = (obj + (&readout * (l.a4 / s4))?)?;
        }
        Ok([obj, state_term, latent_mse, w, r, readout])
    }

    /// The objective of a batch of chains (`steps[j]` = row ids of step j).
    fn chain_loss(
        &self,
        head: &LinearT,
        mlp: &Mlp,
        steps: &[Tensor],
    ) -> candle_core::Result<Tensor> {
        let t = &self.t;
        let ids0 = &steps[0];
        let mut state_n = t.state_n.index_select(ids0, 0)?;
        let mut block = t.block_t.index_select(ids0, 0)?;
        let mut wrench = t.wrench_t.index_select(ids0, 0)?;
        let mut total: Option<Tensor> = None;
        for (j, ids) in steps.iter().enumerate() {
            let p = self.step(head, mlp, ids, &state_n, &block, &wrench)?;
            let [obj, ..] = self.losses(&p, ids)?;
            total = Some(match total {
                Some(s) => (s + obj)?,
                None => obj,
            });
            if let Some(next_ids) = steps.get(j + 1) {
                let pose = t.pose_in.index_select(next_ids, 0)?;
                let raw = Tensor::cat(&[&p.block, &p.wrench, &pose], 1)?;
                let m = t.in_mean.narrow(1, 0, self.sd)?;
                let s = t.in_std.narrow(1, 0, self.sd)?;
                state_n = raw.broadcast_sub(&m)?.broadcast_div(&s)?;
                block = p.block;
                wrench = p.wrench;
            }
        }
        let total = total.ok_or_else(|| candle_core::Error::Msg("empty chain".into()))?;
        total / steps.len() as f64
    }

    fn validate(
        &self,
        head: &LinearT,
        mlp: &Mlp,
        val: &[usize],
        device: &Device,
    ) -> Result<ValLosses> {
        let mut sums = [0.0f64; 6];
        for chunk in val.chunks(256) {
            let ids = ids_tensor(chunk, device)?;
            let t = &self.t;
            let p = (|| {
                let state_n = t.state_n.index_select(&ids, 0)?;
                let block = t.block_t.index_select(&ids, 0)?;
                let wrench = t.wrench_t.index_select(&ids, 0)?;
                let p = self.step(head, mlp, &ids, &state_n, &block, &wrench)?;
                self.losses(&p, &ids)
            })()
            .ctx("validation")?;
            for (s, l) in sums.iter_mut().zip(p.iter()) {
                *s += f64::from(l.to_scalar::<f32>().ctx("validation loss")?) * chunk.len() as f64;
            }
        }
        let n = val.len().max(1) as f64;
        let m = sums.map(|s| s / n);
        let latent = self.kind.state_kind() == StateKind::Latent;
        Ok(ValLosses {
            loss: m[0],
            latent_mse: latent.then_some(m[2]),
            map_mse_m2: latent.then_some(m[1]),
            pose_loss_m2: Some(if latent { m[5] } else { m[1] }),
            wrench_mse: m[3],
            grasp_pose_mse: m[4],
        })
    }
}

/// `W` (`out_dim x in_dim`, row-major) minimising `|X W^T - Y|^2 + ridge |W|^2` for the rows of
/// `x` (`n x in_dim`) and `y` (`n x out_dim`); the ridge is 1e-6 of the mean diagonal of `X^T X`,
/// enough to keep a constant or repeated input solvable. Zero when the system is degenerate.
fn least_squares(x: &[f32], y: &[f32], in_dim: usize, out_dim: usize) -> Vec<f32> {
    let mut xtx = nalgebra::DMatrix::<f64>::zeros(in_dim, in_dim);
    let mut xty = nalgebra::DMatrix::<f64>::zeros(in_dim, out_dim);
    for (xr, yr) in x.chunks_exact(in_dim).zip(y.chunks_exact(out_dim)) {
        for a in 0..in_dim {
            let xa = f64::from(xr[a]);
            for b in 0..in_dim {
                xtx[(a, b)] += xa * f64::from(xr[b]);
            }
            for b in 0..out_dim {
                xty[(a, b)] += xa * f64::from(yr[b]);
            }
        }
    }
    let ridge = 1e-6 * xtx.trace() / in_dim.max(1) as f64 + 1e-12;
    for a in 0..in_dim {
        xtx[(a, a)] += ridge;
    }
    match xtx.cholesky() {
        Some(c) => {
            let wt = c.solve(&xty); // in_dim x out_dim
            let mut w = vec![0.0f32; out_dim * in_dim];
            for o in 0..out_dim {
                for i in 0..in_dim {
                    w[o * in_dim + i] = wt[(i, o)] as f32;
                }
            }
            w
        }
        None => vec![0.0; out_dim * in_dim],
    }
}

fn ids_tensor(ids: &[usize], device: &Device) -> Result<Tensor> {
    let v: Vec<u32> = ids.iter().map(|&i| i as u32).collect();
    Tensor::from_vec(v, ids.len(), device).ctx("row ids")
}

fn tensor(v: Vec<f32>, cols: usize, device: &Device) -> Result<Tensor> {
    let rows = v.len().checked_div(cols).unwrap_or(0);
    Tensor::from_vec(v, (rows, cols), device).ctx("data tensor")
}

/// Trains one learned model; `progress` sees every epoch.
pub fn train_model(
    kind: LearnedKind,
    input: TrainInput<'_>,
    cfg: &TrainConfig,
    device: &Device,
    progress: &mut dyn FnMut(&EpochStats),
) -> Result<(LearnedDynamics, TrainReport)> {
    train_from(kind, input, cfg, device, progress, None)
}

/// Fine-tunes `init` on `input`: training starts from its weights and keeps its normalisers
/// and grasp frame (so that what it learnt still applies), its hidden layers and its kind; the
/// schedule, the loss and the early stopping are `cfg`'s. `input.pointnet` should be the one
/// `init` was trained with.
pub fn fine_tune_model(
    init: &LearnedDynamics,
    input: TrainInput<'_>,
    cfg: &TrainConfig,
    device: &Device,
    progress: &mut dyn FnMut(&EpochStats),
) -> Result<(LearnedDynamics, TrainReport)> {
    train_from(init.kind(), input, cfg, device, progress, Some(init))
}

fn train_from(
    kind: LearnedKind,
    input: TrainInput<'_>,
    cfg: &TrainConfig,
    device: &Device,
    progress: &mut dyn FnMut(&EpochStats),
    init: Option<&LearnedDynamics>,
) -> Result<(LearnedDynamics, TrainReport)> {
    let start = Instant::now();
    let init = init.map(LearnedDynamics::parts);
    cfg.validate("<train config>")?;
    let data = input.data;
    data.validate()?;
    if input.train.is_empty() || input.val.is_empty() {
        return Err(Error::Dataset {
            reason: format!(
                "{} training and {} validation transitions: both must be non-empty",
                input.train.len(),
                input.val.len()
            ),
        });
    }
    if let Some(&i) = input
        .train
        .iter()
        .chain(input.val)
        .find(|&&i| i >= data.len())
    {
        return Err(Error::Dataset {
            reason: format!("row {i} past {} transitions", data.len()),
        });
    }
    let n = data.len();
    let sk = kind.state_kind();
    let (bd, sd) = (sk.block_dim(), sk.state_dim());
    let (block_t, block_next): (Vec<f32>, Vec<f32>) = match sk {
        StateKind::Latent => {
            let l = input.latents.ok_or_else(|| Error::Dataset {
                reason: format!("{} needs the latents of the maps", kind.name()),
            })?;
            if input.codec.is_none()
                || l.t.len() != n * LATENT_DIM
                || l.next.len() != n * LATENT_DIM
            {
                return Err(Error::Dataset {
                    reason: format!("{} needs a codec and n x 15 latents", kind.name()),
                });
            }
            // The latent with the tool pose it implies (the observation model's estimate).
            let with_pose = |z: &[f32], q: &[f32]| hcat(&[(z, LATENT_DIM), (q, TOOL_POSE_DIM)], n);
            (
                with_pose(&l.t, &data.tool_pose_t),
                with_pose(&l.next, &data.tool_pose_next),
            )
        }
        StateKind::ToolPose => (data.tool_pose_t.clone(), data.tool_pose_next.clone()),
    };
    let (block_t, block_next) = (block_t.as_slice(), block_next.as_slice());
    let pose_model: Vec<f32> = data
        .pose_t
        .chunks_exact(POSE_DIM)
        .zip(data.action.chunks_exact(ACTION_DIM))
        .flat_map(|(p, a)| next_grasp_pose_vector6(p, a))
        .collect();
    // The grasp-pose inputs relative to the training rows' mean orientation
    // (`GraspFrame`); the targets and the robot action model stay in the world frame.
    let grasp_frame = match init {
        Some(p) => p.grasp_frame,
        None => GraspFrame::fit(
            input
                .train
                .iter()
                .map(|&i| &data.pose_t[i * POSE_DIM..(i + 1) * POSE_DIM]),
        ),
    };
    let pose_in: Vec<f32> = data
        .pose_t
        .chunks_exact(POSE_DIM)
        .flat_map(|p| grasp_frame.features(p))
        .collect();
    let state = hcat(
        &[
            (block_t, bd),
            (&data.wrench_t, WRENCH_DIM),
            (&pose_in, POSE_DIM),
        ],
        n,
    );
    let centre = kind.has_bias();
    let (state_norm, action_norm) = match init {
        // The init's input normaliser is `[state | embedding | action]`.
        Some(p) => {
            let n = &p.input_norm;
            let at = sd + EMBEDDING_DIM;
            (
                Normaliser {
                    mean: n.mean[..sd].to_vec(),
                    std: n.std[..sd].to_vec(),
                },
                Normaliser {
                    mean: n.mean[at..].to_vec(),
                    std: n.std[at..].to_vec(),
                },
            )
        }
        None => (
            Normaliser::fit(&rows(&state, sd, input.train), sd, centre),
            Normaliser::fit(
                &rows(&data.action, ACTION_DIM, input.train),
                ACTION_DIM,
                centre,
            ),
        ),
    };
    let mut input_norm = state_norm.clone();
    input_norm
        .mean
        .extend(std::iter::repeat_n(0.0, EMBEDDING_DIM));
    input_norm
        .std
        .extend(std::iter::repeat_n(1.0, EMBEDDING_DIM));
    input_norm.mean.extend(&action_norm.mean);
    input_norm.std.extend(&action_norm.std);

    let out_dim = kind.output_dim();
    let targets: Vec<f32> = if kind.residual() {
        let mut t = Vec::with_capacity(n * out_dim);
        for i in 0..n {
            for j in 0..bd {
                t.push(block_next[i * bd + j] - block_t[i * bd + j]);
            }
            for j in 0..WRENCH_DIM {
                t.push(data.wrench_next[i * 6 + j] - data.wrench_t[i * 6 + j]);
            }
            for j in 0..POSE_DIM {
                t.push(data.pose_next[i * 6 + j] - pose_model[i * 6 + j]);
            }
        }
        t
    } else {
        hcat(&[(block_next, bd), (&data.wrench_next, WRENCH_DIM)], n)
    };
    let output_norm = match init {
        Some(p) => p.output_norm.clone(),
        None => Normaliser::fit(&rows(&targets, out_dim, input.train), out_dim, centre),
    };

    let normalise = |a: &[f32], norm: &Normaliser| -> Vec<f32> {
        let d = norm.dim();
        a.chunks_exact(d)
            .flat_map(|r| (0..d).map(move |j| (r[j] - norm.mean[j]) / norm.std[j]))
            .collect()
    };
    let state_n = normalise(&state, &state_norm);
    let action_n = normalise(&data.action, &action_norm);
    let mut feats = Vec::new();
    let mut stats = Vec::new();
    for tool in &data.tools {
        feats.extend(input.pointnet.features(tool)?);
        let s = PoseLossStats::of(&tool.points_tool);
        stats.extend([s.mean_y_m, s.mean_z_m, s.mean_r2_m2]);
    }
    let fd = input.pointnet.feature_dim();
    let scales = term_scales(
        data,
        input.train,
        kind,
        &pose_model,
        cfg.loss.normalise_terms,
    );
    let row_t = |v: &[f32]| tensor(v.to_vec(), v.len(), device);
    let t = Tensors {
        state_n: tensor(state_n.clone(), sd, device)?,
        action_n: tensor(action_n.clone(), ACTION_DIM, device)?,
        block_t: tensor(block_t.to_vec(), bd, device)?,
        block_next: tensor(block_next.to_vec(), bd, device)?,
        wrench_t: tensor(data.wrench_t.clone(), WRENCH_DIM, device)?,
        wrench_next: tensor(data.wrench_next.clone(), WRENCH_DIM, device)?,
        pose_in: tensor(pose_in, POSE_DIM, device)?,
        pose_model: tensor(pose_model, POSE_DIM, device)?,
        pose_next: tensor(data.pose_next.clone(), POSE_DIM, device)?,
        maps_next: match sk {
            StateKind::Latent => Some(tensor(data.maps_next.clone(), MAP_LEN, device)?),
            StateKind::ToolPose => None,
        },
        tool: Tensor::from_vec(data.tool.clone(), n, device).ctx("tool ids")?,
        tool_feats: tensor(feats, fd, device)?,
        tool_stats: tensor(stats, 3, device)?,
        in_mean: row_t(&input_norm.mean)?,
        in_std: row_t(&input_norm.std)?,
        out_mean: row_t(&output_norm.mean)?,
        out_std: row_t(&output_norm.std)?,
    };
    let setup = Setup {
        kind,
        bd,
        sd,
        correct: cfg.loss.a3 > 0.0 && kind.has_pose_output(),
        cfg,
        codec: input.codec,
        scales,
        t,
    };

    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let hidden = match init {
        Some(p) => p.hidden.clone(),
        None if kind.has_bias() => cfg.hidden.clone(),
        None => Vec::new(),
    };
    let ((head, mut vars), (mlp, v)) = match init {
        Some(p) => (p.head.trainable()?, p.mlp.trainable()?),
        None => {
            let head = LinearT::init(&mut rng, fd, EMBEDDING_DIM, true, device)?;
            let mut dims = vec![kind.input_dim()];
            dims.extend(&hidden);
            dims.push(out_dim);
            let mlp = Mlp::init(cfg.seed.wrapping_add(1), &dims, kind.has_bias(), device)?;
            (head, mlp)
        }
    };
    if init.is_none() && !kind.has_bias() && cfg.least_squares_init {
        // The bias-free linear model starts at the least-squares fit of its normalised
        // targets (next latent and wrench) from its state and action inputs; gradient steps
        // on the decoded-map loss refine it from there. The tool embedding's columns start at
        // zero: the embedding is trained with the model, and a fit to the initial random
        // embedding (as many distinct values as tools) would put large weights on it.
        let fit_dim = sd + ACTION_DIM;
        let mut x = Vec::with_capacity(input.train.len() * fit_dim);
        for &i in input.train {
            x.extend_from_slice(&state_n[i * sd..(i + 1) * sd]);
            x.extend_from_slice(&action_n[i * ACTION_DIM..(i + 1) * ACTION_DIM]);
        }
        let y = normalise(&rows(&targets, out_dim, input.train), &output_norm);
        let fit = least_squares(&x, &y, fit_dim, out_dim);
        let in_dim = kind.input_dim();
        let mut w = vec![0.0f32; out_dim * in_dim];
        for (row, fit_row) in w.chunks_exact_mut(in_dim).zip(fit.chunks_exact(fit_dim)) {
            row[..sd].copy_from_slice(&fit_row[..sd]);
            row[sd + EMBEDDING_DIM..].copy_from_slice(&fit_row[sd..]);
        }
        if let Some(var) = v.last() {
            var.set(&Tensor::from_vec(w, (out_dim, in_dim), device).ctx("init")?)
                .ctx("least-squares init")?;
        }
    }
    vars.extend(v);
    let mut opt = AdamW::new(
        vars,
        ParamsAdamW {
            lr: if kind.has_bias() {
                cfg.learning_rate
            } else {
                cfg.linear_learning_rate
            },
            beta1: cfg.betas[0],
            beta2: cfg.betas[1],
            eps: cfg.eps,
            weight_decay: 0.0,
        },
    )
    .ctx("optimiser")?;

    let mut units: Vec<Vec<usize>> = if cfg.multi_step > 1 {
        data.sequences(input.train, cfg.multi_step)
    } else {
        input.train.iter().map(|&i| vec![i]).collect()
    };
    if units.is_empty() {
        return Err(Error::Dataset {
            reason: format!(
                "no chain of {} consecutive training transitions",
                cfg.multi_step
            ),
        });
    }
    let mut best: Option<(usize, ValLosses, LinearT, Mlp)> = None;
    let mut epochs = Vec::new();
    let mut stopped_early = false;
    for epoch in 0..cfg.epochs.max(1) {
        units.shuffle(&mut rng);
        let (mut sum, mut count) = (0.0f64, 0usize);
        for batch in units.chunks(cfg.batch_size) {
            let steps = (0..batch[0].len())
                .map(|j| ids_tensor(&batch.iter().map(|c| c[j]).collect::<Vec<_>>(), device))
                .collect::<Result<Vec<_>>>()?;
            let loss = setup.chain_loss(&head, &mlp, &steps).ctx("training loss")?;
            opt.backward_step(&loss).ctx("training step")?;
            sum += f64::from(loss.to_scalar::<f32>().ctx("loss")?) * batch.len() as f64;
            count += batch.len();
        }
        let val = setup.validate(&head, &mlp, input.val, device)?;
        if !val.loss.is_finite() {
            return Err(Error::Dataset {
                reason: format!(
                    "{}: validation loss is not finite at epoch {epoch}",
                    kind.name()
                ),
            });
        }
        let is_best = best.as_ref().is_none_or(|b| val.loss < b.1.loss);
        if is_best {
            best = Some((epoch, val.clone(), head.snapshot()?, mlp.snapshot()?));
        }
        let stats = EpochStats {
            epoch,
            train_loss: sum / count.max(1) as f64,
            val,
            is_best,
        };
        progress(&stats);
        epochs.push(stats);
        if let Some(b) = &best
            && epoch >= b.0 + cfg.patience
        {
            stopped_early = epoch + 1 < cfg.epochs;
            break;
        }
    }
    let (best_epoch, best_val, best_head, best_mlp) = best.ok_or_else(|| Error::Dataset {
        reason: "no epoch ran".into(),
    })?;
    let parts = LearnedParts {
        kind,
        hidden,
        pointnet: input.pointnet.clone(),
        head: best_head,
        mlp: best_mlp,
        input_norm,
        output_norm,
        use_pose_correction: setup.correct,
        grasp_frame,
    };
    let meta = ModelMeta {
        training_data_hash: data.subset(input.train).hash_hex(),
        codec: input
            .codec
            .map_or_else(|| "none".to_string(), |c| c.describe()),
        loss: cfg.loss,
        best_epoch,
    };
    let model = LearnedDynamics::from_parts(parts, meta)?;
    Ok((
        model,
        TrainReport {
            kind,
            epochs,
            best_epoch,
            best: best_val,
            stopped_early,
            wall_s: start.elapsed().as_secs_f64(),
        },
    ))
}
