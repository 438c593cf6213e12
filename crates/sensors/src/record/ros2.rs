//! ROS 2 messages in CDR, as rosbag2 stores them in MCAP (schema encoding `ros2msg`, message
//! encoding `cdr`) and as the live ROS 2 backend sends and receives them.
//!
//! Covers what `pico_flexx_driver` and the F/T drivers publish (`sensor_msgs/msg/Image`, depth
//! `32FC1` metres or `16UC1` millimetres, 0 = invalid; `sensor_msgs/msg/CameraInfo`;
//! `geometry_msgs/msg/WrenchStamped`) and what a robot exchanges with its controllers
//! (`geometry_msgs/msg/PoseStamped`, `tf2_msgs/msg/TFMessage`, `sensor_msgs/msg/JointState`,
//! `trajectory_msgs/msg/JointTrajectory`). Each message type decodes from and encodes to CDR
//! ([`Message`]). [`SCHEMAS`] is the one description of their layouts: the [`definition`] texts
//! written to bags and the ROS 2 type hashes are derived from it.

use super::cdr::{CdrReader, CdrResult, CdrWriter, Endian};

/// Schema encoding of ROS 2 message definitions.
pub const SCHEMA_ENCODING_ROS2MSG: &str = "ros2msg";
/// Message encoding of ROS 2 channels.
pub const MESSAGE_ENCODING_CDR: &str = "cdr";
/// Schema name of images.
pub const IMAGE: &str = "sensor_msgs/msg/Image";
/// Schema name of camera infos.
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// Schema name of stamped wrenches.
pub const WRENCH_STAMPED: &str = "geometry_msgs/msg/WrenchStamped";
/// Schema name of stamped poses.
pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
/// Schema name of transform lists (`/tf`, `/tf_static`).
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// Schema name of joint states.
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
/// Schema name of joint trajectories.
pub const JOINT_TRAJECTORY: &str = "trajectory_msgs/msg/JointTrajectory";

/// The top-level message types this module encodes and decodes.
pub const MESSAGE_TYPES: [&str; 7] = [
    IMAGE,
    CAMERA_INFO,
    WRENCH_STAMPED,
    POSE_STAMPED,
    TF_MESSAGE,
    JOINT_STATE,
    JOINT_TRAJECTORY,
];

const SEP: &str =
    "================================================================================\n";

/// One field of a message layout: its name and its type in `.msg` syntax, nested types fully
/// qualified (`std_msgs/msg/Header`, `float64[9]`, `string[]`,
/// `trajectory_msgs/msg/JointTrajectoryPoint[]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Field {
    /// Field name.
    pub name: &'static str,
    /// Field type.
    pub ty: &'static str,
}

/// The layout of one message type, in field order: the single source of the CDR codecs'
/// field order, of the `ros2msg` definitions written to bags and of the ROS 2 type hashes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageSchema {
    /// Fully qualified name, `pkg/msg/Type`.
    pub name: &'static str,
    /// Fields in declaration order.
    pub fields: &'static [Field],
}

const fn f(name: &'static str, ty: &'static str) -> Field {
    Field { name, ty }
}

const HEADER: &str = "std_msgs/msg/Header";

