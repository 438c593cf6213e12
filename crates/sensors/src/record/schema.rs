//! Schemas of the channels we write, and the JSON shapes of their messages.
//!
//! Depth, camera info, poses and point clouds use Foxglove's schema names and JSON layouts
//! (schema encoding `jsonschema`, message encoding `json`), so a log opens in Foxglove's Image, 3D
//! and Raw Message panels. Binary fields (`data` of `foxglove.RawImage` and
//! `foxglove.PointCloud`) are base64 strings in JSON, as Foxglove's JSON schemas specify
//! (`contentEncoding: base64`). Wrenches and actions use schemas of ours (`membrane.*`).

use serde::{Deserialize, Serialize};

/// A named JSON schema, as stored in an MCAP schema record (encoding `jsonschema`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JsonSchema {
    /// Schema name, e.g. `foxglove.RawImage`.
    pub name: &'static str,
    /// The JSON Schema text.
    pub text: &'static str,
}

/// Schema encoding of every schema we write.
pub const SCHEMA_ENCODING_JSONSCHEMA: &str = "jsonschema";
/// Message encoding of every channel we write.
pub const MESSAGE_ENCODING_JSON: &str = "json";

macro_rules! time_schema {
    () => {
        r#"{"type": "object", "title": "time", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}"#
    };
}

macro_rules! vector3_schema {
    () => {
        r#"{"title": "foxglove.Vector3", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}, "required": ["x", "y", "z"]}"#
    };
}

macro_rules! quaternion_schema {
    () => {
        r#"{"title": "foxglove.Quaternion", "type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}, "required": ["x", "y", "z", "w"]}"#
    };
}

/// `foxglove.RawImage`: depth frames, encoding `32FC1` (little-endian metres, `step = 4 * width`,
/// `NaN` invalid), `data` base64.
pub const RAW_IMAGE: JsonSchema = JsonSchema {
    name: "foxglove.RawImage",
    text: concat!(
        r#"{"title": "foxglove.RawImage", "description": "A raw image", "type": "object", "properties": {"timestamp": "#,
        time_schema!(),
        r#", "frame_id": {"type": "string"}, "width": {"type": "integer", "minimum": 0}, "height": {"type": "integer", "minimum": 0}, "encoding": {"type": "string"}, "step": {"type": "integer", "minimum": 0}, "data": {"type": "string", "contentEncoding": "base64"}}}"#
    ),
};

/// `foxglove.CameraCalibration`: intrinsics `K`, distortion `D`, `R`, `P`.
pub const CAMERA_CALIBRATION: JsonSchema = JsonSchema {
    name: "foxglove.CameraCalibration",
    text: concat!(
        r#"{"title": "foxglove.CameraCalibration", "description": "Camera calibration parameters", "type": "object", "properties": {"timestamp": "#,
        time_schema!(),
        r#", "frame_id": {"type": "string"}, "width": {"type": "integer", "minimum": 0}, "height": {"type": "integer", "minimum": 0}, "distortion_model": {"type": "string"}, "D": {"type": "array", "items": {"type": "number"}}, "K": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9}, "R": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9}, "P": {"type": "array", "items": {"type": "number"}, "minItems": 12, "maxItems": 12}}}"#
    ),
};

/// `foxglove.FrameTransform`: the pose of `child_frame_id` in `parent_frame_id`.
pub const FRAME_TRANSFORM: JsonSchema = JsonSchema {
    name: "foxglove.FrameTransform",
    text: concat!(
        r#"{"title": "foxglove.FrameTransform", "description": "A transform between two reference frames in 3D space", "type": "object", "properties": {"timestamp": "#,
        time_schema!(),
        r#", "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"}, "translation": "#,
        vector3_schema!(),
        r#", "rotation": "#,
        quaternion_schema!(),
        r#"}, "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]}"#
    ),
};

