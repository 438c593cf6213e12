//! A validating MCAP reader that never aborts on bad input.
//!
//! The `mcap` crate trusts a chunk header's `uncompressed_size` and allocates it before
//! decompressing, so one corrupt header can abort the process. This reader walks the
//! records itself: it checks the magic, every opcode, every length against the bytes left in the
//! file and against [`ReadLimits`], the compression name, the claimed uncompressed size against
//! an absolute bound and the compressed size (zstd and lz4 cannot expand beyond a fixed ratio),
//! then decompresses into a buffer of exactly that size and checks the CRC. Records inside a
//! chunk are parsed from that buffer with bounds checks on every field.
//!
//! A truncated file (a recorder killed mid-way) yields every complete message, then one
//! [`Error::Recording`] naming the file and the byte offset of the incomplete record; the iterator
//! ends after the first error.

use crate::error::{Error, Result};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Cursor, Read};
use std::path::Path;
use std::sync::Arc;

/// The 8 bytes that open and close every MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// MCAP record opcodes (spec v0).
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const DATA_END: u8 = 0x0F;
}

/// Bounds the reader enforces before allocating anything a file asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadLimits {
    /// Largest record body accepted, bytes (a chunk's compressed body counts).
    pub max_record_bytes: u64,
    /// Largest uncompressed chunk accepted, bytes.
    pub max_chunk_uncompressed_bytes: u64,
    /// Largest `uncompressed / compressed` ratio accepted for zstd chunks (zstd's RLE blocks
    /// reach about 32768; anything far beyond is a corrupt header).
    pub max_zstd_ratio: u64,
    /// Largest ratio accepted for lz4 chunks (lz4 cannot exceed about 255).
    pub max_lz4_ratio: u64,
}

impl Default for ReadLimits {
    fn default() -> Self {
        Self {
            max_record_bytes: 1 << 30,
            max_chunk_uncompressed_bytes: 256 << 20,
            max_zstd_ratio: 40_000,
            max_lz4_ratio: 300,
        }
    }
}

/// A schema record: how a channel's messages are laid out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// Schema id, unique in the file, never 0.
    pub id: u16,
    /// Schema name, e.g. `foxglove.RawImage` or `sensor_msgs/msg/Image`.
    pub name: String,
    /// Schema encoding, e.g. `jsonschema` or `ros2msg`.
    pub encoding: String,
    /// The schema text or bytes.
    pub data: Vec<u8>,
}

/// A channel record: a topic with its message encoding and schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    /// Channel id, unique in the file.
    pub id: u16,
    /// Topic name.
    pub topic: String,
    /// Message encoding, e.g. `json` or `cdr`.
    pub message_encoding: String,
    /// The channel's metadata.
    pub metadata: BTreeMap<String, String>,
    /// The schema, `None` for schemaless channels (schema id 0).
    pub schema: Option<Arc<Schema>>,
}

impl Channel {
    /// The schema's name, or the empty string for a schemaless channel.
    pub fn schema_name(&self) -> &str {
        self.schema.as_ref().map_or("", |s| s.name.as_str())
    }
}

/// One message of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    /// The channel the message was published on.
    pub channel: Arc<Channel>,
    /// The MCAP sequence number (our recorder stores the low 32 bits of the frame's `seq`).
    pub sequence: u32,
    /// Time the message was logged, nanoseconds (our recorder: the host stamp).
    pub log_time_ns: u64,
    /// Time the message was published, nanoseconds (our recorder: the sensor stamp).
    pub publish_time_ns: u64,
    /// The encoded message.
    pub data: Vec<u8>,
}

/// A decompressed chunk being walked.
struct OpenChunk {
    /// File offset of the chunk record.
    file_offset: u64,
    records: Vec<u8>,
    pos: usize,
}

