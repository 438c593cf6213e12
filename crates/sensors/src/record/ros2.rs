//! ROS 2 messages as rosbag2 stores them in MCAP: schema encoding `ros2msg`, message encoding
//! `cdr`.
//!
//! Covers what `pico_flexx_driver` and the F/T drivers publish: `sensor_msgs/msg/Image` (depth
//! `32FC1` metres or `16UC1` millimetres, 0 = invalid), `sensor_msgs/msg/CameraInfo` and
//! `geometry_msgs/msg/WrenchStamped`. Each message type decodes from and encodes to CDR; the
//! encoders and [`definition`] texts let tests build rosbag2-style files.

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

const SEP: &str =
    "================================================================================\n";

/// The `ros2msg` definition rosbag2 stores for a schema name (the message, then each dependency
/// after a separator line), `None` for names this module does not know.
pub fn definition(schema_name: &str) -> Option<String> {
    let header = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
    let time = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
    let vector3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
    Some(match schema_name {
        IMAGE => format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n{SEP}{header}{SEP}{time}"
        ),
        CAMERA_INFO => format!(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n{SEP}{header}{SEP}{time}{SEP}MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
        ),
        WRENCH_STAMPED => format!(
            "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n{SEP}{header}{SEP}{time}{SEP}MSG: geometry_msgs/Wrench\nVector3 force\nVector3 torque\n{SEP}{vector3}"
        ),
        _ => return None,
    })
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

    #[test]
    fn definitions_name_their_dependencies() {
        assert!(definition(IMAGE).unwrap().contains("MSG: std_msgs/Header"));
        assert!(
            definition(WRENCH_STAMPED)
                .unwrap()
                .contains("MSG: geometry_msgs/Vector3")
        );
        assert!(definition("foo/msg/Bar").is_none());
    }
}
