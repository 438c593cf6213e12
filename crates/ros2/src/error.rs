//! The error type of `membrane-ros2`.

/// Errors of the ROS 2 backend: configuration, names, the Zenoh session, received data.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration file or option is invalid.
    #[error("{source_name}: {field}: {reason}")]
    Config {
        /// The file (or option) the value came from.
        source_name: String,
        /// The field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A topic name cannot be used.
    #[error("topic {topic:?} {reason}")]
    TopicName {
        /// The name.
        topic: String,
        /// What is wrong.
        reason: String,
    },
    /// A message type has no usable description.
    #[error("type {type_name}: {reason}")]
    TypeDescription {
        /// The type.
        type_name: String,
        /// What is wrong.
        reason: String,
    },
    /// A sample's attachment is not rmw_zenoh's layout.
    #[error("attachment: {reason}")]
    Attachment {
        /// What is wrong.
        reason: String,
    },
    /// A liveliness token is not rmw_zenoh's layout.
    #[error("liveliness token {token:?}: {reason}")]
    Liveliness {
        /// The token's key expression.
        token: String,
        /// What is wrong.
        reason: String,
    },
    /// A Zenoh operation failed.
    #[error("zenoh: {what}: {reason}")]
    Zenoh {
        /// What was attempted (with the key expression or endpoint).
        what: String,
        /// Zenoh's message.
        reason: String,
    },
    /// A received sample could not be used.
    #[error("topic {topic}: {reason}")]
    Sample {
        /// The topic.
        topic: String,
        /// What is wrong.
        reason: String,
    },
    /// An I/O error with the path it happened on.
    #[error("{context}: {source}")]
    Io {
        /// Path or operation.
        context: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An error of the core or sensor layer (a frame that does not validate, a recording).
    #[error(transparent)]
    Core(#[from] membrane_core::Error),
}

impl Error {
    /// A [`Error::Zenoh`] from any displayable zenoh error.
    pub(crate) fn zenoh(what: impl Into<String>, e: impl std::fmt::Display) -> Self {
        Self::Zenoh {
            what: what.into(),
            reason: e.to_string(),
        }
    }
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
