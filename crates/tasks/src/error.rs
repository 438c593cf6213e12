//! The error type of `membrane-tasks`.

use std::path::PathBuf;

/// Errors of the tasks crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A task configuration file could not be read or parsed, or holds an unknown key or a
    /// value out of range.
    #[error("{}: {reason}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the key.
        reason: String,
    },
    /// A drawing path cannot be read or drawn (`membrane_tasks::path`).
    #[error("{path}: {element} {reason}")]
    Path {
        /// The path's source: an SVG file, a built-in's name.
        path: String,
        /// The element at fault (`<circle id="c1">`, `<line> #3`, `built-in square`).
        element: String,
        /// What is wrong.
        reason: String,
    },
    /// A parameter given in code is out of range.
    #[error("invalid {field}: {reason}")]
    InvalidParameter {
        /// The parameter.
        field: String,
        /// Why.
        reason: String,
    },
    /// A mask or batch buffer does not have the expected size.
    #[error("{what}: expected {expected} values, got {got}")]
    SizeMismatch {
        /// Which input.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length found.
        got: usize,
    },
    /// The tool is of the wrong kind for the task, or lacks what the task needs.
    #[error("tool {tool}: {reason}")]
    Tool {
        /// Tool name.
        tool: String,
        /// Why it cannot be used.
        reason: String,
    },
    /// The episode cannot go on (set-up failed, the tool was lost during set-up, ...).
    #[error("episode: {reason}")]
    Episode {
        /// Why.
        reason: String,
    },
    /// A sensor, the robot or the tool feeder failed.
    #[error("hardware: {0}")]
    Hardware(#[from] membrane_core::Error),
    /// The observation model failed in a way the episode cannot work around.
    #[error("observation: {0}")]
    Observation(#[from] membrane_observation::Error),
    /// The scene (tool or surface files) could not be loaded.
    #[error("scene: {0}")]
    Scene(#[from] membrane_scene::Error),
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
