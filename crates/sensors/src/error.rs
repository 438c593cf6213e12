//! The error type of `membrane-sensors`.

/// Errors of the sensor layer: malformed frames, driver failures, bad recordings.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A buffer's length does not match the image size it claims.
    #[error("{what}: expected {expected} values, got {got}")]
    SizeMismatch {
        /// What was being built or read (a frame id, a channel).
        what: String,
        /// Expected number of values.
        expected: usize,
        /// Number of values found.
        got: usize,
    },
    /// Two inputs that must have the same shape do not.
    #[error(
        "{what}: shape {got_width}x{got_height} does not match {expected_width}x{expected_height}"
    )]
    ShapeMismatch {
        /// What was compared.
        what: String,
        /// Expected width in pixels.
        expected_width: usize,
        /// Expected height in pixels.
        expected_height: usize,
        /// Width found.
        got_width: usize,
        /// Height found.
        got_height: usize,
    },
    /// A parameter or configuration value is out of its valid range.
    #[error("invalid {field}: {reason}")]
    InvalidParameter {
        /// The field or parameter name.
        field: String,
        /// Why it is invalid.
        reason: String,
    },
    /// A frame has no valid pixels where some were needed.
    #[error("frame {frame_id}: {reason}")]
    InvalidFrame {
        /// The frame id.
        frame_id: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An I/O error, with the path or address it happened on.
    #[error("{context}: {source}")]
    Io {
        /// The path, address or operation.
        context: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A device or backend stopped delivering data.
    #[error("{device}: {reason}")]
    Device {
        /// The device (address, frame id or backend name).
        device: String,
        /// What happened.
        reason: String,
    },
    /// A backend has no more data (the end of a replayed recording).
    #[error("{source_name}: end of stream")]
    EndOfStream {
        /// The recording or channel that ended.
        source_name: String,
    },
    /// A recording (MCAP file) is malformed, truncated or exceeds a reading limit.
    #[error("{path}: at byte offset {offset}: {reason}")]
    Recording {
        /// The file (or the name given to an in-memory recording).
        path: String,
        /// Byte offset in the file of the record where the problem was found.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// A recorded message could not be decoded into its typed value.
    #[error("channel {channel}, message {index}: {reason}")]
    Decode {
        /// The channel's topic.
        channel: String,
        /// Index of the message within its channel, from 0.
        index: u64,
        /// What is wrong with it.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
