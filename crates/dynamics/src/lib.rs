//! Learned membrane dynamics and its baselines (the paper's appendix A.2 and A.5).
//!
//! - [`pointnet`]: the tool embedding, a PointNet classifier pre-trained on ModelNet40 ([`off`])
//!   or on seeded procedural shapes ([`shapes`]), whose last layer is replaced by a 10-d linear
//!   layer; only that layer is trained with the dynamics.
//! - [`LearnedDynamics`]: the membrane dynamics MLP 44 -> 200 -> 200 -> 30, the bias-free
//!   linear latent dynamics 44 -> 24 and the object-pose dynamics 29 -> 200 -> 200 -> 15.
//! - [`FixedModel`], [`JacobianModel`]: the analytic baselines over the robot action model.
//! - [`DynamicsModel`]: the one batched interface the controller calls (K samples in,
//!   caller-owned buffers out, no allocation once warm).
//! - [`train`]: training with normalisation, 80/20 split, best validation weights, early
//!   stopping, optional multi-step loss; [`eval`]: one-step and horizon errors.
//! - [`checkpoint`]: safetensors + JSON config, loadable from PyTorch.
//!
//! State layouts (f32, one row per sample): latent models `[latent 15 | tool pose 3 | wrench 6 |
//! grasp pose 6]` (30), object-pose models `[y, z, theta | wrench 6 | grasp pose 6]` (15). Actions
//! `[grasp width, dy, dz, dphi]`. Grasp poses are position + axis-angle in the world frame.

pub mod checkpoint;
pub mod codec;
pub mod config;
pub mod data;
pub mod ensemble;
pub mod error;
pub mod eval;
pub(crate) mod kernels;
pub mod learned;
pub mod model;
pub(crate) mod nn;
pub mod norm;
pub mod object_pose;
pub mod off;
pub mod pointnet;
pub mod robot_model;
pub mod shapes;
pub mod train;

pub use codec::{AutoencoderCodec, LatentCodec, LinearCodec};
pub use config::{LearningConfig, LossWeights, TrainConfig};
pub use data::{ToolCloud, Transitions};
pub use ensemble::EnsembleDynamics;
pub use error::{Error, Result};
pub use learned::{LearnedDynamics, LearnedKind};
pub use model::{DynamicsModel, FixedModel, JacobianModel, StateKind};
pub use pointnet::{PointNet, PointNetConfig};

/// Tactile latent size.
pub const LATENT_DIM: usize = 15;
/// Wrench size `[fx, fy, fz, tx, ty, tz]`.
pub const WRENCH_DIM: usize = 6;
/// Grasp pose size (position + axis-angle).
pub const POSE_DIM: usize = 6;
/// Tool embedding size.
pub const EMBEDDING_DIM: usize = 10;
/// Action size `[grasp width, dy, dz, dphi]`.
pub const ACTION_DIM: usize = 4;
/// In-hand tool pose size `(y, z, theta)`.
pub const TOOL_POSE_DIM: usize = 3;
/// Membrane dynamics input: latent + tool pose + wrench + grasp pose + embedding + action = 44.
pub const INPUT_DIM: usize =
    LATENT_DIM + TOOL_POSE_DIM + WRENCH_DIM + POSE_DIM + EMBEDDING_DIM + ACTION_DIM;
/// Membrane dynamics output: next latent + tool pose + wrench + grasp pose = 30.
pub const OUTPUT_DIM: usize = LATENT_DIM + TOOL_POSE_DIM + WRENCH_DIM + POSE_DIM;
/// Pooled deformation maps of both bubbles, `[side][row 0..20][col 0..25]`.
pub const MAP_LEN: usize = 2 * 20 * 25;
