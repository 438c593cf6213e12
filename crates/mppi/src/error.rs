//! The crate's error type.

use std::error::Error as StdError;

/// Everything that can go wrong when configuring or running the controller.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MppiError {
    /// A buffer or matrix has the wrong number of values.
    #[error("{what} has {got} values, expected {expected}")]
    Shape {
        /// What was checked (`"noise_mu"`, `"state"`, ...).
        what: &'static str,
        /// The number of values required.
        expected: usize,
        /// The number of values given.
        got: usize,
    },
    /// A scalar parameter is outside its valid range.
    #[error("{name} must be {requirement}, got {value}")]
    InvalidParameter {
        /// The parameter's name, as in [`MppiConfig`](crate::MppiConfig).
        name: &'static str,
        /// The valid range, in words.
        requirement: &'static str,
        /// The value given.
        value: f64,
    },
    /// The noise covariance is not symmetric.
    #[error(
        "noise covariance is not symmetric: entry ({row}, {col}) is {value}, its mirror is {mirror}"
    )]
    NotSymmetric {
        /// Row of the offending entry.
        row: usize,
        /// Column of the offending entry.
        col: usize,
        /// The entry at (`row`, `col`).
        value: f64,
        /// The entry at (`col`, `row`).
        mirror: f64,
    },
    /// The noise covariance is not positive definite.
    #[error("noise covariance is not positive definite: cholesky pivot {index} is {pivot}")]
    NotPositiveDefinite {
        /// Index of the failing pivot.
        index: usize,
        /// The value under the square root (not positive, or not finite).
        pivot: f64,
    },
    /// A lower bound is above its upper bound (or one of them is NaN).
    #[error("bounds of dimension {dim} are invalid: min {min}, max {max}")]
    InvalidBounds {
        /// The action dimension.
        dim: usize,
        /// The lower bound.
        min: f64,
        /// The upper bound.
        max: f64,
    },
    /// Every sampled trajectory had a non-finite cost, so no weighting exists.
    #[error("all {num_samples} sample costs are non-finite")]
    NonFiniteCosts {
        /// The number of samples K.
        num_samples: usize,
    },
    /// The dynamics or a cost model failed.
    #[error("model failed: {source}")]
    Model {
        /// The model's own error.
        #[source]
        source: Box<dyn StdError + Send + Sync>,
    },
}

impl MppiError {
    /// Wraps a model's own error, for use in [`Dynamics`](crate::Dynamics) and cost
    /// implementations: `net.forward(x).map_err(MppiError::model)?`.
    pub fn model(source: impl Into<Box<dyn StdError + Send + Sync>>) -> Self {
        Self::Model {
            source: source.into(),
        }
    }
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, MppiError>;
