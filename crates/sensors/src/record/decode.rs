//! Typed decoding of recorded messages, from our JSON channels and from ROS 2 CDR channels.
//!
//! Every failure is an [`Error::Decode`] naming the channel's topic and the message's index in
//! its channel. A depth frame with no valid pixel (all `NaN` or 0) is an error: downstream code
//! would silently turn it into a zero deformation.

use super::read::{Channel, RecordedMessage};
use super::ros2;
use super::schema;
use crate::error::{Error, Result};
use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use membrane_core::frame::{CameraInfo, DepthFrame};
use membrane_core::math::{Pose3, UnitQuat, Vector3};
use membrane_core::wrench::{Wrench, WrenchSample};
use serde::Serialize;

/// What a channel carries, from its schema name and message encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ChannelKind {
    /// Depth images (`foxglove.RawImage` JSON, `sensor_msgs/msg/Image` CDR).
    Depth,
    /// Wrenches (`membrane.WrenchSample` JSON, `geometry_msgs/msg/WrenchStamped` CDR).
    Wrench,
    /// Camera models (`foxglove.CameraCalibration` JSON, `sensor_msgs/msg/CameraInfo` CDR).
    CameraInfo,
    /// Poses (`foxglove.FrameTransform` JSON).
    Transform,
    /// Anything else.
    Other,
}

impl ChannelKind {
    /// Classifies a channel.
    pub fn of(channel: &Channel) -> Self {
        let name = channel.schema_name();
        match (channel.message_encoding.as_str(), name) {
            ("json", n) if n == schema::RAW_IMAGE.name => Self::Depth,
            ("json", n) if n == schema::WRENCH_SAMPLE.name => Self::Wrench,
            ("json", n) if n == schema::CAMERA_CALIBRATION.name => Self::CameraInfo,
            ("json", n) if n == schema::FRAME_TRANSFORM.name => Self::Transform,
            ("cdr", ros2::IMAGE) => Self::Depth,
            ("cdr", ros2::WRENCH_STAMPED) => Self::Wrench,
            ("cdr", ros2::CAMERA_INFO) => Self::CameraInfo,
            _ => Self::Other,
        }
    }

    /// The lowercase name used by `membrane inspect --json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Depth => "depth",
            Self::Wrench => "wrench",
            Self::CameraInfo => "camera_info",
            Self::Transform => "transform",
            Self::Other => "other",
        }
    }
}

/// A pose read from a `foxglove.FrameTransform` message.
#[derive(Debug, Clone, PartialEq)]
pub struct StampedTransform {
    /// Time of the pose, ns.
    pub stamp_ns: u64,
    /// Frame the pose is expressed in.
    pub parent_frame_id: String,
    /// Frame whose pose it is.
    pub child_frame_id: String,
    /// `x_parent_child`.
    pub pose: Pose3,
}

/// `foxglove.RawImage` borrowing its (large) base64 string from the message.
#[derive(serde::Deserialize)]
struct RawImageRef<'a> {
    timestamp: schema::Time,
    frame_id: String,
    width: u32,
    height: u32,
    encoding: String,
    step: u32,
    #[serde(borrow)]
    data: std::borrow::Cow<'a, str>,
}

fn decode_err(msg: &RecordedMessage, index: u64, reason: impl Into<String>) -> Error {
    Error::Decode {
        channel: msg.channel.topic.clone(),
        index,
        reason: reason.into(),
    }
}

fn wrong_kind(msg: &RecordedMessage, index: u64, wanted: &str) -> Error {
    decode_err(
        msg,
        index,
        format!(
            "schema {:?} with encoding {:?} is not a {wanted}",
            msg.channel.schema_name(),
            msg.channel.message_encoding
        ),
    )
}

fn json<'a, T: serde::Deserialize<'a>>(msg: &'a RecordedMessage, index: u64) -> Result<T> {
    serde_json::from_slice(&msg.data).map_err(|e| {
        decode_err(
            msg,
            index,
            format!("bad {} JSON: {e}", msg.channel.schema_name()),
        )
    })
}

