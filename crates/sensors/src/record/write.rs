//! The recorder of datasets and episode logs: MCAP with zstd chunks and periodic flushes.
//!
//! Every channel is JSON with a JSON schema (see [`super::schema`]). Chunks are bounded
//! ([`RecorderOptions::chunk_size_bytes`]) and closed and flushed to the file every
//! [`RecorderOptions::flush_every_messages`] messages or [`RecorderOptions::flush_every_ns`] of log
//! time, so a process killed mid-recording leaves a file that reads up to its last flush.

use super::schema::{self, JsonSchema, Time};
use crate::error::{Error, Result};
use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use membrane_core::action::GripperAction;
use membrane_core::frame::{CameraInfo, DepthFrame};
use membrane_core::math::{Point3, Pose3};
use membrane_core::wrench::WrenchSample;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

/// How a [`Recorder`] chunks and flushes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecorderOptions {
    /// Target uncompressed chunk size, bytes: a chunk is closed once it grows past this.
    pub chunk_size_bytes: u64,
    /// Close the chunk and flush the file after this many messages.
    pub flush_every_messages: u64,
    /// Close the chunk and flush the file when the log time has advanced this much since the
    /// last flush, ns.
    pub flush_every_ns: u64,
    /// zstd compression level.
    pub zstd_level: u32,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            chunk_size_bytes: 4 << 20,
            flush_every_messages: 256,
            flush_every_ns: 1_000_000_000,
            zstd_level: 3,
        }
    }
}

/// Writes typed sensor data to an MCAP file.
///
/// ```
/// use membrane_sensors::record::{McapReader, Recorder, RecorderOptions};
/// use membrane_core::DepthFrame;
///
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("episode.mcap");
/// let mut rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
/// let frame = DepthFrame::new("cam", 2, 1, vec![0.05, f32::NAN]).unwrap();
/// rec.depth_frame("/bubble_left/depth", &frame).unwrap();
/// rec.finish().unwrap();
///
/// let msgs: Vec<_> = McapReader::open(&path).unwrap().collect::<Result<_, _>>().unwrap();
/// assert_eq!(msgs.len(), 1);
/// assert_eq!(msgs[0].channel.schema_name(), "foxglove.RawImage");
/// ```
pub struct Recorder<W: Write + Seek = BufWriter<File>> {
    writer: Option<mcap::Writer<W>>,
    name: String,
    options: RecorderOptions,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, (u16, &'static str)>,
    since_flush: u64,
    last_flush_ns: Option<u64>,
    messages: u64,
}

impl Recorder<BufWriter<File>> {
    /// Creates (or truncates) a file.
    pub fn create(path: impl AsRef<Path>, options: RecorderOptions) -> Result<Self> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|source| Error::Io {
            context: path.display().to_string(),
            source,
        })?;
        Self::new(path.display().to_string(), BufWriter::new(file), options)
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// Records into any seekable writer; `name` appears in errors.
    pub fn new(name: impl Into<String>, writer: W, options: RecorderOptions) -> Result<Self> {
        let name = name.into();
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            .chunk_size(Some(options.chunk_size_bytes))
            .library(format!("membrane-sensors {}", env!("CARGO_PKG_VERSION")))
            .create(writer)
            .map_err(|e| mcap_err(&name, e))?;
        Ok(Self {
            writer: Some(writer),
            name,
            options,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            since_flush: 0,
            last_flush_ns: None,
            messages: 0,
        })
    }

