//! Training on in-memory maps: MSE on normalised maps, Adam, seeded 80/20 split, early stopping,
//! the weights of the lowest validation loss kept.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use candle_core::{Device, ModuleT, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointConfig, Normalisation, TrainingProvenance};
use crate::codec::{Codec, Workspace};
use crate::{
    Architecture, Autoencoder, LatentError, MAP_COLS, MAP_LEN, MAP_ROWS, MAP_SIDES, check_finite,
};

/// How the learning rate moves over the epochs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", deny_unknown_fields)]
pub enum LrSchedule {
    /// `lr` throughout (the paper's plain Adam).
    Constant,
    /// A linear warm-up from `lr / 10` to `lr` over `warmup_epochs` (at most half of
    /// `max_epochs`), then a half cosine down to `lr * final_fraction` at `max_epochs`.
    Cosine {
        /// Epochs of the warm-up.
        warmup_epochs: usize,
        /// The last epoch's rate as a fraction of `lr`.
        final_fraction: f64,
    },
}

impl LrSchedule {
    /// The rate of (0-based) `step` out of `total` steps, `warmup` of them warming up.
    fn rate(self, lr: f64, step: usize, warmup: usize, total: usize) -> f64 {
        match self {
            Self::Constant => lr,
            Self::Cosine { final_fraction, .. } => {
                if step < warmup {
                    let f = (step + 1) as f64 / warmup as f64;
                    lr * (0.1 + 0.9 * f)
                } else {
                    let span = total.saturating_sub(warmup).max(1);
                    let f = ((step - warmup) as f64 / span as f64).min(1.0);
                    let c = 0.5 * (1.0 + (std::f64::consts::PI * f).cos());
                    lr * (final_fraction + (1.0 - final_fraction) * c)
                }
            }
        }
    }

    fn warmup_epochs(self) -> usize {
        match self {
            Self::Constant => 0,
            Self::Cosine { warmup_epochs, .. } => warmup_epochs,
        }
    }
}

/// Training settings (defaults: Adam with the paper's betas, 80/20 split; the learning-rate
/// schedule, its epoch budget and the batch of 32 are ours, see docs/learning.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The model.
    pub architecture: Architecture,
    /// Most epochs.
    pub max_epochs: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Adam learning rate (the peak of the schedule).
    pub lr: f64,
    /// How the rate moves over `max_epochs`.
    pub lr_schedule: LrSchedule,
    /// Adam beta 1.
    pub beta1: f64,
    /// Adam beta 2.
    pub beta2: f64,
    /// Adam epsilon.
    pub eps: f64,
    /// Fraction of the maps held out for validation.
    pub val_fraction: f64,
    /// Stop after this many epochs without a new validation minimum.
    pub patience: usize,
    /// A new minimum must be below the best by this fraction of it.
    pub min_rel_improvement: f64,
    /// Seed of the split, the initialisation and the shuffles.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            architecture: Architecture::shipped(),
            max_epochs: 36,
            batch_size: 32,
            lr: 3e-3,
            lr_schedule: LrSchedule::Cosine {
                warmup_epochs: 2,
                final_fraction: 0.01,
            },
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            val_fraction: 0.2,
            patience: 20,
            min_rel_improvement: 1e-3,
            seed: 0,
        }
    }
}

impl TrainConfig {
    fn validate(&self) -> Result<(), LatentError> {
        let bad = |field, reason: &str| {
            Err(LatentError::Config {
                field,
                reason: reason.into(),
            })
        };
        if self.max_epochs == 0 {
            return bad("max_epochs", "must be at least 1");
        }
        if self.batch_size < 2 {
            return bad("batch_size", "must be at least 2 (batch norm)");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr", "must be finite and positive");
        }
        if !((0.0..1.0).contains(&self.beta1) && (0.0..1.0).contains(&self.beta2)) {
            return bad("beta1/beta2", "must be in [0, 1)");
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return bad("eps", "must be finite and positive");
        }
        if let LrSchedule::Cosine { final_fraction, .. } = self.lr_schedule
            && !(final_fraction.is_finite() && (0.0..=1.0).contains(&final_fraction))
        {
            return bad("lr_schedule.final_fraction", "must be in [0, 1]");
        }
        if !(self.val_fraction > 0.0 && self.val_fraction < 1.0) {
            return bad("val_fraction", "must be in (0, 1)");
        }
        if !(self.min_rel_improvement.is_finite() && self.min_rel_improvement >= 0.0) {
            return bad("min_rel_improvement", "must be finite and non-negative");
        }
        Ok(())
    }
}