/// Every layout this module knows: the message types and all they reference.
pub const SCHEMAS: &[MessageSchema] = &[
    MessageSchema {
        name: "builtin_interfaces/msg/Time",
        fields: &[f("sec", "int32"), f("nanosec", "uint32")],
    },
    MessageSchema {
        name: "builtin_interfaces/msg/Duration",
        fields: &[f("sec", "int32"), f("nanosec", "uint32")],
    },
    MessageSchema {
        name: HEADER,
        fields: &[
            f("stamp", "builtin_interfaces/msg/Time"),
            f("frame_id", "string"),
        ],
    },
    MessageSchema {
        name: IMAGE,
        fields: &[
            f("header", HEADER),
            f("height", "uint32"),
            f("width", "uint32"),
            f("encoding", "string"),
            f("is_bigendian", "uint8"),
            f("step", "uint32"),
            f("data", "uint8[]"),
        ],
    },
    MessageSchema {
        name: "sensor_msgs/msg/RegionOfInterest",
        fields: &[
            f("x_offset", "uint32"),
            f("y_offset", "uint32"),
            f("height", "uint32"),
            f("width", "uint32"),
            f("do_rectify", "bool"),
        ],
    },
    MessageSchema {
        name: CAMERA_INFO,
        fields: &[
            f("header", HEADER),
            f("height", "uint32"),
            f("width", "uint32"),
            f("distortion_model", "string"),
            f("d", "float64[]"),
            f("k", "float64[9]"),
            f("r", "float64[9]"),
            f("p", "float64[12]"),
            f("binning_x", "uint32"),
            f("binning_y", "uint32"),
            f("roi", "sensor_msgs/msg/RegionOfInterest"),
        ],
    },
    MessageSchema {
        name: "geometry_msgs/msg/Vector3",
        fields: &[f("x", "float64"), f("y", "float64"), f("z", "float64")],
    },
    MessageSchema {
        name: "geometry_msgs/msg/Wrench",
        fields: &[
            f("force", "geometry_msgs/msg/Vector3"),
            f("torque", "geometry_msgs/msg/Vector3"),
        ],
    },
    MessageSchema {
        name: WRENCH_STAMPED,
        fields: &[f("header", HEADER), f("wrench", "geometry_msgs/msg/Wrench")],
    },
    MessageSchema {
        name: "geometry_msgs/msg/Point",
        fields: &[f("x", "float64"), f("y", "float64"), f("z", "float64")],
    },
    MessageSchema {
        name: "geometry_msgs/msg/Quaternion",
        fields: &[
            f("x", "float64"),
            f("y", "float64"),
            f("z", "float64"),
            f("w", "float64"),
        ],
    },
    MessageSchema {
        name: "geometry_msgs/msg/Pose",
        fields: &[
            f("position", "geometry_msgs/msg/Point"),
            f("orientation", "geometry_msgs/msg/Quaternion"),
        ],
    },
    MessageSchema {
        name: POSE_STAMPED,
        fields: &[f("header", HEADER), f("pose", "geometry_msgs/msg/Pose")],
    },
    MessageSchema {
        name: "geometry_msgs/msg/Transform",
        fields: &[
            f("translation", "geometry_msgs/msg/Vector3"),
            f("rotation", "geometry_msgs/msg/Quaternion"),
        ],
    },
    MessageSchema {
        name: "geometry_msgs/msg/TransformStamped",
        fields: &[
            f("header", HEADER),
            f("child_frame_id", "string"),
            f("transform", "geometry_msgs/msg/Transform"),
        ],
    },
    MessageSchema {
        name: TF_MESSAGE,
        fields: &[f("transforms", "geometry_msgs/msg/TransformStamped[]")],
    },
    MessageSchema {
        name: JOINT_STATE,
        fields: &[
            f("header", HEADER),
            f("name", "string[]"),
            f("position", "float64[]"),
            f("velocity", "float64[]"),
            f("effort", "float64[]"),
        ],
    },
    MessageSchema {
        name: "trajectory_msgs/msg/JointTrajectoryPoint",
        fields: &[
            f("positions", "float64[]"),
            f("velocities", "float64[]"),
            f("accelerations", "float64[]"),
            f("effort", "float64[]"),
            f("time_from_start", "builtin_interfaces/msg/Duration"),
        ],
    },
    MessageSchema {
        name: JOINT_TRAJECTORY,
        fields: &[
            f("header", HEADER),
            f("joint_names", "string[]"),
            f("points", "trajectory_msgs/msg/JointTrajectoryPoint[]"),
        ],
    },
];

/// The layout of a message type by its fully qualified name.
pub fn schema(name: &str) -> Option<&'static MessageSchema> {
    SCHEMAS.iter().find(|s| s.name == name)
}

/// The nested type a field type refers to (`pkg/msg/Type` without any array suffix), `None`
/// for primitives and strings.
pub fn nested_type(ty: &str) -> Option<&str> {
    let base = ty.split('[').next().unwrap_or(ty);
    base.contains('/').then_some(base)
}