/// `foxglove.PointCloud`: points as packed `float32` x, y, z (stride 12), `data` base64.
pub const POINT_CLOUD: JsonSchema = JsonSchema {
    name: "foxglove.PointCloud",
    text: concat!(
        r#"{"title": "foxglove.PointCloud", "description": "A collection of N-dimensional points", "type": "object", "properties": {"timestamp": "#,
        time_schema!(),
        r#", "frame_id": {"type": "string"}, "pose": {"title": "foxglove.Pose", "type": "object", "properties": {"position": "#,
        vector3_schema!(),
        r#", "orientation": "#,
        quaternion_schema!(),
        r#"}, "required": ["position", "orientation"]}, "point_stride": {"type": "integer", "minimum": 0}, "fields": {"type": "array", "items": {"title": "foxglove.PackedElementField", "type": "object", "properties": {"name": {"type": "string"}, "offset": {"type": "integer", "minimum": 0}, "type": {"title": "foxglove.NumericType", "type": "integer", "description": "0 unknown, 1 uint8, 2 int8, 3 uint16, 4 int16, 5 uint32, 6 int32, 7 float32, 8 float64"}}, "required": ["name", "offset", "type"]}}, "data": {"type": "string", "contentEncoding": "base64"}}, "required": ["timestamp", "frame_id", "pose", "point_stride", "fields", "data"]}"#
    ),
};

/// `membrane.WrenchSample`: one F/T reading, newtons and newton metres.
pub const WRENCH_SAMPLE: JsonSchema = JsonSchema {
    name: "membrane.WrenchSample",
    text: concat!(
        r#"{"title": "membrane.WrenchSample", "description": "A force/torque reading: force in N, torque in N m, about the origin of frame_id", "type": "object", "properties": {"timestamp": "#,
        time_schema!(),
        r#", "frame_id": {"type": "string"}, "seq": {"type": "integer", "minimum": 0}, "stamp_sensor_ns": {"type": "integer", "minimum": 0}, "stamp_host_ns": {"type": "integer", "minimum": 0}, "force_n": "#,
        vector3_schema!(),
        r#", "torque_nm": "#,
        vector3_schema!(),
        r#"}, "required": ["timestamp", "frame_id", "seq", "stamp_sensor_ns", "stamp_host_ns", "force_n", "torque_nm"]}"#
    ),
};

/// `membrane.GripperAction`: one planar action of the paper.
pub const GRIPPER_ACTION: JsonSchema = JsonSchema {
    name: "membrane.GripperAction",
    text: concat!(
        r#"{"title": "membrane.GripperAction", "description": "Absolute grasp width and a planar motion of the grasp frame: metres and radians", "type": "object", "properties": {"timestamp": "#,
        time_schema!(),
        r#", "grasp_width_m": {"type": "number"}, "dy_m": {"type": "number"}, "dz_m": {"type": "number"}, "dphi_rad": {"type": "number"}}, "required": ["timestamp", "grasp_width_m", "dy_m", "dz_m", "dphi_rad"]}"#
    ),
};

/// `membrane.GripperState`: the measured opening of the parallel gripper.
pub const GRIPPER_STATE: JsonSchema = JsonSchema {
    name: "membrane.GripperState",
    text: concat!(
        r#"{"title": "membrane.GripperState", "description": "Measured gripper opening between the finger plates, metres", "type": "object", "properties": {"timestamp": "#,
        time_schema!(),
        r#", "width_m": {"type": "number"}}, "required": ["timestamp", "width_m"]}"#
    ),
};

/// Every schema this module defines.
pub const ALL: [JsonSchema; 7] = [
    RAW_IMAGE,
    CAMERA_CALIBRATION,
    FRAME_TRANSFORM,
    POINT_CLOUD,
    WRENCH_SAMPLE,
    GRIPPER_ACTION,
    GRIPPER_STATE,
];

/// A Foxglove `time`: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u64,
    /// Nanoseconds, `0..1e9`.
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds.
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }

    /// To nanoseconds; `None` on overflow or `nsec >= 1e9`.
    pub fn to_ns(self) -> Option<u64> {
        if self.nsec >= 1_000_000_000 {
            return None;
        }
        self.sec
            .checked_mul(1_000_000_000)?
            .checked_add(u64::from(self.nsec))
    }
}

/// `x, y, z`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Xyz {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `x, y, z, w` (unit quaternion).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Xyzw {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w (scalar part).
    pub w: f64,
}

/// A `foxglove.RawImage` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawImageMsg {
    /// Capture time.
    pub timestamp: Time,
    /// Optical frame.
    pub frame_id: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Pixel encoding (`32FC1` when we write).
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
    /// Pixel bytes, base64.
    pub data: String,
}

