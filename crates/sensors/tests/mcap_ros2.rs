//! rosbag2-style MCAP files (`ros2msg` schemas, `cdr` messages) as `pico_flexx_driver` and F/T
//! drivers record them: decoding, replay and the errors for bad frames.

use membrane_core::{CameraInfo, DepthCamera, Error, WrenchSensor};
use membrane_sensors::record::cdr::Endian;
use membrane_sensors::record::ros2::{self, CameraInfoMsg, Header, Image, WrenchStamped};
use membrane_sensors::record::{ChannelKind, McapReader, ReplayCamera, ReplayWrench, decode};
use std::collections::BTreeMap;
use std::path::Path;

/// A minimal rosbag2 MCAP writer: one channel per (topic, schema), messages in order.
struct Bag {
    writer: mcap::Writer<std::io::BufWriter<std::fs::File>>,
    channels: BTreeMap<String, u16>,
}

impl Bag {
    fn create(path: &Path) -> Self {
        let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .create(file)
            .unwrap();
        Self {
            writer,
            channels: BTreeMap::new(),
        }
    }

    fn write(&mut self, topic: &str, schema_name: &str, stamp_ns: u64, data: &[u8]) {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let def = ros2::definition(schema_name).unwrap();
                let schema = self
                    .writer
                    .add_schema(schema_name, ros2::SCHEMA_ENCODING_ROS2MSG, def.as_bytes())
                    .unwrap();
                let mut meta = BTreeMap::new();
                meta.insert("offered_qos_profiles".to_owned(), String::new());
                let id = self
                    .writer
                    .add_channel(schema, topic, ros2::MESSAGE_ENCODING_CDR, &meta)
                    .unwrap();
                self.channels.insert(topic.to_owned(), id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: 0,
            log_time: stamp_ns + 100,
            publish_time: stamp_ns + 100,
        };
        self.writer.write_to_known_channel(&header, data).unwrap();
    }

    fn finish(mut self) {
        self.writer.finish().unwrap();
    }
}

const W: u32 = 6;
const H: u32 = 4;

fn depth(i: u64) -> Vec<f32> {
    (0..W * H)
        .map(|p| {
            if p == 3 {
                f32::NAN
            } else {
                0.030 + 0.001 * (p as f32) + 0.002 * i as f32
            }
        })
        .collect()
}

fn pico_bag(path: &Path) {
    let mut bag = Bag::create(path);
    let info = CameraInfo::pinhole("pico_flexx_optical_frame", W as usize, H as usize, 30.0);
    bag.write(
        "/pico_flexx/camera_info",
        ros2::CAMERA_INFO,
        0,
        &CameraInfoMsg::from_camera_info(0, &info).encode(Endian::Little),
    );
    for i in 0..3u64 {
        let stamp = 1_000_000_000 + i * 50_000_000;
        let header = Header::new(stamp, "pico_flexx_optical_frame");
        let f32_img = Image::depth_32fc1(header.clone(), W, H, &depth(i));
        // Alternate byte orders: rosbag2 from a big-endian host.
        let endian = if i == 1 { Endian::Big } else { Endian::Little };
        bag.write(
            "/pico_flexx/image_depth",
            ros2::IMAGE,
            stamp,
            &f32_img.encode(endian),
        );
        let u16_img = Image::depth_16uc1(header, W, H, &depth(i));
        bag.write(
            "/pico_flexx/image_depth_mm",
            ros2::IMAGE,
            stamp,
            &u16_img.encode(endian),
        );
        let wrench = WrenchStamped {
            header: Header::new(stamp, "ft_sensor"),
            force: [0.5, -0.25, 10.0 + i as f64],
            torque: [0.0, 0.01, 0.0],
        };
        bag.write(
            "/ft/wrench",
            ros2::WRENCH_STAMPED,
            stamp,
            &wrench.encode(endian),
        );
    }
    bag.finish();
}

