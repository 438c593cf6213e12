//! The error type of `membrane-sim`.

/// Errors of the simulator: bad presets, bad requests, failed solves.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A preset or config file could not be read or parsed.
    #[error("{path}: {reason}")]
    Config {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A parameter is out of its valid range.
    #[error("invalid {field}: {reason}")]
    InvalidParameter {
        /// The parameter.
        field: String,
        /// Why it is invalid.
        reason: String,
    },
    /// The world's state cannot serve the request (for example no tool is grasped).
    #[error("{operation}: {reason}")]
    State {
        /// What was asked.
        operation: String,
        /// Why it cannot be done.
        reason: String,
    },
    /// A scene description (tool, surface, gripper URDF) could not be loaded or built.
    #[error(transparent)]
    Scene(#[from] membrane_scene::Error),
    /// The shared world's lock was poisoned by a panic in another handle.
    #[error("the simulated world's lock is poisoned")]
    Poisoned,
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<Error> for membrane_core::Error {
    fn from(e: Error) -> Self {
        membrane_core::Error::Device {
            device: "membrane-sim".to_owned(),
            reason: e.to_string(),
        }
    }
}
