//! The tactile autoencoder of the membrane dynamics (the paper's appendix A.2 "Tactile Encoder" /
//! "Tactile Decoder"): both bubbles' pooled deformation maps (2 x 20 x 25) to a 15-d latent and
//! back, one latent shared by all tasks.
//!
//! - [`Architecture`] / [`Autoencoder`]: the candle model (encoder: 3 conv 5x5 + batch norm +
//!   ReLU, then a linear layer to the latent; decoder: a linear layer + batch norm + ReLU, a
//!   transposed conv + batch norm + ReLU, and a last transposed conv with a plain linear output).
//! - [`ops`] / [`kernels`]: the convolutions as im2col + GEMM kernels behind candle's custom-op
//!   interface, with their own backward (candle's CPU transposed convolution is a direct loop).
//! - [`train()`]: training on in-memory maps (MSE, Adam, seeded 80/20 split, early stopping,
//!   best validation weights kept, per-epoch CSV; the training job draws the loss curve).
//! - [`Codec`]: batched allocation-free inference on pre-extracted weights with batch norm folded
//!   in (`decode_into` K latents, `encode_into` K maps).
//! - [`checkpoint`]: safetensors weights with PyTorch's key names plus a JSON config.
//! - [`synthetic`]: a seeded generator of smooth imprint maps for tests and benches.
//!
//! Map layout everywhere: `[sample][side 0..2][row 0..20][col 0..25]`, side 0 the left bubble,
//! values in metres (the deformation maps of `membrane-core`'s state assembler, pooled 7x7 from
//! the 175 x 140 crop).

pub mod checkpoint;
mod codec;
pub mod kernels;
mod model;
pub mod ops;
pub mod synthetic;
mod train;

pub use checkpoint::{CheckpointConfig, Normalisation, TrainingProvenance};
pub use codec::{Codec, Workspace};
pub use model::{Architecture, Autoencoder, Decoder, Encoder};
pub use train::{
    EpochMetrics, TrainConfig, TrainProgress, TrainReport, fine_tune_with_progress, train,
    train_with_progress,
};

/// Both bubbles.
pub const MAP_SIDES: usize = 2;
/// Rows of a pooled map (140 / 7).
pub const MAP_ROWS: usize = 20;
/// Columns of a pooled map (175 / 7).
pub const MAP_COLS: usize = 25;
/// Floats of one sample's maps (2 x 20 x 25).
pub const MAP_LEN: usize = MAP_SIDES * MAP_ROWS * MAP_COLS;
/// The paper's latent size.
pub const LATENT_DIM: usize = 15;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LatentError {
    /// A convolution's sizes do not fit together.
    #[error("inconsistent convolution geometry: {reason}")]
    Geometry {
        /// What does not fit.
        reason: String,
    },
    /// An architecture that cannot be built.
    #[error("invalid architecture: {reason}")]
    Architecture {
        /// What is wrong.
        reason: String,
    },
    /// A buffer or data array of the wrong length.
    #[error("{what}: length {len} is not {expected}")]
    Length {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The length it needs (or the multiple it must be of).
        expected: String,
    },
    /// Outside data that is not finite.
    #[error("{what}: value {value} at index {index} is not finite")]
    NonFinite {
        /// Which data.
        what: &'static str,
        /// Flat index of the first bad value.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A bad training setting.
    #[error("invalid training config: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A file that could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// A checkpoint that does not match what it claims or what was asked for.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong (missing or extra tensor, shape, dtype, config).
        reason: String,
    },
    /// An error from candle.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// Checks that outside data is finite.
pub(crate) fn check_finite(what: &'static str, data: &[f32]) -> Result<(), LatentError> {
    match data.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(LatentError::NonFinite {
            what,
            index,
            value: data[index],
        }),
        None => Ok(()),
    }
}