/// Every type `name` references, directly or not, in depth-first order of first use; `None`
/// when `name` or one of its references is unknown.
pub fn dependencies(name: &str) -> Option<Vec<&'static str>> {
    fn visit(name: &str, out: &mut Vec<&'static str>) -> Option<()> {
        for field in schema(name)?.fields {
            if let Some(nested) = nested_type(field.ty) {
                let dep = schema(nested)?;
                if !out.contains(&dep.name) {
                    out.push(dep.name);
                    visit(dep.name, out)?;
                }
            }
        }
        Some(())
    }
    let mut out = Vec::new();
    visit(name, &mut out)?;
    Some(out)
}

/// `pkg/msg/Type` as `.msg` files and bag definitions write it: `pkg/Type`.
fn msg_type_name(ty: &str) -> String {
    ty.replacen("/msg/", "/", 1)
}

/// The `ros2msg` definition rosbag2 stores for a schema name (the message, then each dependency
/// after a separator line), `None` for names this module does not know.
pub fn definition(schema_name: &str) -> Option<String> {
    let fields = |s: &MessageSchema| -> String {
        s.fields
            .iter()
            .map(|f| format!("{} {}\n", msg_type_name(f.ty), f.name))
            .collect()
    };
    let top = schema(schema_name)?;
    let mut out = fields(top);
    for dep in dependencies(schema_name)? {
        let s = schema(dep)?;
        out.push_str(SEP);
        out.push_str(&format!("MSG: {}\n", msg_type_name(s.name)));
        out.push_str(&fields(s));
    }
    Some(out)
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// `stamp.sec`.
    pub sec: i32,
    /// `stamp.nanosec`.
    pub nanosec: u32,
    /// `frame_id`.
    pub frame_id: String,
}

impl Header {
    /// A header at `stamp_ns` (saturating at `i32::MAX` seconds).
    pub fn new(stamp_ns: u64, frame_id: impl Into<String>) -> Self {
        Self {
            sec: i32::try_from(stamp_ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (stamp_ns % 1_000_000_000) as u32,
            frame_id: frame_id.into(),
        }
    }

    /// The stamp in nanoseconds; `None` for negative or malformed stamps.
    pub fn stamp_ns(&self) -> Option<u64> {
        if self.nanosec >= 1_000_000_000 {
            return None;
        }
        let sec = u64::try_from(self.sec).ok()?;
        Some(sec * 1_000_000_000 + u64::from(self.nanosec))
    }

    fn read(r: &mut CdrReader<'_>) -> CdrResult<Self> {
        Ok(Self {
            sec: r.i32()?,
            nanosec: r.u32()?,
            frame_id: r.string()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.sec);
        w.u32(self.nanosec);
        w.string(&self.frame_id);
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Image {
    /// Header: capture stamp and optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`32FC1`, `16UC1`, ...).
    pub encoding: String,
    /// Whether multi-byte pixels are big endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// Pixel bytes.
    pub data: Vec<u8>,
}

impl Image {
    /// Decodes a CDR payload.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            height: r.u32()?,
            width: r.u32()?,
            encoding: r.string()?,
            is_bigendian: r.u8()?,
            step: r.u32()?,
            data: r.bytes()?.to_vec(),
        })
    }

    /// Encodes to an XCDR1 payload in the given byte order.
    pub fn encode(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes(&self.data);
        w.finish()
    }

    /// A `32FC1` image in metres as `pico_flexx_driver` publishes it (invalid pixels 0).
    pub fn depth_32fc1(header: Header, width: u32, height: u32, depth_m: &[f32]) -> Self {
        let data = depth_m
            .iter()
            .flat_map(|d| if d.is_finite() { *d } else { 0.0 }.to_le_bytes())
            .collect();
        Self {
            header,
            height,
            width,
            encoding: "32FC1".to_owned(),
            is_bigendian: 0,
            step: 4 * width,
            data,
        }
    }

    /// A `16UC1` image in millimetres (invalid pixels 0).
    pub fn depth_16uc1(header: Header, width: u32, height: u32, depth_m: &[f32]) -> Self {
        let data = depth_m
            .iter()
            .flat_map(|d| {
                let mm = if d.is_finite() {
                    (d * 1000.0).round().clamp(0.0, 65535.0) as u16
                } else {
                    0
                };
                mm.to_le_bytes()
            })
            .collect();
        Self {
            header,
            height,
            width,
            encoding: "16UC1".to_owned(),
            is_bigendian: 0,
            step: 2 * width,
            data,
        }
    }
}

/// `sensor_msgs/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegionOfInterest {
    /// Leftmost column.
    pub x_offset: u32,
    /// Top row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether to rectify.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraInfoMsg {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Distortion model.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsics, row-major.
    pub k: [f64; 9],
    /// Rectification, row-major.
    pub r: [f64; 9],
    /// Projection, row-major 3x4.
    pub p: [f64; 12],
    /// Horizontal binning.
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

impl CameraInfoMsg {
    /// Decodes a CDR payload.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            height: r.u32()?,
            width: r.u32()?,
            distortion_model: r.string()?,
            d: r.f64_seq()?,
            k: r.f64_array()?,
            r: r.f64_array()?,
            p: r.f64_array()?,
            binning_x: r.u32()?,
            binning_y: r.u32()?,
            roi: RegionOfInterest {
                x_offset: r.u32()?,
                y_offset: r.u32()?,
                height: r.u32()?,
                width: r.u32()?,
                do_rectify: r.u8()? != 0,
            },
        })
    }

    /// Encodes to an XCDR1 payload in the given byte order.
    pub fn encode(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        w.u32(self.roi.x_offset);
        w.u32(self.roi.y_offset);
        w.u32(self.roi.height);
        w.u32(self.roi.width);
        w.u8(u8::from(self.roi.do_rectify));
        w.finish()
    }

    /// The message for a camera model: `R` identity, `P = [K | 0]`.
    pub fn from_camera_info(stamp_ns: u64, info: &membrane_core::frame::CameraInfo) -> Self {
        let k = info.k;
        Self {
            header: Header::new(stamp_ns, info.frame_id.clone()),
            height: info.height as u32,
            width: info.width as u32,
            distortion_model: info.distortion_model.clone(),
            d: info.d.clone(),
            k,
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
            ],
            ..Self::default()
        }
    }
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WrenchStamped {
    /// Header.
    pub header: Header,
    /// Force, N.
    pub force: [f64; 3],
    /// Torque, N m.
    pub torque: [f64; 3],
}

