//! The trained models a controller plans with, read from a models directory.
//!
//! Layout (what `cargo xtask train --out DIR` writes, and what ships in `assets/models/`):
//! `DIR/latent.safetensors` (+ `.json`), the shared tactile autoencoder; and per task
//! `DIR/TASK/{bubble-dynamics,linear,object-pose}.safetensors` (+ `.json`), each holding its
//! frozen PointNet trunk and tool head; and, when the models were trained as ensembles
//! (`[dynamics] ensemble` above 1), the further members `DIR/TASK/NAME.1.safetensors`,
//! `NAME.2.safetensors`, ..., which the planner averages (`membrane_dynamics::EnsembleDynamics`).

use crate::methods::Method;
use crate::{Context, bail};
use membrane_dynamics::{
    DynamicsModel, EnsembleDynamics, FixedModel, JacobianModel, LearnedDynamics, LearnedKind,
    StateKind,
};
use membrane_tasks::TaskName;
use std::path::{Path, PathBuf};

/// The shipped models directory (`assets/models`).
pub fn default_models_dir() -> PathBuf {
    membrane_scene::assets_dir().join("models")
}

/// The models of one task.
pub struct Models {
    dir: PathBuf,
    codec: Option<membrane_latent::Codec>,
    /// Each learned method's members (one, or an ensemble's).
    learned: Vec<(Method, Vec<LearnedDynamics>)>,
}

impl std::fmt::Debug for Models {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Models")
            .field("dir", &self.dir)
            .field("codec", &self.codec.is_some())
            .field(
                "learned",
                &self
                    .learned
                    .iter()
                    .map(|(m, members)| format!("{} x{}", m.name(), members.len()))
                    .collect::<Vec<_>>(),
            )
            .finish()
    }
}

fn kind_of(method: Method) -> Option<LearnedKind> {
    match method {
        Method::BubbleDynamics => Some(LearnedKind::BubbleDynamics),
        Method::Linear => Some(LearnedKind::Linear),
        Method::ObjectPose => Some(LearnedKind::ObjectPose),
        _ => None,
    }
}

impl Models {
    /// Loads what `methods` need for `task` from `dir`: the latent codec when a method plans in
    /// the latent (bubble dynamics, linear, fixed on drawing), and each learned model. A
    /// missing or malformed file is an error naming it.
    pub fn load(dir: &Path, task: TaskName, methods: &[Method]) -> crate::Result<Self> {
        let needs_codec = methods
            .iter()
            .any(|m| matches!(m, Method::BubbleDynamics | Method::Linear | Method::Fixed));
        let codec = if needs_codec {
            let weights = dir.join("latent.safetensors");
            if !weights.is_file() {
                bail!(
                    "{}: no latent model (train one with `cargo xtask train --out {}`)",
                    weights.display(),
                    dir.display()
                );
            }
            let (ae, cfg) = membrane_latent::checkpoint::load(&weights, &candle_core::Device::Cpu)
                .with_context(|| format!("loading {}", weights.display()))?;
            Some(
                membrane_latent::Codec::new(&ae, cfg.normalisation)
                    .with_context(|| format!("preparing {}", weights.display()))?,
            )
        } else {
            None
        };
        let mut learned = Vec::new();
        for &m in methods {
            let Some(kind) = kind_of(m) else { continue };
            let weights = dir
                .join(task.as_str())
                .join(format!("{}.safetensors", kind.name()));
            if !weights.is_file() {
                bail!(
                    "{}: no {} model for {} (train one with `cargo xtask train`)",
                    weights.display(),
                    m.name(),
                    task
                );
            }
            // The model, then an ensemble's further members while their files exist.
            let mut members = Vec::new();
            for i in 0.. {
                let file = weights.with_file_name(format!(
                    "{}.safetensors",
                    membrane_dynamics::ensemble::member_stem(kind.name(), i)
                ));
                if i > 0 && !file.is_file() {
                    break;
                }
                members.push(
                    membrane_dynamics::checkpoint::load(&file, Some(kind))
                        .with_context(|| format!("loading {}", file.display()))?,
                );
            }
            learned.push((m, members));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            codec,
            learned,
        })
    }

    /// How many members `method`'s learned model has (0 when not loaded or not learned).
    pub fn members(&self, method: Method) -> usize {
        self.learned
            .iter()
            .find(|(k, _)| *k == method)
            .map_or(0, |(_, d)| d.len())
    }

    /// The directory the models came from.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The latent codec, if loaded.
    pub fn codec(&self) -> Option<&membrane_latent::Codec> {
        self.codec.as_ref()
    }

    /// A fresh dynamics model for `method` (learned models are cloned from the loaded ones; an
    /// ensemble's members averaged), or `None` for the pseudo-random policy.
    pub fn dynamics(&self, method: Method) -> crate::Result<Option<Box<dyn DynamicsModel>>> {
        Ok(match method {
            Method::PseudoRandom => None,
            Method::Fixed => Some(Box::new(FixedModel::new(StateKind::Latent))),
            Method::Jacobian => Some(Box::new(JacobianModel::default())),
            m => {
                let members = self
                    .learned
                    .iter()
                    .find(|(k, _)| *k == m)
                    .map(|(_, d)| d)
                    .with_context(|| format!("the {m} model was not loaded"))?;
                match members.as_slice() {
                    [one] => Some(Box::new(one.clone())),
                    _ => Some(Box::new(
                        EnsembleDynamics::new(members.clone()).with_context(|| {
                            format!("the {m} ensemble in {}", self.dir.display())
                        })?,
                    )),
                }
            }
        })
    }
}