/// Converts image pixels to metres, `NaN` where invalid (0, negative or non-finite).
///
/// `32FC1` is metres, `16UC1` (also `mono16`) millimetres; `step` must hold a row and `data`
/// exactly `step * height` bytes.
pub fn depth_pixels(
    encoding: &str,
    big_endian: bool,
    width: usize,
    height: usize,
    step: usize,
    data: &[u8],
) -> std::result::Result<Vec<f32>, String> {
    let bytes_per_px = match encoding {
        "32FC1" => 4,
        "16UC1" | "mono16" => 2,
        other => {
            return Err(format!(
                "unsupported depth encoding {other:?} (expected 32FC1 or 16UC1)"
            ));
        }
    };
    if width == 0 || height == 0 {
        return Err(format!("empty image {width}x{height}"));
    }
    let row = width
        .checked_mul(bytes_per_px)
        .ok_or_else(|| format!("image width {width} overflows"))?;
    if step < row {
        return Err(format!(
            "step {step} is shorter than a row of {width} {encoding} pixels ({row} bytes)"
        ));
    }
    let expected = step
        .checked_mul(height)
        .ok_or_else(|| format!("image {width}x{height} with step {step} overflows"))?;
    if data.len() != expected {
        return Err(format!(
            "image {width}x{height} {encoding} with step {step} needs {expected} bytes, got {}",
            data.len()
        ));
    }
    let mut out = Vec::with_capacity(width * height);
    for r in data.chunks_exact(step) {
        for px in r[..row].chunks_exact(bytes_per_px) {
            let d = if bytes_per_px == 4 {
                let b = [px[0], px[1], px[2], px[3]];
                let v = if big_endian {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                };
                if v.is_finite() && v > 0.0 {
                    v
                } else {
                    f32::NAN
                }
            } else {
                let b = [px[0], px[1]];
                let mm = if big_endian {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                };
                if mm == 0 {
                    f32::NAN
                } else {
                    f32::from(mm) * 1e-3
                }
            };
            out.push(d);
        }
    }
    if out.iter().all(|d| d.is_nan()) {
        return Err("frame has no valid pixel (all NaN or 0)".to_owned());
    }
    Ok(out)
}

/// Decodes a depth frame from a depth channel; `index` is the message's index in its channel.
///
/// `seq` is the MCAP sequence for our channels and `index` for ROS ones (ROS 2 headers have no
/// sequence); `stamp_host_ns` is the log time, `stamp_sensor_ns` the message's own stamp.
pub fn depth_frame(msg: &RecordedMessage, index: u64) -> Result<DepthFrame> {
    let (frame_id, stamp_ns, seq, width, height, depth_m) = match ChannelKind::of(&msg.channel) {
        ChannelKind::Depth if msg.channel.message_encoding == "json" => {
            let m: RawImageRef<'_> = json(msg, index)?;
            let data = BASE64.decode(m.data.as_bytes()).map_err(|e| {
                decode_err(msg, index, format!("image data is not valid base64: {e}"))
            })?;
            let (w, h) = (m.width as usize, m.height as usize);
            let depth = depth_pixels(&m.encoding, false, w, h, m.step as usize, &data)
                .map_err(|r| decode_err(msg, index, r))?;
            let stamp = m
                .timestamp
                .to_ns()
                .ok_or_else(|| decode_err(msg, index, "bad timestamp"))?;
            (m.frame_id, stamp, u64::from(msg.sequence), w, h, depth)
        }
        ChannelKind::Depth => {
            let m = ros2::Image::decode(&msg.data)
                .map_err(|e| decode_err(msg, index, format!("bad sensor_msgs/msg/Image: {e}")))?;
            let (w, h) = (m.width as usize, m.height as usize);
            let depth = depth_pixels(
                &m.encoding,
                m.is_bigendian != 0,
                w,
                h,
                m.step as usize,
                &m.data,
            )
            .map_err(|r| decode_err(msg, index, r))?;
            let stamp = m
                .header
                .stamp_ns()
                .ok_or_else(|| decode_err(msg, index, "negative or malformed header stamp"))?;
            (m.header.frame_id, stamp, index, w, h, depth)
        }
        _ => return Err(wrong_kind(msg, index, "depth image")),
    };
    let mut frame = DepthFrame::new(frame_id, width, height, depth_m)?;
    frame.seq = seq;
    frame.stamp_sensor_ns = stamp_ns;
    frame.stamp_host_ns = msg.log_time_ns;
    Ok(frame)
}

fn finite_vector(msg: &RecordedMessage, index: u64, what: &str, v: [f64; 3]) -> Result<Vector3> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(v[0], v[1], v[2]))
    } else {
        Err(decode_err(
            msg,
            index,
            format!("{what} is not finite: {v:?}"),
        ))
    }
}