impl WrenchStamped {
    /// Decodes a CDR payload.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            force: r.f64_array()?,
            torque: r.f64_array()?,
        })
    }

    /// Encodes to an XCDR1 payload in the given byte order.
    pub fn encode(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        self.header.write(&mut w);
        w.f64_array(&self.force);
        w.f64_array(&self.torque);
        w.finish()
    }
}

/// A ROS 2 message type with its CDR codec.
pub trait Message: Sized {
    /// Fully qualified type name, `pkg/msg/Type` (a key of [`schema`]).
    const TYPE_NAME: &'static str;

    /// Decodes a CDR payload (with its encapsulation header).
    fn decode_cdr(bytes: &[u8]) -> CdrResult<Self>;

    /// Encodes to an XCDR1 payload in the given byte order.
    fn encode_cdr(&self, endian: Endian) -> Vec<u8>;
}

macro_rules! impl_message {
    ($t:ty, $name:expr) => {
        impl Message for $t {
            const TYPE_NAME: &'static str = $name;
            fn decode_cdr(bytes: &[u8]) -> CdrResult<Self> {
                <$t>::decode(bytes)
            }
            fn encode_cdr(&self, endian: Endian) -> Vec<u8> {
                self.encode(endian)
            }
        }
    };
}

impl_message!(Image, IMAGE);
impl_message!(CameraInfoMsg, CAMERA_INFO);
impl_message!(WrenchStamped, WRENCH_STAMPED);
impl_message!(PoseStamped, POSE_STAMPED);
impl_message!(TfMessage, TF_MESSAGE);
impl_message!(JointState, JOINT_STATE);
impl_message!(JointTrajectory, JOINT_TRAJECTORY);

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, `[0, 1e9)`.
    pub nanosec: u32,
}