/// One epoch's figures.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// 1-based.
    pub epoch: usize,
    /// Mean training loss over the epoch's steps (normalised units; the batch norms in training
    /// mode).
    pub train_mse: f64,
    /// Validation MSE (normalised units, evaluation mode).
    pub val_mse: f64,
    /// Validation MSE of the maps (m^2).
    pub val_map_mse_m2: f64,
    /// Wall time of the epoch's training steps (s).
    pub train_seconds: f64,
    /// Wall time of the epoch (training and validation) (s).
    pub seconds: f64,
}

/// The outcome of [`train()`]: the model with its best validation weights.
#[derive(Debug)]
pub struct TrainReport {
    /// The model, holding the weights of the best validation epoch.
    pub model: Autoencoder,
    /// Checkpoint config (architecture, normalisation, provenance, versions).
    pub config: CheckpointConfig,
    /// Per-epoch figures.
    pub epochs: Vec<EpochMetrics>,
    /// Training maps / validation maps.
    pub split: (usize, usize),
    /// Indices (into the maps given to [`train()`]) of the validation maps.
    pub val_indices: Vec<usize>,
    /// Wall time (s).
    pub wall_s: f64,
}

impl TrainReport {
    /// The best epoch's figures.
    pub fn best(&self) -> EpochMetrics {
        let best = self.config.training.as_ref().map_or(1, |t| t.best_epoch);
        self.epochs[best - 1]
    }

    /// Writes the weights and the JSON config (see [`checkpoint`]).
    pub fn save_checkpoint(&self, weights: &Path) -> Result<(), LatentError> {
        checkpoint::save(&self.model, &self.config, weights)
    }

    /// Writes `epoch,train_mse,val_mse,val_map_mse_m2,train_seconds,seconds`, one row per epoch.
    pub fn write_csv(&self, path: &Path) -> Result<(), LatentError> {
        let io = |source| LatentError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
        writeln!(
            f,
            "epoch,train_mse,val_mse,val_map_mse_m2,train_seconds,seconds"
        )
        .map_err(io)?;
        for e in &self.epochs {
            writeln!(
                f,
                "{},{:.6e},{:.6e},{:.6e},{:.3},{:.3}",
                e.epoch, e.train_mse, e.val_mse, e.val_map_mse_m2, e.train_seconds, e.seconds
            )
            .map_err(io)?;
        }
        f.flush().map_err(io)
    }
}

/// Sum of squared errors of the model (evaluation mode) on normalised maps.
///
/// On the CPU it runs the inference [`Codec`] (batch norms folded; the same function as
/// candle's evaluation-mode graph to rounding, and about ten times faster); elsewhere candle's
/// graph.
fn eval_sse(model: &Autoencoder, maps: &[f32], device: &Device) -> Result<f64, LatentError> {
    const CHUNK: usize = 256;
    let mut sse = 0.0;
    if device.is_cpu() {
        let codec = Codec::new(model, Normalisation::identity())?;
        let latent_dim = codec.architecture().latent_dim;
        let mut ws = Workspace::new();
        let mut latents = vec![0.0f32; CHUNK * latent_dim];
        let mut out = vec![0.0f32; CHUNK * MAP_LEN];
        for chunk in maps.chunks(MAP_LEN * CHUNK) {
            let n = chunk.len() / MAP_LEN;
            codec.encode_into(chunk, &mut latents[..n * latent_dim], &mut ws)?;
            codec.decode_into(&latents[..n * latent_dim], &mut out[..n * MAP_LEN], &mut ws)?;
            sse += chunk
                .iter()
                .zip(&out)
                .map(|(a, b)| f64::from(a - b).powi(2))
                .sum::<f64>();
        }
        return Ok(sse);
    }
    for chunk in maps.chunks(MAP_LEN * CHUNK) {
        let n = chunk.len() / MAP_LEN;
        let x = Tensor::from_slice(chunk, (n, MAP_SIDES, MAP_ROWS, MAP_COLS), device)?;
        let y = model.forward_t(&x, false)?;
        sse += f64::from((y - &x)?.sqr()?.sum_all()?.to_scalar::<f32>()?);
    }
    Ok(sse)
}

/// Where training stands, for a progress display: after every optimiser step, and after
/// every epoch's validation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainProgress {
    /// Optimiser steps done.
    pub step: usize,
    /// Optimiser steps of the whole budget (`max_epochs` epochs).
    pub total_steps: usize,
    /// The epoch, from 1.
    pub epoch: usize,
    /// Mean training MSE of the epoch so far (normalised maps).
    pub train_mse: f64,
    /// The epoch's validation MSE, once the epoch is done (`None` during it).
    pub val_mse: Option<f64>,
    /// The best epoch so far and its validation MSE.
    pub best: Option<(usize, f64)>,
}

