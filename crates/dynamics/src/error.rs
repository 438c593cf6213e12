//! The crate's error type.

/// Everything that can go wrong in membrane-dynamics.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A batch buffer has the wrong length for the batch contract of [`crate::DynamicsModel`].
    #[error("batch contract of model {model:?}: {buffer} has {got} values, expected {expected}")]
    BatchShape {
        /// The model that was called.
        model: String,
        /// Which buffer (`state`, `action`, `next_state`).
        buffer: &'static str,
        /// Expected number of f32 values.
        expected: usize,
        /// Number of f32 values given.
        got: usize,
    },
    /// A model that needs a tool embedding was queried before [`crate::DynamicsModel::set_tool`].
    #[error("model {model:?} has no tool: call set_tool once per episode before predict")]
    NoTool {
        /// The model that was called.
        model: String,
    },
    /// A tool point cloud is empty or holds non-finite coordinates.
    #[error("tool point cloud {tool:?}: {reason}")]
    ToolCloud {
        /// Name of the tool (or `"<unnamed>"`).
        tool: String,
        /// What is wrong.
        reason: String,
    },
    /// A candle operation failed.
    #[error("tensor operation failed while {context}: {source}")]
    Candle {
        /// What the crate was doing.
        context: String,
        /// The candle error.
        #[source]
        source: candle_core::Error,
    },
    /// A checkpoint file cannot be read, is truncated or does not match the architecture.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong (names the tensor or field).
        reason: String,
    },
    /// A malformed OFF mesh file.
    #[error("OFF file {path}, line {line}: {reason}")]
    Off {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A data set (transitions or shapes) is inconsistent.
    #[error("data set: {reason}")]
    Dataset {
        /// What is wrong.
        reason: String,
    },
    /// A configuration file or value is invalid.
    #[error("config {source_name}: {reason}")]
    Config {
        /// The file, or `"<inline>"` for configs built in code.
        source_name: String,
        /// What is wrong (names the field).
        reason: String,
    },
    /// An I/O error on a named file.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Attaches a context to candle errors.
pub(crate) trait CandleContext<T> {
    /// Maps a candle error into [`Error::Candle`] with `context`.
    fn ctx(self, context: &str) -> Result<T>;
}

impl<T> CandleContext<T> for candle_core::Result<T> {
    fn ctx(self, context: &str) -> Result<T> {
        self.map_err(|source| Error::Candle {
            context: context.to_string(),
            source,
        })
    }
}
