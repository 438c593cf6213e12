//! The three learned models behind [`DynamicsModel`]: the membrane ("bubble") dynamics, the
//! bias-free linear latent dynamics and the object-pose dynamics.
//!
//! All three read `[block | wrench | grasp pose | tool embedding | action]` where the block is
//! the latent with the in-hand tool pose (44 inputs) or the tool pose alone (29 inputs). Inputs
//! are normalised with the training split's statistics (the embedding is not: it is learned).
//! Outputs:
//!
//! - bubble dynamics, `44 -> 200 -> 200 -> 30`: normalised changes of the latent, the tool pose
//!   and the wrench and a correction of the grasp pose over the robot action model;
//! - object-pose dynamics, `29 -> 200 -> 200 -> 15`: the same without the latent;
//! - linear, one bias-free map `44 -> 24`: the next latent, tool pose and wrench themselves,
//!   with scale-only normalisation so the whole model stays linear in its raw inputs; the grasp
//!   pose comes from the robot action model.
//!
//! The latent models' tool pose is their learned readout of the membrane state: trained against
//! the observation model's estimate of the next state (the object-pose loss), it gives the
//! planner the in-hand pose of a predicted state without decoding and registering its maps
//! (docs/learning.md, "The pose readout").
//!
//! The grasp-pose correction is used only when the model was trained with `a3 > 0`; at the
//! paper's `a3 = 0` it is untrained, so the grasp pose is the robot action model's.

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::kernels::{Dense, DenseStack};
use crate::model::{DynamicsModel, StateKind, check_batch};
use crate::nn::{LinearT, Mlp};
use crate::norm::Normaliser;
use crate::pointnet::PointNet;
use crate::robot_model::{GraspFrame, next_grasp_pose_vector6};
use crate::{ACTION_DIM, EMBEDDING_DIM, Error, POSE_DIM, Result, ToolCloud, WRENCH_DIM};

/// Which learned model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LearnedKind {
    /// The paper's membrane dynamics over the tactile latent.
    BubbleDynamics,
    /// The bias-free linear latent dynamics.
    Linear,
    /// The object-pose dynamics over the observation model's tool pose.
    ObjectPose,
}

impl LearnedKind {
    /// All three, in report order.
    pub const ALL: [LearnedKind; 3] = [Self::BubbleDynamics, Self::Linear, Self::ObjectPose];

    /// The model's name in reports and files.
    pub fn name(self) -> &'static str {
        match self {
            Self::BubbleDynamics => "bubble-dynamics",
            Self::Linear => "linear",
            Self::ObjectPose => "object-pose",
        }
    }

    /// The state it predicts.
    pub fn state_kind(self) -> StateKind {
        match self {
            Self::BubbleDynamics | Self::Linear => StateKind::Latent,
            Self::ObjectPose => StateKind::ToolPose,
        }
    }

    /// Input width: block + wrench + pose + embedding + action.
    pub fn input_dim(self) -> usize {
        self.state_kind().state_dim() + EMBEDDING_DIM + ACTION_DIM
    }

    /// Output width.
    pub fn output_dim(self) -> usize {
        match self {
            Self::Linear => self.state_kind().block_dim() + WRENCH_DIM,
            _ => self.state_kind().state_dim(),
        }
    }

    /// Whether the layers have biases (and the inputs are centred).
    pub fn has_bias(self) -> bool {
        !matches!(self, Self::Linear)
    }

    /// Whether the outputs are changes over the current state (else the next state itself).
    pub fn residual(self) -> bool {
        !matches!(self, Self::Linear)
    }

    /// Whether it can correct the grasp pose.
    pub fn has_pose_output(self) -> bool {
        !matches!(self, Self::Linear)
    }
}

/// The parts of a learned model that training produces and checkpoints store.
#[derive(Debug, Clone)]
pub(crate) struct LearnedParts {
    pub(crate) kind: LearnedKind,
    pub(crate) hidden: Vec<usize>,
    pub(crate) pointnet: PointNet,
    pub(crate) head: LinearT,
    pub(crate) mlp: Mlp,
    pub(crate) input_norm: Normaliser,
    pub(crate) output_norm: Normaliser,
    pub(crate) use_pose_correction: bool,
    /// The reference orientation of the grasp-pose inputs.
    pub(crate) grasp_frame: GraspFrame,
}

/// A trained model ready for batched inference.
#[derive(Debug, Clone)]
pub struct LearnedDynamics {
    parts: LearnedParts,
    head: Dense,
    stack: DenseStack,
    embedding: Option<[f32; EMBEDDING_DIM]>,
    x: Vec<f32>,
    /// Free-form metadata recorded in and restored from checkpoints.
    pub meta: ModelMeta,
}

/// Provenance of a model.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    /// Hash of the training transitions ([`crate::Transitions::hash_hex`]).
    pub training_data_hash: String,
    /// The latent codec the model was trained over.
    pub codec: String,
    /// Loss weights used.
    pub loss: crate::LossWeights,
    /// Epoch of the kept (best validation) weights.
    pub best_epoch: usize,
}