#[test]
fn pico_flexx_and_ft_bags_decode() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pico.mcap");
    pico_bag(&path);
    let msgs: Vec<_> = McapReader::open(&path)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(msgs.len(), 1 + 3 * 3);
    let mut index: BTreeMap<String, u64> = BTreeMap::new();
    for m in &msgs {
        let i = index.entry(m.channel.topic.clone()).or_default();
        match (m.channel.topic.as_str(), ChannelKind::of(&m.channel)) {
            ("/pico_flexx/image_depth", ChannelKind::Depth) => {
                let f = decode::depth_frame(m, *i).unwrap();
                assert_eq!((f.width, f.height, f.seq), (6, 4, *i));
                assert_eq!(f.stamp_sensor_ns, 1_000_000_000 + *i * 50_000_000);
                assert_eq!(f.stamp_host_ns, f.stamp_sensor_ns + 100);
                assert!(f.depth_m[3].is_nan(), "0 -> NaN");
                for (p, (a, b)) in f.depth_m.iter().zip(depth(*i)).enumerate() {
                    assert!(p == 3 || *a == b);
                }
            }
            ("/pico_flexx/image_depth_mm", ChannelKind::Depth) => {
                let f = decode::depth_frame(m, *i).unwrap();
                assert!(f.depth_m[3].is_nan());
                for (p, (a, b)) in f.depth_m.iter().zip(depth(*i)).enumerate() {
                    assert!(p == 3 || (a - b).abs() < 0.6e-3, "{a} vs {b}: mm quantised");
                }
            }
            ("/ft/wrench", ChannelKind::Wrench) => {
                let s = decode::wrench_sample(m, *i).unwrap();
                assert_eq!(s.frame_id, "ft_sensor");
                assert_eq!(s.wrench.force_n.z, 10.0 + *i as f64);
                assert_eq!(s.wrench.torque_nm.y, 0.01);
            }
            ("/pico_flexx/camera_info", ChannelKind::CameraInfo) => {
                let c = decode::camera_info(m, *i).unwrap();
                assert_eq!(
                    c,
                    CameraInfo::pinhole("pico_flexx_optical_frame", 6, 4, 30.0)
                );
            }
            other => panic!("unexpected channel {other:?}"),
        }
        *i += 1;
    }
}

#[test]
fn ros_bags_replay_through_the_traits() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pico.mcap");
    pico_bag(&path);
    let mut cam = ReplayCamera::open(&path, "/pico_flexx/image_depth_mm").unwrap();
    assert_eq!(cam.camera_info().frame_id, "pico_flexx_optical_frame");
    for i in 0..3 {
        assert_eq!(cam.capture().unwrap().seq, i);
    }
    assert!(matches!(cam.capture(), Err(Error::EndOfStream { .. })));
    assert!(matches!(cam.capture(), Err(Error::EndOfStream { .. })));

    let mut ft = ReplayWrench::open(&path, "/ft/wrench").unwrap();
    assert_eq!(ft.frame_id(), "ft_sensor");
    ft.bias().unwrap();
    // The first sample is still returned, zeroed by the bias taken on it.
    assert_eq!(ft.read().unwrap().wrench.force_n.norm(), 0.0);
    assert_eq!(ft.read().unwrap().wrench.force_n.z, 1.0);
    ft.bias().unwrap();
    assert_eq!(ft.read().unwrap().wrench.force_n.z, 1.0);
    assert!(matches!(ft.read(), Err(Error::EndOfStream { .. })));

    assert!(ReplayWrench::open(&path, "/nope").is_err());
    assert!(ReplayCamera::open(&path, "/nope").is_err());
}

/// Wrong sizes, wrong encodings and all-invalid frames are errors naming channel and index.
#[test]
fn bad_frames_name_channel_and_index() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let mut bag = Bag::create(&path);
    let header = Header::new(5, "cam");
    let good = Image::depth_32fc1(header.clone(), W, H, &depth(0));
    let mut short = good.clone();
    short.data.truncate(10);
    let mut rgb = good.clone();
    rgb.encoding = "rgb8".into();
    let nan = Image::depth_32fc1(header.clone(), W, H, &[f32::NAN; (W * H) as usize]);
    let mut narrow_step = good.clone();
    narrow_step.step = 4 * W - 1;
    let frames = [good, short, rgb, nan, narrow_step];
    for img in &frames {
        bag.write("/d", ros2::IMAGE, 5, &img.encode(Endian::Little));
    }
    // Not even CDR.
    bag.write("/d", ros2::IMAGE, 5, &[1, 2]);
    bag.finish();

    let msgs: Vec<_> = McapReader::open(&path)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert!(decode::depth_frame(&msgs[0], 0).is_ok());
    let expect = [
        "needs 96 bytes",
        "unsupported depth encoding",
        "no valid pixel",
        "step",
        "encapsulation",
    ];
    for (i, want) in expect.iter().enumerate() {
        let index = i as u64 + 1;
        let err = decode::depth_frame(&msgs[index as usize], index).unwrap_err();
        match &err {
            Error::Decode {
                channel,
                index: got,
                ..
            } => {
                assert_eq!((channel.as_str(), *got), ("/d", index));
            }
            other => panic!("{other}"),
        }
        let text = err.to_string();
        assert!(text.contains(want), "{text}");
        assert!(text.contains("channel /d, message"), "{text}");
    }
    // Decoding a frame as a wrench is refused, naming the schema.
    let err = decode::wrench_sample(&msgs[0], 0).unwrap_err().to_string();
    assert!(err.contains("sensor_msgs/msg/Image"), "{err}");
}
