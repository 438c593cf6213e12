//! Training settings, read from TOML (unknown keys are errors naming the file).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::pointnet::PretrainConfig;
use crate::{Error, Result};

/// The weights of the dynamics loss `a1 L_state + a2 MSE(w) + a3 MSE(r) + a4 L_pose`, where
/// `L_state` is the decoded-map MSE (latent models) or the object-pose loss (object-pose
/// model), and `L_pose` the object-pose loss of the latent models' tool-pose readout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossWeights {
    /// Weight of the map (or object-pose) term.
    pub a1: f64,
    /// Weight of the wrench term.
    pub a2: f64,
    /// Weight of the grasp-pose term; at 0 the grasp pose comes from the robot action model
    /// alone (the paper's choice).
    pub a3: f64,
    /// Weight of the latent models' tool-pose readout term (not in the paper, whose latent
    /// models read the pose off the decoded maps; docs/learning.md). Unused by the object-pose
    /// model, whose state term is that loss.
    pub a4: f64,
    /// Divide each term by its no-change error on the training rows (maps, wrench and object
    /// pose of `t` taken as those of `t+1`; grasp pose of the robot action model), so the
    /// weights compare relative errors whatever the units: map errors in m^2 are about 1e-8,
    /// wrench errors in N^2 about 1, and in raw units Adam's epsilon swamps the map gradient.
    /// `false`: the paper's raw-unit sum.
    pub normalise_terms: bool,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            a1: 1.0,
            a2: 1e-4,
            a3: 0.0,
            a4: 3.0,
            normalise_terms: true,
        }
    }
}

/// Settings of one dynamics model's training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Hidden widths of the MLP models (the paper: two of 200). The linear model has none.
    pub hidden: Vec<usize>,
    /// Maximum epochs.
    pub epochs: usize,
    /// Transitions (or chains, with `multi_step > 1`) per batch.
    pub batch_size: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Adam betas.
    pub betas: [f64; 2],
    /// Adam epsilon.
    pub eps: f64,
    /// Stop after this many epochs without a new validation minimum.
    pub patience: usize,
    /// Fraction held out for validation.
    pub val_fraction: f64,
    /// Seed of initialisation, split and shuffling.
    pub seed: u64,
    /// Steps of the rollout loss (1: the paper's one-step loss).
    pub multi_step: usize,
    /// Loss weights.
    pub loss: LossWeights,
    /// Adam learning rate of the bias-free linear baseline (ours: the paper's rate is the
    /// membrane dynamics'; at 1e-3 the linear model was still improving after 300 epochs).
    pub linear_learning_rate: f64,
    /// Start the bias-free linear baseline at the least-squares fit of its targets (next
    /// latent and wrench) instead of a random matrix (ours: the paper does not say; it reaches
    /// the validation minimum in tens of epochs instead of hundreds).
    pub least_squares_init: bool,
    /// Members trained per learned model (ours; the paper trains one). Member `i` > 0 differs
    /// from the first only in its seed (`seed + i`: its initialisation and shuffling; the
    /// split stays the first's) and is saved as `NAME.i.safetensors`; the planner averages
    /// the members' predictions (`EnsembleDynamics`).
    pub ensemble: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            hidden: vec![200, 200],
            epochs: 300,
            batch_size: 64,
            learning_rate: 1e-3,
            betas: [0.9, 0.999],
            eps: 1e-8,
            patience: 30,
            val_fraction: 0.2,
            seed: 0,
            multi_step: 1,
            loss: LossWeights::default(),
            linear_learning_rate: 1e-2,
            least_squares_init: true,
            ensemble: 1,
        }
    }
}

impl TrainConfig {
    /// Checks ranges; `source_name` names the file in errors.
    pub fn validate(&self, source_name: &str) -> Result<()> {
        let bad = |reason: &str| {
            Err(Error::Config {
                source_name: source_name.to_string(),
                reason: reason.to_string(),
            })
        };
        if self.batch_size == 0 || self.multi_step == 0 || self.ensemble == 0 {
            return bad("batch_size, multi_step and ensemble must be at least 1");
        }
        if ![self.learning_rate, self.linear_learning_rate]
            .iter()
            .all(|r| *r > 0.0 && r.is_finite())
        {
            return bad("learning_rate and linear_learning_rate must be positive");
        }
        if !(0.0..1.0).contains(&self.val_fraction) || self.val_fraction <= 0.0 {
            return bad("val_fraction must lie in (0, 1)");
        }
        if self.betas.iter().any(|b| !(0.0..1.0).contains(b)) {
            return bad("betas must lie in [0, 1)");
        }
        let w = self.loss;
        if [w.a1, w.a2, w.a3, w.a4]
            .iter()
            .any(|a| !(a.is_finite() && *a >= 0.0))
        {
            return bad("loss.a1, loss.a2, loss.a3, loss.a4 must be finite and non-negative");
        }
        if self.hidden.contains(&0) {
            return bad("hidden widths must be positive");
        }
        Ok(())
    }
}

/// The whole `train` configuration file: `[pointnet]` pre-training and `[dynamics]` training
/// (shared by the three learned models; `[dynamics.loss]` holds a1, a2, a3).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearningConfig {
    /// PointNet pre-training.
    pub pointnet: PretrainConfig,
    /// Dynamics training.
    pub dynamics: TrainConfig,
}

impl LearningConfig {
    /// Parses TOML text; `source_name` names it in errors.
    pub fn from_toml(text: &str, source_name: &str) -> Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| Error::Config {
            source_name: source_name.to_string(),
            reason: e.to_string(),
        })?;
        cfg.dynamics.validate(source_name)?;
        Ok(cfg)
    }

    /// Reads a TOML file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }
}