/// Streams the messages of an MCAP file, validating every record first.
///
/// Iterating yields `Ok` messages in file order, then at most one `Err` (truncated or corrupt
/// file), then ends. Schemas and channels are collected on the way; [`McapReader::channels`]
/// lists those seen so far.
///
/// ```
/// use membrane_sensors::record::McapReader;
///
/// let err = McapReader::from_bytes("bad.mcap", b"not an mcap file".to_vec())
///     .next()
///     .unwrap()
///     .unwrap_err();
/// assert!(err.to_string().contains("bad.mcap"));
/// ```
pub struct McapReader<R> {
    src: R,
    name: String,
    limits: ReadLimits,
    /// Offset of the next unread byte of `src`.
    offset: u64,
    len: u64,
    started: bool,
    done: bool,
    /// Whether the data section has ended (a DataEnd or Footer record was read).
    data_ended: bool,
    chunk: Option<OpenChunk>,
    schemas: HashMap<u16, Arc<Schema>>,
    channels: BTreeMap<u16, Arc<Channel>>,
    queued: VecDeque<RecordedMessage>,
}

impl McapReader<BufReader<File>> {
    /// Opens a file with the default [`ReadLimits`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with_limits(path, ReadLimits::default())
    }

    /// Opens a file with the given limits.
    pub fn open_with_limits(path: impl AsRef<Path>, limits: ReadLimits) -> Result<Self> {
        let path = path.as_ref();
        let io = |source| Error::Io {
            context: path.display().to_string(),
            source,
        };
        let file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        Ok(Self::from_reader(
            path.display().to_string(),
            BufReader::with_capacity(1 << 16, file),
            len,
            limits,
        ))
    }
}

impl McapReader<Cursor<Vec<u8>>> {
    /// Reads an in-memory recording; `name` appears in errors.
    pub fn from_bytes(name: impl Into<String>, bytes: Vec<u8>) -> Self {
        let len = bytes.len() as u64;
        Self::from_reader(name, Cursor::new(bytes), len, ReadLimits::default())
    }
}

impl<R: Read> McapReader<R> {
    /// Reads `len` bytes of MCAP from `src`; `name` appears in errors.
    pub fn from_reader(name: impl Into<String>, src: R, len: u64, limits: ReadLimits) -> Self {
        Self {
            src,
            name: name.into(),
            limits,
            offset: 0,
            len,
            started: false,
            done: false,
            data_ended: false,
            chunk: None,
            schemas: HashMap::new(),
            channels: BTreeMap::new(),
            queued: VecDeque::new(),
        }
    }

    /// The name used in errors (the path for files).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The channels seen so far, by id.
    pub fn channels(&self) -> impl Iterator<Item = &Arc<Channel>> {
        self.channels.values()
    }

    fn err(&self, offset: u64, reason: impl Into<String>) -> Error {
        Error::Recording {
            path: self.name.clone(),
            offset,
            reason: reason.into(),
        }
    }

    fn read_exact_at(&mut self, buf: &mut [u8]) -> Result<()> {
        let at = self.offset;
        self.src
            .read_exact(buf)
            .map_err(|e| self.err(at, format!("read failed: {e}")))?;
        self.offset += buf.len() as u64;
        Ok(())
    }

    /// Reads the next top-level record; `None` at a clean end of file.
    fn next_record(&mut self) -> Result<Option<(u64, u8, Vec<u8>)>> {
        let at = self.offset;
        let left = self.len - self.offset;
        if left == 0 {
            return Ok(None);
        }
        if left < 9 {
            return Err(self.err(
                at,
                format!("truncated: {left} bytes left, a record header needs 9"),
            ));
        }
        let mut head = [0u8; 9];
        self.read_exact_at(&mut head)?;
        let opcode = head[0];
        let body_len = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
        if opcode == 0 {
            return Err(self.err(at, "invalid record opcode 0x00"));
        }
        let left = self.len - self.offset;
        if body_len > left {
            return Err(self.err(
                at,
                format!(
                    "truncated: record opcode 0x{opcode:02x} claims {body_len} bytes, {left} left in the file"
                ),
            ));
        }
        if body_len > self.limits.max_record_bytes {
            return Err(self.err(
                at,
                format!(
                    "record opcode 0x{opcode:02x} of {body_len} bytes exceeds the limit of {}",
                    self.limits.max_record_bytes
                ),
            ));
        }
        let mut body = vec![0u8; body_len as usize];
        self.read_exact_at(&mut body)?;
        Ok(Some((at, opcode, body)))
    }

