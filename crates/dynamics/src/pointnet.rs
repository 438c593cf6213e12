//! The tool embedding's PointNet (no input/feature transform nets, widths reduced for CPU
//! training): a shared per-point MLP `3 -> 64 -> 128 -> 256` with ReLU, a max pool over the
//! points, a fully connected `256 -> 128` with ReLU (the *feature*), and a classifier
//! `128 -> classes` for pre-training. For the dynamics the classifier is replaced by a 10-d
//! linear layer (owned by each dynamics model and trained with it); everything here is then
//! frozen.
//!
//! Input convention: points are centred at their centroid and multiplied by
//! [`PointNetConfig::scale_per_m`] (10 per metre by default), with no per-cloud size
//! normalisation, so the embedding sees the tool's size; pre-training shapes are at tool scale.
//! Clouds are resampled to [`PointNetConfig::points`] points by an even stride (deterministic).

use candle_core::{D, DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::CandleContext;
use crate::nn::{LinearT, Mlp, flat};
use crate::shapes::ShapeSet;
use crate::{Error, Result, ToolCloud};

/// Sizes of the PointNet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointNetConfig {
    /// Widths of the shared per-point MLP.
    pub point_widths: Vec<usize>,
    /// Width of the feature layer after the max pool (the frozen output).
    pub feature_dim: usize,
    /// Points per cloud fed to the network.
    pub points: usize,
    /// Input scale, per metre.
    pub scale_per_m: f32,
}

impl Default for PointNetConfig {
    fn default() -> Self {
        Self {
            point_widths: vec![64, 128, 256],
            feature_dim: 128,
            points: 256,
            scale_per_m: 10.0,
        }
    }
}

/// Pre-training settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PretrainConfig {
    /// Network sizes.
    pub network: PointNetConfig,
    /// Epochs over the training shapes.
    pub epochs: usize,
    /// Shapes per batch.
    pub batch_size: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Fraction of shapes held out to measure accuracy.
    pub val_fraction: f64,
    /// Seed of initialisation and shuffling.
    pub seed: u64,
}

impl Default for PretrainConfig {
    fn default() -> Self {
        Self {
            network: PointNetConfig::default(),
            epochs: 30,
            batch_size: 16,
            learning_rate: 1e-3,
            val_fraction: 0.2,
            seed: 0,
        }
    }
}

/// What pre-training reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PretrainReport {
    /// Class names.
    pub classes: Vec<String>,
    /// Accuracy on the training shapes after the last epoch.
    pub train_accuracy: f32,
    /// Accuracy on the held-out shapes.
    pub val_accuracy: f32,
    /// Mean cross-entropy of the last epoch.
    pub final_loss: f32,
}

/// The frozen PointNet trunk (per-point MLP, max pool, feature layer).
#[derive(Debug, Clone)]
pub struct PointNet {
    config: PointNetConfig,
    point: Mlp,
    feature: LinearT,
}

/// Centres, scales and resamples a cloud into `[points, 3]` values.
fn prepare(cloud: &[[f32; 3]], config: &PointNetConfig) -> Vec<f32> {
    let n = cloud.len().max(1);
    let c: [f32; 3] = std::array::from_fn(|k| cloud.iter().map(|p| p[k]).sum::<f32>() / n as f32);
    let mut out = Vec::with_capacity(config.points * 3);
    for i in 0..config.points {
        let p = cloud[(i * cloud.len()) / config.points.max(1) % n];
        for k in 0..3 {
            out.push((p[k] - c[k]) * config.scale_per_m);
        }
    }
    out
}

impl PointNet {
    /// The network's sizes.
    pub fn config(&self) -> &PointNetConfig {
        &self.config
    }

    /// Width of [`PointNet::features`].
    pub fn feature_dim(&self) -> usize {
        self.config.feature_dim
    }

    fn trunk(
        point: &Mlp,
        feature: &LinearT,
        x: &Tensor,
        b: usize,
        n: usize,
    ) -> candle_core::Result<Tensor> {
        let h = point.forward(&x.reshape((b * n, 3))?)?.relu()?;
        let width = h.dim(1)?;
        let pooled = h.reshape((b, n, width))?.max(1)?;
        feature.forward(&pooled)?.relu()
    }

    /// The frozen feature of one tool cloud (length [`PointNet::feature_dim`]).
    pub fn features(&self, cloud: &ToolCloud) -> Result<Vec<f32>> {
        cloud.validate()?;
        let x = Tensor::from_vec(
            prepare(&cloud.points_tool, &self.config),
            (1, self.config.points, 3),
            &Device::Cpu,
        )
        .ctx("tool cloud tensor")?;
        let f = Self::trunk(&self.point, &self.feature, &x, 1, self.config.points)
            .ctx("PointNet forward")?;
        flat(&f)
    }

    /// Pre-trains the classifier on `set` and returns the trunk with its report. Training
    /// is seeded (initialisation, split, shuffling).
    pub fn pretrain(
        set: &ShapeSet,
        cfg: &PretrainConfig,
        device: &Device,
        mut progress: impl FnMut(usize, f32),
    ) -> Result<(Self, PretrainReport)> {
        let net = &cfg.network;
        if set.clouds.is_empty() || set.classes.is_empty() {
            return Err(Error::Dataset {
                reason: "empty shape set for PointNet pre-training".into(),
            });
        }
        if net.point_widths.is_empty() || net.points == 0 || cfg.batch_size == 0 {
            return Err(Error::Config {
                source_name: "<pointnet>".into(),
                reason: "point_widths, points and batch_size must be non-empty / positive".into(),
            });
        }
        let mut dims = vec![3];
        dims.extend_from_slice(&net.point_widths);
        let (point, mut vars) = Mlp::init(cfg.seed, &dims, true, device)?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x9e37_79b9);
        let last = *net.point_widths.last().unwrap_or(&3);
        let (feature, v) = LinearT::init(&mut rng, last, net.feature_dim, true, device)?;
        vars.extend(v);
        let (classifier, v) =
            LinearT::init(&mut rng, net.feature_dim, set.classes.len(), true, device)?;
        vars.extend(v);

