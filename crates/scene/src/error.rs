//! The error type of `membrane-scene`.

/// Errors while loading or querying the scene.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A URDF, mesh or config file could not be read or parsed.
    #[error("{path}: {reason}")]
    Load {
        /// The file.
        path: String,
        /// What went wrong, naming the element where known.
        reason: String,
    },
    /// An element of a URDF file is missing, malformed or out of range.
    #[error("{path}:{line}: <{element}>: {reason}")]
    Element {
        /// The file.
        path: String,
        /// The element, with its namespace prefix (`membrane:tool`, `joint name="x"`).
        element: String,
        /// Line of the element in the file (1-based; 0 where unknown).
        line: u32,
        /// What is wrong, with the accepted names or range where there is a choice.
        reason: String,
    },
    /// A tool name that is not in the catalogue.
    #[error("unknown tool {name:?}; known tools: {known}")]
    UnknownTool {
        /// The requested name.
        name: String,
        /// The known names, comma separated.
        known: String,
    },
    /// A parameter is out of its valid range.
    #[error("invalid {field}: {reason}")]
    InvalidParameter {
        /// The field.
        field: String,
        /// Why.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