    fn start(&mut self) -> Result<()> {
        self.started = true;
        if self.len < MAGIC.len() as u64 {
            return Err(self.err(0, format!("file of {} bytes is too short", self.len)));
        }
        let mut magic = [0u8; 8];
        self.read_exact_at(&mut magic)?;
        if &magic != MAGIC {
            return Err(self.err(0, "missing MCAP magic"));
        }
        match self.next_record()? {
            Some((_, op::HEADER, body)) => {
                let mut p = Parser::new(&body);
                p.string("header profile").map_err(|r| self.err(8, r))?;
                p.string("header library").map_err(|r| self.err(8, r))?;
                Ok(())
            }
            Some((at, opcode, _)) => Err(self.err(
                at,
                format!("first record has opcode 0x{opcode:02x}, expected a header (0x01)"),
            )),
            None => Err(self.err(8, "truncated: no header record")),
        }
    }

    fn add_schema(&mut self, body: &[u8]) -> std::result::Result<(), String> {
        let mut p = Parser::new(body);
        let id = p.u16("schema id")?;
        let name = p.string("schema name")?;
        let encoding = p.string("schema encoding")?;
        let data = p.bytes_u32("schema data")?.to_vec();
        if id == 0 {
            return Err("schema id 0 is reserved".to_owned());
        }
        let schema = Schema {
            id,
            name,
            encoding,
            data,
        };
        match self.schemas.get(&id) {
            Some(old) if **old != schema => Err(format!("conflicting schema records for id {id}")),
            Some(_) => Ok(()),
            None => {
                self.schemas.insert(id, Arc::new(schema));
                Ok(())
            }
        }
    }

    fn add_channel(&mut self, body: &[u8]) -> std::result::Result<(), String> {
        let mut p = Parser::new(body);
        let id = p.u16("channel id")?;
        let schema_id = p.u16("channel schema id")?;
        let topic = p.string("channel topic")?;
        let message_encoding = p.string("channel message encoding")?;
        let metadata = p.map("channel metadata")?;
        let schema = match schema_id {
            0 => None,
            id => Some(
                self.schemas
                    .get(&id)
                    .cloned()
                    .ok_or_else(|| format!("channel {topic} refers to unknown schema id {id}"))?,
            ),
        };
        let channel = Channel {
            id,
            topic,
            message_encoding,
            metadata,
            schema,
        };
        match self.channels.get(&id) {
            Some(old) if **old != channel => {
                Err(format!("conflicting channel records for id {id}"))
            }
            Some(_) => Ok(()),
            None => {
                self.channels.insert(id, Arc::new(channel));
                Ok(())
            }
        }
    }

    fn parse_message(&self, body: &[u8]) -> std::result::Result<RecordedMessage, String> {
        let mut p = Parser::new(body);
        let channel_id = p.u16("message channel id")?;
        let sequence = p.u32("message sequence")?;
        let log_time_ns = p.u64("message log time")?;
        let publish_time_ns = p.u64("message publish time")?;
        let channel = self
            .channels
            .get(&channel_id)
            .cloned()
            .ok_or_else(|| format!("message on unknown channel id {channel_id}"))?;
        Ok(RecordedMessage {
            channel,
            sequence,
            log_time_ns,
            publish_time_ns,
            data: p.rest().to_vec(),
        })
    }