        let all: Vec<Vec<f32>> = set.clouds.iter().map(|c| prepare(c, net)).collect();
        let mut order: Vec<usize> = (0..all.len()).collect();
        order.shuffle(&mut rng);
        let n_val = ((cfg.val_fraction * all.len() as f64).round() as usize).min(all.len() - 1);
        let (val, train) = order.split_at(n_val);
        let mut train = train.to_vec();
        let batch = |idx: &[usize]| -> Result<(Tensor, Tensor)> {
            let mut x = Vec::with_capacity(idx.len() * net.points * 3);
            for &i in idx {
                x.extend_from_slice(&all[i]);
            }
            let y: Vec<u32> = idx.iter().map(|&i| set.labels[i]).collect();
            Ok((
                Tensor::from_vec(x, (idx.len(), net.points, 3), device).ctx("batch")?,
                Tensor::from_vec(y, idx.len(), device).ctx("labels")?,
            ))
        };
        let logits = |x: &Tensor, b: usize| -> candle_core::Result<Tensor> {
            classifier.forward(&Self::trunk(&point, &feature, x, b, net.points)?)
        };
        let accuracy = |idx: &[usize]| -> Result<f32> {
            if idx.is_empty() {
                return Ok(0.0);
            }
            let mut correct = 0usize;
            for chunk in idx.chunks(64) {
                let (x, y) = batch(chunk)?;
                let pred = logits(&x, chunk.len())
                    .and_then(|l| l.argmax(D::Minus1))
                    .and_then(|p| p.eq(&y))
                    .and_then(|e| e.to_dtype(DType::F32))
                    .and_then(|e| e.sum_all())
                    .and_then(|s| s.to_scalar::<f32>())
                    .ctx("accuracy")?;
                correct += pred as usize;
            }
            Ok(correct as f32 / idx.len() as f32)
        };
        let mut opt = AdamW::new(
            vars,
            ParamsAdamW {
                lr: cfg.learning_rate,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                weight_decay: 0.0,
            },
        )
        .ctx("optimiser")?;
        let mut final_loss = f32::NAN;
        for epoch in 0..cfg.epochs {
            train.shuffle(&mut rng);
            let (mut sum, mut count) = (0.0f32, 0usize);
            for chunk in train.chunks(cfg.batch_size) {
                let (x, y) = batch(chunk)?;
                let loss = logits(&x, chunk.len())
                    .and_then(|l| candle_nn::loss::cross_entropy(&l, &y))
                    .ctx("pre-training loss")?;
                opt.backward_step(&loss).ctx("pre-training step")?;
                sum += loss.to_scalar::<f32>().ctx("loss")? * chunk.len() as f32;
                count += chunk.len();
            }
            final_loss = sum / count.max(1) as f32;
            progress(epoch, final_loss);
        }
        let report = PretrainReport {
            classes: set.classes.clone(),
            train_accuracy: accuracy(&train)?,
            val_accuracy: accuracy(val)?,
            final_loss,
        };
        Ok((
            Self {
                config: net.clone(),
                point: point.snapshot()?,
                feature: feature.snapshot()?,
            },
            report,
        ))
    }

    /// Named tensors under `prefix` (`prefix.point.0.weight`, ..., `prefix.feature.weight`).
    pub(crate) fn named(&self, prefix: &str, out: &mut Vec<(String, Tensor)>) {
        self.point.named(&format!("{prefix}.point"), out);
        self.feature.named(&format!("{prefix}.feature"), out);
    }

    /// The expected tensor names and shapes under `prefix`.
    pub(crate) fn expected_shapes(
        config: &PointNetConfig,
        prefix: &str,
    ) -> Vec<(String, Vec<usize>)> {
        let mut out = Vec::new();
        let mut prev = 3;
        for (i, &w) in config.point_widths.iter().enumerate() {
            out.push((format!("{prefix}.point.{}.weight", 2 * i), vec![w, prev]));
            out.push((format!("{prefix}.point.{}.bias", 2 * i), vec![w]));
            prev = w;
        }
        out.push((
            format!("{prefix}.feature.weight"),
            vec![config.feature_dim, prev],
        ));
        out.push((format!("{prefix}.feature.bias"), vec![config.feature_dim]));
        out
    }

    /// Rebuilds the trunk from named tensors (shapes checked by the caller).
    pub(crate) fn from_named(
        config: &PointNetConfig,
        prefix: &str,
        get: &mut dyn FnMut(&str) -> Result<Tensor>,
    ) -> Result<Self> {
        let mut layers = Vec::new();
        for i in 0..config.point_widths.len() {
            layers.push(LinearT {
                w: get(&format!("{prefix}.point.{}.weight", 2 * i))?,
                b: Some(get(&format!("{prefix}.point.{}.bias", 2 * i))?),
            });
        }
        Ok(Self {
            config: config.clone(),
            point: Mlp { layers },
            feature: LinearT {
                w: get(&format!("{prefix}.feature.weight"))?,
                b: Some(get(&format!("{prefix}.feature.bias"))?),
            },
        })
    }

    /// All parameter values, for tests that check the trunk stays frozen.
    pub fn parameter_values(&self) -> Result<Vec<f32>> {
        let mut named = Vec::new();
        self.named("p", &mut named);
        let mut out = Vec::new();
        for (_, t) in named {
            out.extend(flat(&t)?);
        }
        Ok(out)
    }
}