/// A `foxglove.CameraCalibration` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibrationMsg {
    /// Time of the calibration.
    pub timestamp: Time,
    /// Optical frame.
    pub frame_id: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Distortion model, `plumb_bob`.
    pub distortion_model: String,
    /// Distortion coefficients.
    #[serde(rename = "D")]
    pub d: Vec<f64>,
    /// Intrinsics, row-major 3x3.
    #[serde(rename = "K")]
    pub k: Vec<f64>,
    /// Rectification, row-major 3x3.
    #[serde(rename = "R")]
    pub r: Vec<f64>,
    /// Projection, row-major 3x4.
    #[serde(rename = "P")]
    pub p: Vec<f64>,
}

/// A `foxglove.FrameTransform` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTransformMsg {
    /// Time of the pose.
    pub timestamp: Time,
    /// Frame the pose is expressed in.
    pub parent_frame_id: String,
    /// Frame whose pose it is.
    pub child_frame_id: String,
    /// Position of the child's origin in the parent, metres.
    pub translation: Xyz,
    /// Orientation of the child in the parent.
    pub rotation: Xyzw,
}

/// A `foxglove.PackedElementField`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PackedElementField {
    /// Field name (`x`, `y`, `z`).
    pub name: String,
    /// Byte offset within a point.
    pub offset: u32,
    /// `foxglove.NumericType` (7 = float32).
    #[serde(rename = "type")]
    pub numeric_type: u8,
}

/// A `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    /// Position, metres.
    pub position: Xyz,
    /// Orientation.
    pub orientation: Xyzw,
}

/// A `foxglove.PointCloud` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointCloudMsg {
    /// Time of the cloud.
    pub timestamp: Time,
    /// Frame the points are expressed in.
    pub frame_id: String,
    /// Origin of the cloud in `frame_id` (identity when we write).
    pub pose: PoseMsg,
    /// Bytes per point.
    pub point_stride: u32,
    /// Fields of each point.
    pub fields: Vec<PackedElementField>,
    /// Packed points, base64.
    pub data: String,
}

/// A `membrane.WrenchSample` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WrenchSampleMsg {
    /// The sensor stamp (Foxglove's plot panel reads this).
    pub timestamp: Time,
    /// Frame of the wrench.
    pub frame_id: String,
    /// Sequence number.
    pub seq: u64,
    /// Sensor clock, ns.
    pub stamp_sensor_ns: u64,
    /// Host clock, ns.
    pub stamp_host_ns: u64,
    /// Force, N.
    pub force_n: Xyz,
    /// Torque, N m.
    pub torque_nm: Xyz,
}

/// The JSON of a `membrane.GripperState` message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GripperStateMsg {
    /// When the width was measured.
    pub timestamp: Time,
    /// Measured width, m.
    pub width_m: f64,
}

/// The JSON of a `membrane.GripperAction` message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GripperActionMsg {
    /// When the action was commanded.
    pub timestamp: Time,
    /// Absolute grasp width, m.
    pub grasp_width_m: f64,
    /// Grasp-frame y displacement, m.
    pub dy_m: f64,
    /// Grasp-frame z displacement, m.
    pub dz_m: f64,
    /// Rotation about the grasp axis, rad.
    pub dphi_rad: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_are_valid_json_with_matching_titles() {
        for schema in ALL {
            let v: serde_json::Value = serde_json::from_str(schema.text)
                .unwrap_or_else(|e| panic!("{}: {e}", schema.name));
            assert_eq!(v["title"], schema.name);
            assert_eq!(v["type"], "object");
        }
    }

    #[test]
    fn time_round_trip() {
        let t = Time::from_ns(12_345_678_901);
        assert_eq!((t.sec, t.nsec), (12, 345_678_901));
        assert_eq!(t.to_ns(), Some(12_345_678_901));
        assert_eq!(
            Time {
                sec: 1,
                nsec: 1_000_000_000
            }
            .to_ns(),
            None
        );
        assert_eq!(
            Time {
                sec: u64::MAX,
                nsec: 0
            }
            .to_ns(),
            None
        );
    }
}