impl Duration {
    /// A duration of `ns` nanoseconds (saturating at `i32::MAX` seconds).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    fn read(r: &mut CdrReader<'_>) -> CdrResult<Self> {
        Ok(Self {
            sec: r.i32()?,
            nanosec: r.u32()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseStamped {
    /// Header: stamp and the frame the pose is expressed in.
    pub header: Header,
    /// `pose.position` (x, y, z), metres.
    pub position: [f64; 3],
    /// `pose.orientation` (x, y, z, w).
    pub orientation: [f64; 4],
}

impl PoseStamped {
    /// Decodes a CDR payload.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            position: r.f64_array()?,
            orientation: r.f64_array()?,
        })
    }

    /// Encodes to an XCDR1 payload in the given byte order.
    pub fn encode(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        self.header.write(&mut w);
        w.f64_array(&self.position);
        w.f64_array(&self.orientation);
        w.finish()
    }
}

/// `geometry_msgs/msg/TransformStamped`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    /// Header: stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// `transform.translation` (x, y, z), metres.
    pub translation: [f64; 3],
    /// `transform.rotation` (x, y, z, w).
    pub rotation: [f64; 4],
}

impl TransformStamped {
    /// Smallest encoding: empty strings, seven `float64`.
    const MIN_BYTES: usize = 4 + 4 + 4 + 4 + 7 * 8;

    fn read(r: &mut CdrReader<'_>) -> CdrResult<Self> {
        Ok(Self {
            header: Header::read(r)?,
            child_frame_id: r.string()?,
            translation: r.f64_array()?,
            rotation: r.f64_array()?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(&self.child_frame_id);
        w.f64_array(&self.translation);
        w.f64_array(&self.rotation);
    }
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    /// Decodes a CDR payload.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        let n = r.seq_len(TransformStamped::MIN_BYTES, "transforms")?;
        let transforms = (0..n)
            .map(|_| TransformStamped::read(&mut r))
            .collect::<CdrResult<_>>()?;
        Ok(Self { transforms })
    }

    /// Encodes to an XCDR1 payload in the given byte order.
    pub fn encode(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        w.seq_len(self.transforms.len());
        for t in &self.transforms {
            t.write(&mut w);
        }
        w.finish()
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (m or rad), empty or one per name.
    pub position: Vec<f64>,
    /// Velocities, empty or one per name.
    pub velocity: Vec<f64>,
    /// Efforts, empty or one per name.
    pub effort: Vec<f64>,
}

impl JointState {
    /// Decodes a CDR payload.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            name: r.string_seq()?,
            position: r.f64_seq()?,
            velocity: r.f64_seq()?,
            effort: r.f64_seq()?,
        })
    }

    /// Encodes to an XCDR1 payload in the given byte order.
    pub fn encode(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        self.header.write(&mut w);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
        w.finish()
    }
}

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointTrajectoryPoint {
    /// Positions, one per joint.
    pub positions: Vec<f64>,
    /// Velocities, empty or one per joint.
    pub velocities: Vec<f64>,
    /// Accelerations, empty or one per joint.
    pub accelerations: Vec<f64>,
    /// Efforts, empty or one per joint.
    pub effort: Vec<f64>,
    /// When to reach the point, from the trajectory's start.
    pub time_from_start: Duration,
}

impl JointTrajectoryPoint {
    /// Smallest encoding: four empty sequences and a duration.
    const MIN_BYTES: usize = 4 * 4 + 8;

    fn read(r: &mut CdrReader<'_>) -> CdrResult<Self> {
        Ok(Self {
            positions: r.f64_seq()?,
            velocities: r.f64_seq()?,
            accelerations: r.f64_seq()?,
            effort: r.f64_seq()?,
            time_from_start: Duration::read(r)?,
        })
    }

    fn write(&self, w: &mut CdrWriter) {
        w.f64_seq(&self.positions);
        w.f64_seq(&self.velocities);
        w.f64_seq(&self.accelerations);
        w.f64_seq(&self.effort);
        self.time_from_start.write(w);
    }
}

/// `trajectory_msgs/msg/JointTrajectory`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointTrajectory {
    /// Header (a zero stamp means "start now").
    pub header: Header,
    /// Joint names.
    pub joint_names: Vec<String>,
    /// Points.
    pub points: Vec<JointTrajectoryPoint>,
}