impl LearnedDynamics {
    pub(crate) fn from_parts(parts: LearnedParts, meta: ModelMeta) -> Result<Self> {
        let head = parts.head.to_dense()?;
        let layers = parts
            .mlp
            .layers
            .iter()
            .map(LinearT::to_dense)
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            head,
            stack: DenseStack::new(layers),
            parts,
            embedding: None,
            x: Vec::new(),
            meta,
        })
    }

    pub(crate) fn parts(&self) -> &LearnedParts {
        &self.parts
    }

    /// Which model this is.
    pub fn kind(&self) -> LearnedKind {
        self.parts.kind
    }

    /// The frozen PointNet trunk.
    pub fn pointnet(&self) -> &PointNet {
        &self.parts.pointnet
    }

    /// The embedding of a tool (frozen PointNet feature through this model's 10-d layer).
    pub fn embed(&self, tool: &ToolCloud) -> Result<[f32; EMBEDDING_DIM]> {
        let f = self.parts.pointnet.features(tool)?;
        let mut e = [0.0f32; EMBEDDING_DIM];
        self.head.forward(&f, 1, &mut e, false);
        Ok(e)
    }

    /// The tool embedding set by [`DynamicsModel::set_tool`].
    pub fn embedding(&self) -> Option<[f32; EMBEDDING_DIM]> {
        self.embedding
    }

    /// Whether the grasp-pose output is applied (trained with `a3 > 0`).
    pub fn uses_pose_correction(&self) -> bool {
        self.parts.use_pose_correction
    }

    /// The reference orientation the grasp-pose inputs are expressed in.
    pub fn grasp_frame(&self) -> GraspFrame {
        self.parts.grasp_frame
    }

    /// Named tensors in PyTorch layout (for checkpoints).
    pub(crate) fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::new();
        self.parts.pointnet.named("pointnet", &mut out);
        self.parts.head.named("tool_head", &mut out);
        self.parts.mlp.named("net", &mut out);
        out
    }
}

impl DynamicsModel for LearnedDynamics {
    fn name(&self) -> &str {
        self.parts.kind.name()
    }

    fn state_kind(&self) -> StateKind {
        self.parts.kind.state_kind()
    }

    fn set_tool(&mut self, tool: &ToolCloud) -> Result<()> {
        self.embedding = Some(self.embed(tool)?);
        Ok(())
    }

    fn predict(&mut self, state: &[f32], action: &[f32], next_state: &mut [f32]) -> Result<()> {
        let kind = self.parts.kind;
        let sk = kind.state_kind();
        let (sd, bd) = (sk.state_dim(), sk.block_dim());
        let k = check_batch(kind.name(), sd, state, action, next_state)?;
        let embedding = self.embedding.ok_or_else(|| Error::NoTool {
            model: kind.name().to_string(),
        })?;
        let in_dim = kind.input_dim();
        if self.x.len() < k * in_dim {
            self.x.resize(k * in_dim, 0.0);
        }
        let (m, s) = (&self.parts.input_norm.mean, &self.parts.input_norm.std);
        for ((row, st), a) in self
            .x
            .chunks_exact_mut(in_dim)
            .zip(state.chunks_exact(sd))
            .zip(action.chunks_exact(ACTION_DIM))
        {
            let pose_at = sd - POSE_DIM;
            for j in 0..pose_at {
                row[j] = (st[j] - m[j]) / s[j];
            }
            let pose = self.parts.grasp_frame.features(&st[pose_at..]);
            for (j, &pj) in pose.iter().enumerate() {
                let c = pose_at + j;
                row[c] = (pj - m[c]) / s[c];
            }
            row[sd..sd + EMBEDDING_DIM].copy_from_slice(&embedding);
            for (j, &aj) in a.iter().enumerate() {
                let c = sd + EMBEDDING_DIM + j;
                row[c] = (aj - m[c]) / s[c];
            }
        }
        let y = self.stack.forward(&self.x[..k * in_dim], k);
        let out_dim = kind.output_dim();
        let (om, os) = (&self.parts.output_norm.mean, &self.parts.output_norm.std);
        let residual = kind.residual();
        let correct = self.parts.use_pose_correction && kind.has_pose_output();
        for (((yr, st), a), nx) in y
            .chunks_exact(out_dim)
            .zip(state.chunks_exact(sd))
            .zip(action.chunks_exact(ACTION_DIM))
            .zip(next_state.chunks_exact_mut(sd))
        {
            let pose_at = bd + WRENCH_DIM;
            for j in 0..pose_at {
                let o = yr[j] * os[j] + om[j];
                nx[j] = if residual { st[j] + o } else { o };
            }
            let pose = next_grasp_pose_vector6(&st[pose_at..], a);
            for j in 0..POSE_DIM {
                nx[pose_at + j] = if correct {
                    pose[j] + yr[pose_at + j] * os[pose_at + j] + om[pose_at + j]
                } else {
                    pose[j]
                };
            }
        }
        Ok(())
    }
}