/// Trains an autoencoder on `maps` (`n x 2 x 20 x 25`, metres, any order; `n >= 4`).
///
/// The split, the initialisation and the shuffles follow `config.seed`; the normalisation is
/// the training maps' mean and standard deviation; the returned model holds the weights of the
/// epoch with the lowest validation MSE.
pub fn train(
    maps: &[f32],
    config: &TrainConfig,
    device: &Device,
) -> Result<TrainReport, LatentError> {
    train_with_progress(maps, config, device, &mut |_| {})
}

/// [`train`], calling `progress` after every optimiser step and every epoch.
pub fn train_with_progress(
    maps: &[f32],
    config: &TrainConfig,
    device: &Device,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Result<TrainReport, LatentError> {
    train_from(maps, config, device, progress, None)
}

/// Fine-tunes `init` on `maps`: training starts from its weights and keeps its architecture
/// and its normalisation `init_norm` (so that the latents of models built on it keep their
/// meaning); the schedule and the early stopping are `config`'s.
pub fn fine_tune_with_progress(
    maps: &[f32],
    init: &Autoencoder,
    init_norm: Normalisation,
    config: &TrainConfig,
    device: &Device,
    progress: &mut dyn FnMut(&TrainProgress),
) -> Result<TrainReport, LatentError> {
    let mut config = config.clone();
    config.architecture = init.architecture().clone();
    train_from(maps, &config, device, progress, Some((init, init_norm)))
}

fn train_from(
    maps: &[f32],
    config: &TrainConfig,
    device: &Device,
    progress: &mut dyn FnMut(&TrainProgress),
    init: Option<(&Autoencoder, Normalisation)>,
) -> Result<TrainReport, LatentError> {
    let start = Instant::now();
    config.validate()?;
    if !maps.len().is_multiple_of(MAP_LEN) || maps.len() < 4 * MAP_LEN {
        return Err(LatentError::Length {
            what: "training maps",
            len: maps.len(),
            expected: format!("a multiple of {MAP_LEN}, at least 4 maps"),
        });
    }
    check_finite("training maps", maps)?;
    let n = maps.len() / MAP_LEN;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut rng);
    let n_val = ((n as f64 * config.val_fraction).round() as usize).clamp(1, n - 2);
    let (val_idx, train_idx) = order.split_at(n_val);
    let gather = |idx: &[usize]| -> Vec<f32> {
        idx.iter()
            .flat_map(|&i| maps[i * MAP_LEN..(i + 1) * MAP_LEN].iter().copied())
            .collect()
    };
    let mut train_maps = gather(train_idx);
    let mut val_maps = gather(val_idx);
    let norm = match init {
        Some((_, n)) => n,
        None => Normalisation::from_maps(&train_maps),
    };
    let inv = 1.0 / norm.std_m;
    for v in train_maps.iter_mut().chain(val_maps.iter_mut()) {
        *v = (*v - norm.mean_m) * inv;
    }
    let n_train = train_idx.len();
    let val_indices = val_idx.to_vec();

    let model = Autoencoder::new(&config.architecture, config.seed, device)?;
    if let Some((init, _)) = init {
        model.set_tensors(&init.tensors()?)?;
    }
    let params = ParamsAdamW {
        lr: config.lr,
        beta1: config.beta1,
        beta2: config.beta2,
        eps: config.eps,
        // Plain Adam as in the paper (candle's AdamW default is 0.01).
        weight_decay: 0.0,
    };
    let mut opt = AdamW::new(model.varmap().all_vars(), params)?;

    let steps_per_epoch =
        n_train / config.batch_size + usize::from(n_train % config.batch_size >= 2);
    let mut epochs: Vec<EpochMetrics> = Vec::new();
    let mut best: Option<(usize, f64, BTreeMap<String, Tensor>)> = None;
    let mut batch = vec![0.0f32; config.batch_size * MAP_LEN];
    let mut perm: Vec<usize> = (0..n_train).collect();
    let total_steps = config.max_epochs * steps_per_epoch;
    let warmup_steps = config
        .lr_schedule
        .warmup_epochs()
        .min(config.max_epochs / 2)
        * steps_per_epoch;
    let mut global_step = 0usize;
    for epoch in 1..=config.max_epochs {
        let t0 = Instant::now();
        perm.shuffle(&mut rng);
        let (mut sum, mut count) = (0.0f64, 0usize);
        for idx in perm.chunks(config.batch_size) {
            if idx.len() < 2 {
                continue; // a batch norm needs two samples
            }
            opt.set_learning_rate(config.lr_schedule.rate(
                config.lr,
                global_step,
                warmup_steps,
                total_steps,
            ));
            global_step += 1;
            let b = idx.len();
            for (dst, &i) in batch.chunks_exact_mut(MAP_LEN).zip(idx) {
                dst.copy_from_slice(&train_maps[i * MAP_LEN..(i + 1) * MAP_LEN]);
            }
            let x = Tensor::from_slice(
                &batch[..b * MAP_LEN],
                (b, MAP_SIDES, MAP_ROWS, MAP_COLS),
                device,
            )?;
            let y = model.forward_t(&x, true)?;
            let loss = (y - &x)?.sqr()?.mean_all()?;
            opt.backward_step(&loss)?;
            let l = f64::from(loss.to_scalar::<f32>()?);
            if !l.is_finite() {
                return Err(LatentError::Config {
                    field: "lr",
                    reason: format!("training diverged at epoch {epoch} (loss {l})"),
                });
            }
            sum += l * b as f64;
            count += b;
            progress(&TrainProgress {
                step: global_step,
                total_steps,
                epoch,
                train_mse: sum / count as f64,
                val_mse: None,
                best: best.as_ref().map(|(e, v, _)| (*e, *v)),
            });
        }
        let train_seconds = t0.elapsed().as_secs_f64();
        let val_mse = eval_sse(&model, &val_maps, device)? / val_maps.len() as f64;
        let metrics = EpochMetrics {
            epoch,
            train_mse: sum / count.max(1) as f64,
            val_mse,
            val_map_mse_m2: val_mse * f64::from(norm.std_m).powi(2),
            train_seconds,
            seconds: t0.elapsed().as_secs_f64(),
        };
        epochs.push(metrics);
        let improved = match &best {
            None => true,
            Some((_, b, _)) => val_mse < b * (1.0 - config.min_rel_improvement),
        };
        if improved {
            // Deep copies: the optimiser updates the variables in place.
            let snapshot = model
                .tensors()?
                .into_iter()
                .map(|(k, t)| t.copy().map(|t| (k, t)))
                .collect::<Result<_, _>>()?;
            best = Some((epoch, val_mse, snapshot));
        }
        progress(&TrainProgress {
            step: global_step,
            total_steps,
            epoch,
            train_mse: metrics.train_mse,
            val_mse: Some(val_mse),
            best: best.as_ref().map(|(e, v, _)| (*e, *v)),
        });
        if best
            .as_ref()
            .is_some_and(|(e, _, _)| epoch - e >= config.patience)
        {
            break;
        }
    }
    let (best_epoch, best_val, snapshot) = best.ok_or_else(|| LatentError::Config {
        field: "max_epochs",
        reason: "no epoch ran".into(),
    })?;
    model.set_tensors(&snapshot)?;
    let provenance = TrainingProvenance {
        data_hash: checkpoint::data_hash(maps),
        n_maps: n,
        seed: config.seed,
        best_epoch,
        val_mse: best_val,
        val_map_mse_m2: best_val * f64::from(norm.std_m).powi(2),
    };
    let config = CheckpointConfig::new(&config.architecture, norm, Some(provenance));
    Ok(TrainReport {
        model,
        config,
        epochs,
        split: (n_train, n_val),
        val_indices,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::LrSchedule;

    #[test]
    fn the_cosine_schedule_warms_up_peaks_and_ends_at_its_fraction() {
        let s = LrSchedule::Cosine {
            warmup_epochs: 2,
            final_fraction: 0.01,
        };
        let (lr, warmup, total) = (3e-3, 20, 100);
        let r = |step| s.rate(lr, step, warmup, total);
        assert!((r(0) - lr * (0.1 + 0.9 / 20.0)).abs() < 1e-15);
        assert!((r(warmup - 1) - lr).abs() < 1e-15);
        assert!((r(warmup) - lr).abs() < 1e-15);
        assert!((r(60) - lr * (0.01 + 0.99 * 0.5)).abs() < 1e-12);
        assert!((r(total) - lr * 0.01).abs() < 1e-15);
        assert!((warmup..total).all(|k| r(k + 1) <= r(k)));
        assert_eq!(LrSchedule::Constant.rate(lr, 57, warmup, total), lr);
    }
}