/// Decodes a wrench sample from a wrench channel.
pub fn wrench_sample(msg: &RecordedMessage, index: u64) -> Result<WrenchSample> {
    match ChannelKind::of(&msg.channel) {
        ChannelKind::Wrench if msg.channel.message_encoding == "json" => {
            let m: schema::WrenchSampleMsg = json(msg, index)?;
            let f = m.force_n;
            let t = m.torque_nm;
            Ok(WrenchSample {
                frame_id: m.frame_id,
                seq: m.seq,
                stamp_sensor_ns: m.stamp_sensor_ns,
                stamp_host_ns: m.stamp_host_ns,
                wrench: Wrench::new(
                    finite_vector(msg, index, "force", [f.x, f.y, f.z])?,
                    finite_vector(msg, index, "torque", [t.x, t.y, t.z])?,
                ),
            })
        }
        ChannelKind::Wrench => {
            let m = ros2::WrenchStamped::decode(&msg.data).map_err(|e| {
                decode_err(
                    msg,
                    index,
                    format!("bad geometry_msgs/msg/WrenchStamped: {e}"),
                )
            })?;
            let stamp = m
                .header
                .stamp_ns()
                .ok_or_else(|| decode_err(msg, index, "negative or malformed header stamp"))?;
            Ok(WrenchSample {
                frame_id: m.header.frame_id,
                seq: index,
                stamp_sensor_ns: stamp,
                stamp_host_ns: msg.log_time_ns,
                wrench: Wrench::new(
                    finite_vector(msg, index, "force", m.force)?,
                    finite_vector(msg, index, "torque", m.torque)?,
                ),
            })
        }
        _ => Err(wrong_kind(msg, index, "wrench")),
    }
}

/// Decodes a camera model from a camera-info channel.
pub fn camera_info(msg: &RecordedMessage, index: u64) -> Result<CameraInfo> {
    let (frame_id, width, height, k, distortion_model, d) = match ChannelKind::of(&msg.channel) {
        ChannelKind::CameraInfo if msg.channel.message_encoding == "json" => {
            let m: schema::CameraCalibrationMsg = json(msg, index)?;
            let k: [f64; 9] = m.k.as_slice().try_into().map_err(|_| {
                decode_err(
                    msg,
                    index,
                    format!("K has {} values, expected 9", m.k.len()),
                )
            })?;
            (m.frame_id, m.width, m.height, k, m.distortion_model, m.d)
        }
        ChannelKind::CameraInfo => {
            let m = ros2::CameraInfoMsg::decode(&msg.data).map_err(|e| {
                decode_err(msg, index, format!("bad sensor_msgs/msg/CameraInfo: {e}"))
            })?;
            (
                m.header.frame_id,
                m.width,
                m.height,
                m.k,
                m.distortion_model,
                m.d,
            )
        }
        _ => return Err(wrong_kind(msg, index, "camera info")),
    };
    if width == 0 || height == 0 || !(k[0] > 0.0 && k[4] > 0.0) || k.iter().any(|v| !v.is_finite())
    {
        return Err(decode_err(
            msg,
            index,
            format!("invalid camera model: {width}x{height}, K = {k:?}"),
        ));
    }
    Ok(CameraInfo {
        frame_id,
        width: width as usize,
        height: height as usize,
        k,
        distortion_model,
        d,
    })
}

/// Decodes a pose from a `foxglove.FrameTransform` channel.
pub fn transform(msg: &RecordedMessage, index: u64) -> Result<StampedTransform> {
    if ChannelKind::of(&msg.channel) != ChannelKind::Transform {
        return Err(wrong_kind(msg, index, "transform"));
    }
    let m: schema::FrameTransformMsg = json(msg, index)?;
    let t = m.translation;
    let q = m.rotation;
    let translation = finite_vector(msg, index, "translation", [t.x, t.y, t.z])?;
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
        return Err(decode_err(
            msg,
            index,
            format!("rotation is not a unit quaternion (norm {norm})"),
        ));
    }
    let rotation = UnitQuat::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
    Ok(StampedTransform {
        stamp_ns: m
            .timestamp
            .to_ns()
            .ok_or_else(|| decode_err(msg, index, "bad timestamp"))?,
        parent_frame_id: m.parent_frame_id,
        child_frame_id: m.child_frame_id,
        pose: Pose3::from_parts(translation.into(), rotation),
    })
}