    /// Validates a chunk record and decompresses its records.
    fn open_chunk(&self, at: u64, body: &[u8]) -> std::result::Result<OpenChunk, String> {
        let mut p = Parser::new(body);
        let _start = p.u64("chunk start time")?;
        let _end = p.u64("chunk end time")?;
        let uncompressed_size = p.u64("chunk uncompressed size")?;
        let uncompressed_crc = p.u32("chunk uncompressed crc")?;
        let compression = p.string("chunk compression")?;
        let compressed_size = p.u64("chunk records length")?;
        let compressed = p.take(compressed_size, "chunk records")?;
        let limits = &self.limits;
        if uncompressed_size > limits.max_chunk_uncompressed_bytes {
            return Err(format!(
                "chunk claims {uncompressed_size} uncompressed bytes, over the limit of {}",
                limits.max_chunk_uncompressed_bytes
            ));
        }
        let ratio_ok = |max_ratio: u64| {
            uncompressed_size
                <= compressed_size
                    .saturating_mul(max_ratio)
                    .saturating_add(1024)
        };
        let records = match compression.as_str() {
            "" => {
                if uncompressed_size != compressed_size {
                    return Err(format!(
                        "uncompressed chunk claims {uncompressed_size} bytes but holds {compressed_size}"
                    ));
                }
                compressed.to_vec()
            }
            "zstd" => {
                if !ratio_ok(limits.max_zstd_ratio) {
                    return Err(format!(
                        "zstd chunk claims {uncompressed_size} bytes from {compressed_size} compressed: impossible ratio"
                    ));
                }
                let out = zstd::bulk::decompress(compressed, uncompressed_size as usize)
                    .map_err(|e| format!("zstd chunk does not decompress: {e}"))?;
                if out.len() as u64 != uncompressed_size {
                    return Err(format!(
                        "zstd chunk decompressed to {} bytes, header claims {uncompressed_size}",
                        out.len()
                    ));
                }
                out
            }
            "lz4" => {
                if !ratio_ok(limits.max_lz4_ratio) {
                    return Err(format!(
                        "lz4 chunk claims {uncompressed_size} bytes from {compressed_size} compressed: impossible ratio"
                    ));
                }
                let decoder = lz4::Decoder::new(compressed)
                    .map_err(|e| format!("lz4 chunk does not decompress: {e}"))?;
                let mut out = Vec::with_capacity(uncompressed_size as usize);
                decoder
                    .take(uncompressed_size.saturating_add(1))
                    .read_to_end(&mut out)
                    .map_err(|e| format!("lz4 chunk does not decompress: {e}"))?;
                if out.len() as u64 != uncompressed_size {
                    return Err(format!(
                        "lz4 chunk decompressed to {} bytes or more, header claims {uncompressed_size}",
                        out.len()
                    ));
                }
                out
            }
            other => return Err(format!("unsupported chunk compression {other:?}")),
        };
        if uncompressed_crc != 0 {
            let crc = crc32fast::hash(&records);
            if crc != uncompressed_crc {
                return Err(format!(
                    "chunk crc mismatch: header 0x{uncompressed_crc:08x}, data 0x{crc:08x}"
                ));
            }
        }
        Ok(OpenChunk {
            file_offset: at,
            records,
            pos: 0,
        })
    }

    /// The next message of the open chunk, if any; closes the chunk at its end.
    fn next_in_chunk(&mut self) -> Result<Option<RecordedMessage>> {
        loop {
            let Some(chunk) = self.chunk.as_mut() else {
                return Ok(None);
            };
            let (file_offset, pos) = (chunk.file_offset, chunk.pos);
            if pos >= chunk.records.len() {
                self.chunk = None;
                return Ok(None);
            }
            let buf = &chunk.records[pos..];
            let parsed = if buf.len() < 9 {
                Err("truncated record header".to_owned())
            } else {
                let opcode = buf[0];
                let body_len = u64::from_le_bytes(buf[1..9].try_into().unwrap_or_default());
                if body_len > (buf.len() - 9) as u64 {
                    Err(format!("record claims {body_len} bytes past the chunk end"))
                } else {
                    let end = 9 + body_len as usize;
                    chunk.pos += end;
                    Ok((opcode, buf[9..end].to_vec()))
                }
            };
            let at_record = |reason: String| {
                format!("in the chunk, record at uncompressed offset {pos}: {reason}")
            };
            let (opcode, body) = parsed.map_err(|r| self.err(file_offset, at_record(r)))?;
            let result = match opcode {
                op::SCHEMA => self.add_schema(&body).map(|()| None),
                op::CHANNEL => self.add_channel(&body).map(|()| None),
                op::MESSAGE => self.parse_message(&body).map(Some),
                other => Err(format!("opcode 0x{other:02x} is not allowed in a chunk")),
            };
            match result {
                Ok(Some(msg)) => return Ok(Some(msg)),
                Ok(None) => continue,
                Err(reason) => return Err(self.err(file_offset, at_record(reason))),
            }
        }
    }