impl JointTrajectory {
    /// Decodes a CDR payload.
    pub fn decode(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        let header = Header::read(&mut r)?;
        let joint_names = r.string_seq()?;
        let n = r.seq_len(JointTrajectoryPoint::MIN_BYTES, "points")?;
        let points = (0..n)
            .map(|_| JointTrajectoryPoint::read(&mut r))
            .collect::<CdrResult<_>>()?;
        Ok(Self {
            header,
            joint_names,
            points,
        })
    }

    /// Encodes to an XCDR1 payload in the given byte order.
    pub fn encode(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        self.header.write(&mut w);
        w.string_seq(&self.joint_names);
        w.seq_len(self.points.len());
        for p in &self.points {
            p.write(&mut w);
        }
        w.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `WrenchStamped{stamp 1.5 s, "ft", force (1,2,3), torque (4,5,6)}` computed by hand.
    fn hand_wrench_le() -> Vec<u8> {
        let mut b = vec![0x00, 0x01, 0x00, 0x00]; // CDR_LE
        b.extend_from_slice(&1i32.to_le_bytes()); // sec at 0
        b.extend_from_slice(&500_000_000u32.to_le_bytes()); // nanosec at 4
        b.extend_from_slice(&[3, 0, 0, 0, b'f', b't', 0]); // frame_id at 8..15
        b.push(0); // pad 15 -> 16 for float64
        for v in [1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b
    }

    #[test]
    fn wrench_stamped_matches_hand_computed_bytes() {
        let msg = WrenchStamped {
            header: Header::new(1_500_000_000, "ft"),
            force: [1.0, 2.0, 3.0],
            torque: [4.0, 5.0, 6.0],
        };
        assert_eq!(msg.encode(Endian::Little), hand_wrench_le());
        assert_eq!(WrenchStamped::decode(&hand_wrench_le()).unwrap(), msg);
        assert_eq!(msg.header.stamp_ns(), Some(1_500_000_000));
    }

    #[test]
    fn big_endian_wrench_matches_hand_computed_bytes() {
        let mut b = vec![0x00, 0x00, 0x00, 0x00]; // CDR_BE
        b.extend_from_slice(&7i32.to_be_bytes());
        b.extend_from_slice(&9u32.to_be_bytes());
        b.extend_from_slice(&[0, 0, 0, 1, 0]); // empty frame_id: length 1, NUL; ends at 13
        b.extend_from_slice(&[0, 0, 0]); // pad to 16
        for v in [-1.0f64, 0.0, 0.5, 0.0, 0.0, 2.0] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        let msg = WrenchStamped::decode(&b).unwrap();
        assert_eq!(msg.header.stamp_ns(), Some(7_000_000_009));
        assert_eq!(msg.force, [-1.0, 0.0, 0.5]);
        assert_eq!(msg.torque, [0.0, 0.0, 2.0]);
        assert_eq!(msg.encode(Endian::Big), b);
    }

    #[test]
    fn image_matches_hand_computed_bytes() {
        let img = Image::depth_16uc1(Header::new(0, "c"), 2, 1, &[0.25, f32::NAN]);
        let mut b = vec![0x00, 0x01, 0x00, 0x00];
        b.extend_from_slice(&[0; 8]); // stamp
        b.extend_from_slice(&[2, 0, 0, 0, b'c', 0]); // frame_id at 8..14
        b.extend_from_slice(&[0, 0]); // pad to 16
        b.extend_from_slice(&1u32.to_le_bytes()); // height at 16
        b.extend_from_slice(&2u32.to_le_bytes()); // width at 20
        b.extend_from_slice(&[6, 0, 0, 0, b'1', b'6', b'U', b'C', b'1', 0]); // at 24..34
        b.push(0); // is_bigendian at 34
        b.push(0); // pad to 36
        b.extend_from_slice(&4u32.to_le_bytes()); // step at 36
        b.extend_from_slice(&4u32.to_le_bytes()); // data length at 40
        b.extend_from_slice(&[250, 0, 0, 0]); // 250 mm, invalid 0
        assert_eq!(img.encode(Endian::Little), b);
        assert_eq!(Image::decode(&b).unwrap(), img);
    }

    #[test]
    fn camera_info_round_trips_in_both_orders() {
        let info = membrane_core::frame::CameraInfo::pico_flexx("cam");
        let msg = CameraInfoMsg::from_camera_info(42, &info);
        for endian in [Endian::Little, Endian::Big] {
            let back = CameraInfoMsg::decode(&msg.encode(endian)).unwrap();
            assert_eq!(back, msg);
        }
        // Truncated payloads are errors, not panics.
        let bytes = msg.encode(Endian::Little);
        for cut in [3, 10, 40, bytes.len() - 1] {
            assert!(CameraInfoMsg::decode(&bytes[..cut]).is_err());
        }
    }

    fn sample_header() -> Header {
        Header::new(1_234_567_890_123, "world")
    }

    /// Every message type round-trips in both byte orders, and every cut of its payload is an
    /// error, not a panic.
    #[test]
    fn every_message_type_round_trips() {
        fn check<M: Message + PartialEq + std::fmt::Debug>(msg: M) {
            for endian in [Endian::Little, Endian::Big] {
                let bytes = msg.encode_cdr(endian);
                assert_eq!(M::decode_cdr(&bytes).unwrap(), msg, "{}", M::TYPE_NAME);
                for cut in 0..bytes.len() {
                    if let Ok(short) = M::decode_cdr(&bytes[..cut]) {
                        // Only a prefix that still decodes to a complete message is allowed:
                        // a payload ending exactly after an empty trailing sequence.
                        assert_ne!(short, msg, "{} cut at {cut}", M::TYPE_NAME);
                    }
                }
            }
        }
        check(Image::depth_32fc1(
            sample_header(),
            2,
            2,
            &[0.1, 0.2, f32::NAN, 0.4],
        ));
        check(Image::depth_16uc1(sample_header(), 3, 1, &[0.1, 0.25, 0.0]));
        check(CameraInfoMsg::from_camera_info(
            5,
            &membrane_core::frame::CameraInfo::pinhole("cam", 4, 3, 100.0),
        ));
        check(WrenchStamped {
            header: sample_header(),
            force: [1.0, -2.0, 3.5],
            torque: [0.1, 0.2, -0.3],
        });
        check(PoseStamped {
            header: sample_header(),
            position: [0.5, -0.25, 0.75],
            orientation: [0.0, 0.0, 0.6, 0.8],
        });
        check(TfMessage {
            transforms: vec![
                TransformStamped {
                    header: sample_header(),
                    child_frame_id: "grasp_frame".into(),
                    translation: [1.0, 2.0, 3.0],
                    rotation: [0.0, 0.0, 0.0, 1.0],
                },
                TransformStamped {
                    header: Header::new(7, "a"),
                    child_frame_id: "bc".into(),
                    translation: [0.0; 3],
                    rotation: [1.0, 0.0, 0.0, 0.0],
                },
            ],
        });
        check(JointState {
            header: sample_header(),
            name: vec!["finger_joint".into(), "j2".into()],
            position: vec![0.01, -1.5],
            velocity: vec![],
            effort: vec![2.0, 3.0],
        });
        check(JointTrajectory {
            header: Header::default(),
            joint_names: vec!["finger_joint".into()],
            points: vec![JointTrajectoryPoint {
                positions: vec![0.02],
                time_from_start: Duration::from_ns(500_000_000),
                ..JointTrajectoryPoint::default()
            }],
        });
    }

    /// Wrong encodings are errors naming the representation; every single-byte corruption of
    /// a valid payload of every type decodes or is an error, never a panic.
    #[test]
    fn wrong_encodings_and_corrupted_payloads_are_errors_not_panics() {
        fn check<M: Message>(msg: M) {
            let good = msg.encode_cdr(Endian::Little);
            // PL_CDR (BE, LE), delimited and parameter-list XCDR2, an unknown id.
            for id in [
                [0x00, 0x02],
                [0x00, 0x03],
                [0x00, 0x08],
                [0x00, 0x0b],
                [0x12, 0x34],
            ] {
                let mut bad = good.clone();
                bad[..2].copy_from_slice(&id);
                let e = M::decode_cdr(&bad).err().map(|e| e.to_string());
                assert!(
                    e.as_deref().is_some_and(|e| e.contains("representation")),
                    "{} with id {id:02x?}: {e:?}",
                    M::TYPE_NAME
                );
            }
            for i in 4..good.len() {
                for v in [0x00, 0x7f, 0x80, 0xff] {
                    let mut bad = good.clone();
                    bad[i] = v;
                    let _ = M::decode_cdr(&bad);
                    bad.truncate(i + 1);
                    let _ = M::decode_cdr(&bad);
                }
            }
        }
        check(Image::depth_16uc1(sample_header(), 3, 2, &[0.1; 6]));
        check(CameraInfoMsg::from_camera_info(
            5,
            &membrane_core::frame::CameraInfo::pinhole("cam", 4, 3, 100.0),
        ));
        check(WrenchStamped {
            header: sample_header(),
            force: [1.0; 3],
            torque: [0.5; 3],
        });
        check(PoseStamped {
            header: sample_header(),
            position: [0.5; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
        });
        check(TfMessage {
            transforms: vec![TransformStamped {
                header: sample_header(),
                child_frame_id: "grasp_frame".into(),
                translation: [1.0, 2.0, 3.0],
                rotation: [0.0, 0.0, 0.0, 1.0],
            }],
        });
        check(JointState {
            header: sample_header(),
            name: vec!["finger_joint".into()],
            position: vec![0.01],
            velocity: vec![0.0],
            effort: vec![2.0],
        });
        check(JointTrajectory {
            header: Header::default(),
            joint_names: vec!["finger_joint".into()],
            points: vec![JointTrajectoryPoint {
                positions: vec![0.02],
                time_from_start: Duration::from_ns(500_000_000),
                ..JointTrajectoryPoint::default()
            }],
        });
    }

    #[test]
    fn pose_stamped_matches_hand_computed_bytes() {
        let msg = PoseStamped {
            header: Header::new(2_000_000_003, "w"),
            position: [1.0, 2.0, 3.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
        };
        let mut b = vec![0x00, 0x01, 0x00, 0x00];
        b.extend_from_slice(&2i32.to_le_bytes());
        b.extend_from_slice(&3u32.to_le_bytes());
        b.extend_from_slice(&[2, 0, 0, 0, b'w', 0]); // frame_id at 8..14
        b.extend_from_slice(&[0, 0]); // pad to 16
        for v in [1.0f64, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        assert_eq!(msg.encode(Endian::Little), b);
    }

    #[test]
    fn lying_sequence_counts_are_errors() {
        // A TFMessage claiming 2^31 transforms in 8 bytes.
        let bytes = [0, 1, 0, 0, 0, 0, 0, 0x80, 0, 0, 0, 0];
        assert!(TfMessage::decode(&bytes).is_err());
        let mut w = CdrWriter::new_le();
        Header::default().write(&mut w);
        w.seq_len(0);
        w.seq_len(1_000_000);
        assert!(JointTrajectory::decode(&w.finish()).is_err());
    }

    #[test]
    fn every_schema_reference_resolves() {
        for s in SCHEMAS {
            assert!(dependencies(s.name).is_some(), "{}", s.name);
        }
        assert_eq!(
            dependencies(TF_MESSAGE).unwrap(),
            [
                "geometry_msgs/msg/TransformStamped",
                HEADER,
                "builtin_interfaces/msg/Time",
                "geometry_msgs/msg/Transform",
                "geometry_msgs/msg/Vector3",
                "geometry_msgs/msg/Quaternion",
            ]
        );
        assert_eq!(nested_type("float64[9]"), None);
        assert_eq!(
            nested_type("trajectory_msgs/msg/JointTrajectoryPoint[]"),
            Some("trajectory_msgs/msg/JointTrajectoryPoint")
        );
    }

    #[test]
    fn definitions_name_their_dependencies() {
        assert_eq!(
            definition(WRENCH_STAMPED).unwrap(),
            format!(
                "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n{SEP}MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n{SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n{SEP}MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n{SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
            )
        );
        assert!(definition(IMAGE).unwrap().contains("MSG: std_msgs/Header"));
        assert!(
            definition(WRENCH_STAMPED)
                .unwrap()
                .contains("MSG: geometry_msgs/Vector3")
        );
        assert!(definition("foo/msg/Bar").is_none());
    }
}
