//! The error type of `membrane-observation`.
//!
//! Variants raised per estimate (`NoImprint`, `TooFewPoints`, `InvalidInput`, `ShapeMismatch`,
//! `Diverged`) carry only copyable fields, so a degenerate state in the controller's hot loop
//! costs no allocation.

/// Errors of the observation model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// No pixel of either membrane is deformed by at least the imprint threshold.
    #[error(
        "no imprint: largest finite deformation {max_deformation_m:?} m is below the threshold {min_deformation_m} m"
    )]
    NoImprint {
        /// Largest finite deformation over both maps, `None` when no pixel is finite.
        max_deformation_m: Option<f64>,
        /// The threshold it had to reach.
        min_deformation_m: f64,
    },
    /// The imprint had too few points left after filtering to register a tool.
    #[error("imprint too small: {got} points after filtering, need at least {needed}")]
    TooFewPoints {
        /// Points left.
        got: usize,
        /// Points needed.
        needed: usize,
    },
    /// A deformation map does not have the size the model was built for.
    #[error(
        "{what}: shape {got_width}x{got_height} does not match {expected_width}x{expected_height}"
    )]
    ShapeMismatch {
        /// Which input.
        what: &'static str,
        /// Expected width in pixels.
        expected_width: usize,
        /// Expected height in pixels.
        expected_height: usize,
        /// Width found.
        got_width: usize,
        /// Height found.
        got_height: usize,
    },
    /// A scalar input of an estimate is not usable (NaN width, zero plane normal, ...).
    #[error("invalid input {field}: {reason}")]
    InvalidInput {
        /// The field.
        field: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// A configuration value is out of range.
    #[error("invalid {field}: {reason}")]
    InvalidParameter {
        /// The field.
        field: String,
        /// Why.
        reason: String,
    },
    /// A settings file that cannot be read, parsed or validated.
    #[error("{origin}: {reason}")]
    Config {
        /// The file (or other source) of the settings.
        origin: String,
        /// What is wrong, naming the table and key.
        reason: String,
    },
    /// A tool shape that the closest-point queries do not support.
    #[error("tool {tool:?}: unsupported shape {shape_type}")]
    UnsupportedShape {
        /// The tool's name.
        tool: String,
        /// parry's name of the shape type.
        shape_type: String,
    },
    /// A point set or tool with nothing to register against.
    #[error("{what} is empty")]
    Empty {
        /// What is empty.
        what: &'static str,
    },
    /// ICP produced a non-finite pose (only possible with non-finite inputs that slipped past
    /// the checks; reported instead of returning NaN).
    #[error("registration diverged after {iterations} iterations")]
    Diverged {
        /// Iterations run.
        iterations: usize,
    },
    /// Registration ended with fewer source points within the correspondence distance of the
    /// target than a pose needs: the result would only be the initial guess.
    #[error(
        "registration found {inliers} of {points} points within {max_correspondence_m} m of the model, need at least 3"
    )]
    NoCorrespondence {
        /// Points paired with the target.
        inliers: usize,
        /// Source points.
        points: usize,
        /// The correspondence distance, m.
        max_correspondence_m: f64,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
