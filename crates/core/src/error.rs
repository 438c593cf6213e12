//! The error type of `membrane-core`, which the hardware traits return (so drivers and replays in
//! `membrane-sensors` use it too).

/// Errors of the core and the sensor layer: malformed frames, driver failures, bad recordings.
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
    /// Bytes from a device or file that break its protocol (bad header, unknown command).
    #[error("{what}: {reason}")]
    Protocol {
        /// What was being decoded, with the address or path it came from.
        what: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A device flagged its data as faulty (for Net F/T: a non-zero RDT status word).
    #[error("{device}: status word 0x{status:08x} (latched: {latched})")]
    DeviceStatus {
        /// The device's address or name.
        device: String,
        /// The status word the device sent (or, when latched, the OR of all seen since cleared).
        status: u32,
        /// Whether this is the driver's latched status, which persists until cleared.
        latched: bool,
    },
    /// A device did not answer in time.
    #[error("{device}: no {waiting_for} within {after_ms} ms")]
    Timeout {
        /// The device's address or name.
        device: String,
        /// What was awaited.
        waiting_for: String,
        /// How long was waited, milliseconds.
        after_ms: u64,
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