    /// Checks the summary section: records up to a footer, then the closing magic at the end.
    fn finish_file(&mut self) -> Result<()> {
        loop {
            match self.next_record()? {
                None => {
                    return Err(self.err(self.offset, "truncated: file ends without a footer"));
                }
                Some((at, op::FOOTER, body)) => {
                    if body.len() != 20 {
                        return Err(self.err(at, format!("footer of {} bytes, not 20", body.len())));
                    }
                    let at_magic = self.offset;
                    if self.len - self.offset != MAGIC.len() as u64 {
                        return Err(self.err(
                            at_magic,
                            format!(
                                "{} bytes after the footer, expected the 8-byte closing magic",
                                self.len - self.offset
                            ),
                        ));
                    }
                    let mut magic = [0u8; 8];
                    self.read_exact_at(&mut magic)?;
                    if &magic != MAGIC {
                        return Err(self.err(at_magic, "bad closing magic"));
                    }
                    return Ok(());
                }
                // Summary records (repeated schemas and channels, indexes, statistics) are
                // length-checked by `next_record` and otherwise not needed here.
                Some(_) => continue,
            }
        }
    }

    fn step(&mut self) -> Result<Option<RecordedMessage>> {
        if !self.started {
            self.start()?;
        }
        loop {
            if let Some(msg) = self.queued.pop_front() {
                return Ok(Some(msg));
            }
            if let Some(msg) = self.next_in_chunk()? {
                return Ok(Some(msg));
            }
            if self.data_ended {
                self.finish_file()?;
                return Ok(None);
            }
            let Some((at, opcode, body)) = self.next_record()? else {
                return Err(self.err(
                    self.offset,
                    "truncated: file ends without a data end record (recorder not finished)",
                ));
            };
            let result = match opcode {
                op::SCHEMA => self.add_schema(&body),
                op::CHANNEL => self.add_channel(&body),
                op::MESSAGE => self.parse_message(&body).map(|m| self.queued.push_back(m)),
                op::CHUNK => self.open_chunk(at, &body).map(|c| self.chunk = Some(c)),
                op::DATA_END => {
                    self.data_ended = true;
                    Ok(())
                }
                op::FOOTER => {
                    return Err(self.err(at, "footer before the data end record"));
                }
                op::HEADER => Err("second header record".to_owned()),
                // Indexes, attachments, metadata and unknown records are skipped, as the spec
                // asks of readers.
                _ => Ok(()),
            };
            result.map_err(|reason| self.err(at, reason))?;
        }
    }
}

impl<R: Read> Iterator for McapReader<R> {
    type Item = Result<RecordedMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.step() {
            Ok(Some(msg)) => Some(Ok(msg)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

/// Bounds-checked little-endian field reader over one record body.
struct Parser<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Parser<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    fn take(&mut self, n: u64, what: &str) -> std::result::Result<&'a [u8], String> {
        let left = self.buf.len() - self.pos;
        if n > left as u64 {
            return Err(format!(
                "{what}: needs {n} bytes, {left} left in the record"
            ));
        }
        let out = &self.buf[self.pos..self.pos + n as usize];
        self.pos += n as usize;
        Ok(out)
    }

    fn array<const N: usize>(&mut self, what: &str) -> std::result::Result<[u8; N], String> {
        let bytes = self.take(N as u64, what)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    fn u16(&mut self, what: &str) -> std::result::Result<u16, String> {
        self.array(what).map(u16::from_le_bytes)
    }

    fn u32(&mut self, what: &str) -> std::result::Result<u32, String> {
        self.array(what).map(u32::from_le_bytes)
    }

    fn u64(&mut self, what: &str) -> std::result::Result<u64, String> {
        self.array(what).map(u64::from_le_bytes)
    }

    fn bytes_u32(&mut self, what: &str) -> std::result::Result<&'a [u8], String> {
        let n = self.u32(what)?;
        self.take(u64::from(n), what)
    }

    fn string(&mut self, what: &str) -> std::result::Result<String, String> {
        let bytes = self.bytes_u32(what)?;
        String::from_utf8(bytes.to_vec()).map_err(|_| format!("{what}: not UTF-8"))
    }

    fn map(&mut self, what: &str) -> std::result::Result<BTreeMap<String, String>, String> {
        let bytes = self.bytes_u32(what)?;
        let mut inner = Parser::new(bytes);
        let mut out = BTreeMap::new();
        while inner.pos < bytes.len() {
            let k = inner.string(what)?;
            let v = inner.string(what)?;
            out.insert(k, v);
        }
        Ok(out)
    }

    fn rest(&mut self) -> &'a [u8] {
        let out = &self.buf[self.pos..];
        self.pos = self.buf.len();
        out
    }
}