    /// Number of messages written so far.
    pub fn message_count(&self) -> u64 {
        self.messages
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<W>> {
        let name = &self.name;
        self.writer.as_mut().ok_or_else(|| Error::Device {
            device: name.clone(),
            reason: "recorder already finished".to_owned(),
        })
    }

    fn channel(&mut self, topic: &str, schema: &JsonSchema) -> Result<u16> {
        if let Some(&(id, name)) = self.channels.get(topic) {
            if name != schema.name {
                return Err(Error::InvalidParameter {
                    field: format!("topic {topic}"),
                    reason: format!("already recorded with schema {name}, not {}", schema.name),
                });
            }
            return Ok(id);
        }
        let name = self.name.clone();
        let schema_id = match self.schemas.get(schema.name) {
            Some(&id) => id,
            None => {
                let id = self
                    .writer()?
                    .add_schema(
                        schema.name,
                        schema::SCHEMA_ENCODING_JSONSCHEMA,
                        schema.text.as_bytes(),
                    )
                    .map_err(|e| mcap_err(&name, e))?;
                self.schemas.insert(schema.name, id);
                id
            }
        };
        let id = self
            .writer()?
            .add_channel(
                schema_id,
                topic,
                schema::MESSAGE_ENCODING_JSON,
                &BTreeMap::new(),
            )
            .map_err(|e| mcap_err(&name, e))?;
        self.channels.insert(topic.to_owned(), (id, schema.name));
        Ok(id)
    }

    fn write(
        &mut self,
        topic: &str,
        schema: &JsonSchema,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<()> {
        let channel_id = self.channel(topic, schema)?;
        let name = self.name.clone();
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.writer()?
            .write_to_known_channel(&header, data)
            .map_err(|e| mcap_err(&name, e))?;
        self.messages += 1;
        self.since_flush += 1;
        let last = *self.last_flush_ns.get_or_insert(log_time_ns);
        if self.since_flush >= self.options.flush_every_messages
            || log_time_ns.saturating_sub(last) >= self.options.flush_every_ns
        {
            self.flush()?;
            self.last_flush_ns = Some(log_time_ns);
        }
        Ok(())
    }

    fn write_json(
        &mut self,
        topic: &str,
        schema: &JsonSchema,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        value: &impl serde::Serialize,
    ) -> Result<()> {
        let data = serde_json::to_vec(value).map_err(|e| Error::InvalidParameter {
            field: format!("message on {topic}"),
            reason: format!("does not serialise to JSON: {e}"),
        })?;
        self.write(topic, schema, sequence, log_time_ns, publish_time_ns, &data)
    }

    /// Records an already encoded JSON message with its MCAP header fields as given (copying
    /// messages between files: resuming, merging).
    pub fn message(
        &mut self,
        topic: &str,
        schema: &'static JsonSchema,
        sequence: u32,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<()> {
        self.write(topic, schema, sequence, log_time_ns, publish_time_ns, data)
    }

    /// Closes the current chunk and flushes everything to the file.
    pub fn flush(&mut self) -> Result<()> {
        let name = self.name.clone();
        self.writer()?.flush().map_err(|e| mcap_err(&name, e))?;
        self.since_flush = 0;
        Ok(())
    }

    /// Records a depth frame as `foxglove.RawImage` `32FC1` (log time = host stamp, publish
    /// time and `timestamp` = sensor stamp, MCAP sequence = low 32 bits of `seq`). A noise plane,
    /// if present, goes to `{topic}/noise` in the same form.
    pub fn depth_frame(&mut self, topic: &str, frame: &DepthFrame) -> Result<()> {
        let n = frame.width * frame.height;
        if frame.depth_m.len() != n {
            return Err(Error::SizeMismatch {
                what: format!("depth frame {} on {topic}", frame.frame_id),
                expected: n,
                got: frame.depth_m.len(),
            });
        }
        self.raw_image(topic, frame, &frame.depth_m)?;
        if let Some(noise) = &frame.noise_m {
            if noise.len() != n {
                return Err(Error::SizeMismatch {
                    what: format!("noise plane of {} on {topic}", frame.frame_id),
                    expected: n,
                    got: noise.len(),
                });
            }
            self.raw_image(&format!("{topic}/noise"), frame, noise)?;
        }
        Ok(())
    }

    fn raw_image(&mut self, topic: &str, frame: &DepthFrame, values: &[f32]) -> Result<()> {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let too_big = |what: &str| Error::InvalidParameter {
            field: format!("depth frame {} on {topic}", frame.frame_id),
            reason: format!("{what} does not fit in 32 bits"),
        };
        let msg = schema::RawImageMsg {
            timestamp: Time::from_ns(frame.stamp_sensor_ns),
            frame_id: frame.frame_id.clone(),
            width: u32::try_from(frame.width).map_err(|_| too_big("width"))?,
            height: u32::try_from(frame.height).map_err(|_| too_big("height"))?,
            encoding: "32FC1".to_owned(),
            step: u32::try_from(4 * frame.width).map_err(|_| too_big("step"))?,
            data: BASE64.encode(&bytes),
        };
        self.write_json(
            topic,
            &schema::RAW_IMAGE,
            frame.seq as u32,
            frame.stamp_host_ns,
            frame.stamp_sensor_ns,
            &msg,
        )
    }

    /// Records a camera model as `foxglove.CameraCalibration` (`R` identity, `P = [K | 0]`).
    pub fn camera_info(&mut self, topic: &str, stamp_ns: u64, info: &CameraInfo) -> Result<()> {
        let k = info.k;
        let msg = schema::CameraCalibrationMsg {
            timestamp: Time::from_ns(stamp_ns),
            frame_id: info.frame_id.clone(),
            width: info.width as u32,
            height: info.height as u32,
            distortion_model: info.distortion_model.clone(),
            d: info.d.clone(),
            k: k.to_vec(),
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![
                k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
            ],
        };
        self.write_json(
            topic,
            &schema::CAMERA_CALIBRATION,
            0,
            stamp_ns,
            stamp_ns,
            &msg,
        )
    }

    /// Records a wrench as `membrane.WrenchSample`; non-finite values are refused (JSON has no
    /// `NaN`).
    pub fn wrench(&mut self, topic: &str, sample: &WrenchSample) -> Result<()> {
        let f = sample.wrench.force_n;
        let t = sample.wrench.torque_nm;
        if !(f.iter().chain(t.iter()).all(|v| v.is_finite())) {
            return Err(Error::InvalidParameter {
                field: format!("wrench {} on {topic}", sample.seq),
                reason: "non-finite force or torque".to_owned(),
            });
        }
        let msg = schema::WrenchSampleMsg {
            timestamp: Time::from_ns(sample.stamp_sensor_ns),
            frame_id: sample.frame_id.clone(),
            seq: sample.seq,
            stamp_sensor_ns: sample.stamp_sensor_ns,
            stamp_host_ns: sample.stamp_host_ns,
            force_n: schema::Xyz {
                x: f.x,
                y: f.y,
                z: f.z,
            },
            torque_nm: schema::Xyz {
                x: t.x,
                y: t.y,
                z: t.z,
            },
        };
        self.write_json(
            topic,
            &schema::WRENCH_SAMPLE,
            sample.seq as u32,
            sample.stamp_host_ns,
            sample.stamp_sensor_ns,
            &msg,
        )
    }

    /// Records `x_parent_child` (the pose of `child_frame_id` in `parent_frame_id`) as
    /// `foxglove.FrameTransform`.
    pub fn transform(
        &mut self,
        topic: &str,
        stamp_ns: u64,
        parent_frame_id: &str,
        child_frame_id: &str,
        x_parent_child: &Pose3,
    ) -> Result<()> {
        let t = x_parent_child.translation.vector;
        let q = x_parent_child.rotation;
        let msg = schema::FrameTransformMsg {
            timestamp: Time::from_ns(stamp_ns),
            parent_frame_id: parent_frame_id.to_owned(),
            child_frame_id: child_frame_id.to_owned(),
            translation: schema::Xyz {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            rotation: schema::Xyzw {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        };
        self.write_json(topic, &schema::FRAME_TRANSFORM, 0, stamp_ns, stamp_ns, &msg)
    }

    /// Records points in `frame_id` as `foxglove.PointCloud` (packed `float32` x, y, z).
    pub fn point_cloud(
        &mut self,
        topic: &str,
        stamp_ns: u64,
        frame_id: &str,
        points: &[Point3],
    ) -> Result<()> {
        let bytes: Vec<u8> = points
            .iter()
            .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .flat_map(f32::to_le_bytes)
            .collect();
        let field = |name: &str, offset| schema::PackedElementField {
            name: name.to_owned(),
            offset,
            numeric_type: 7,
        };
        let msg = schema::PointCloudMsg {
            timestamp: Time::from_ns(stamp_ns),
            frame_id: frame_id.to_owned(),
            pose: schema::PoseMsg {
                position: schema::Xyz {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                },
                orientation: schema::Xyzw {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
            point_stride: 12,
            fields: vec![field("x", 0), field("y", 4), field("z", 8)],
            data: BASE64.encode(&bytes),
        };
        self.write_json(topic, &schema::POINT_CLOUD, 0, stamp_ns, stamp_ns, &msg)
    }

    /// Records a gripper action as `membrane.GripperAction`.
    pub fn action(&mut self, topic: &str, stamp_ns: u64, action: &GripperAction) -> Result<()> {
        let msg = schema::GripperActionMsg {
            timestamp: Time::from_ns(stamp_ns),
            grasp_width_m: action.grasp_width_m,
            dy_m: action.dy_m,
            dz_m: action.dz_m,
            dphi_rad: action.dphi_rad,
        };
        self.write_json(topic, &schema::GRIPPER_ACTION, 0, stamp_ns, stamp_ns, &msg)
    }

    /// Records any JSON value with a schema of the caller's (labels, episode metadata).
    pub fn json(
        &mut self,
        topic: &str,
        schema: &JsonSchema,
        stamp_ns: u64,
        value: &serde_json::Value,
    ) -> Result<()> {
        self.write_json(topic, schema, 0, stamp_ns, stamp_ns, value)
    }

    /// Writes the summary and footer and returns the writer. Dropping a recorder without
    /// calling this also finishes the file (mcap's `Drop`), but swallows errors.
    pub fn finish(mut self) -> Result<W> {
        let name = self.name.clone();
        let mut writer = self.writer.take().ok_or_else(|| Error::Device {
            device: name.clone(),
            reason: "recorder already finished".to_owned(),
        })?;
        writer.finish().map_err(|e| mcap_err(&name, e))?;
        let mut inner = writer.into_inner();
        inner.flush().map_err(|source| Error::Io {
            context: name,
            source,
        })?;
        Ok(inner)
    }
}

fn mcap_err(name: &str, e: mcap::McapError) -> Error {
    match e {
        mcap::McapError::Io(source) => Error::Io {
            context: name.to_owned(),
            source,
        },
        other => Error::Device {
            device: name.to_owned(),
            reason: format!("mcap writer: {other}"),
        },
    }
}
