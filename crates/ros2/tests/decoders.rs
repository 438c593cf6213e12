//! Every decoder of what arrives from the Zenoh network, over many random and corrupted
//! inputs (the in-CI stand-in for the cargo-fuzz targets of `crates/ros2/fuzz` and
//! `crates/sensors/fuzz`): the CDR payload of each message type a subscription decodes, the
//! simulator's side channel (ground truth, feeder requests), rmw_zenoh attachments, sample keys
//! and liveliness tokens. Each input is a value or an error, never a panic; what decodes
//! re-encodes to what decodes to the same bytes.

use membrane_ros2::attachment::Attachment;
use membrane_ros2::keyexpr::parse_topic_key;
use membrane_ros2::liveliness::Entity;
use membrane_ros2::sim::{FeederRequest, GroundTruthMsg, InkRle, StringMsg, WorldTruth};
use membrane_sensors::record::cdr::Endian;
use membrane_sensors::record::ros2::{
    CameraInfoMsg, Header, Image, JointState, JointTrajectory, JointTrajectoryPoint, Message,
    PoseStamped, TfMessage, TransformStamped, WrenchStamped,
};

/// xorshift64*: a seeded stream of bytes, so a failure repeats.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Random inputs around `valid`: every cut, single-byte corruptions, bursts of random bytes,
/// splices with random tails, and wholly random buffers.
fn inputs(valid: &[u8], rng: &mut Rng) -> Vec<Vec<u8>> {
    let mut out = vec![valid.to_vec()];
    for cut in 0..valid.len() {
        out.push(valid[..cut].to_vec());
    }
    for _ in 0..300 {
        let mut v = valid.to_vec();
        if !v.is_empty() {
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(v.len());
                v[i] = rng.next() as u8;
            }
        }
        out.push(v);
        let mut s = valid[..rng.below(valid.len() + 1)].to_vec();
        s.extend((0..rng.below(64)).map(|_| rng.next() as u8));
        out.push(s);
        // Lengths and counts are u32s: put large ones where they may be read.
        let mut l = valid.to_vec();
        if l.len() >= 8 {
            let i = 4 + rng.below(l.len() - 7) / 4 * 4;
            l[i..i + 4].copy_from_slice(&(rng.next() as u32 | 0x8000_0000).to_le_bytes());
        }
        out.push(l);
        out.push((0..rng.below(256)).map(|_| rng.next() as u8).collect());
    }
    out
}

fn check<M: Message>(valid: &M, rng: &mut Rng) -> usize {
    let mut decoded = 0;
    for endian in [Endian::Little, Endian::Big] {
        for input in inputs(&valid.encode_cdr(endian), rng) {
            if let Ok(m) = M::decode_cdr(&input) {
                decoded += 1;
                let bytes = m.encode_cdr(Endian::Little);
                let again = M::decode_cdr(&bytes).expect("a re-encoded message decodes");
                assert_eq!(again.encode_cdr(Endian::Little), bytes, "{}", M::TYPE_NAME);
            }
        }
    }
    assert!(decoded >= 2, "{}: the valid payloads decode", M::TYPE_NAME);
    decoded
}

#[test]
fn cdr_decoders_of_every_subscribed_type_survive_corrupted_payloads() {
    let mut rng = Rng(0x5eed_cafe);
    let header = Header::new(1_234_567_890, "pico_flexx_left_optical_frame");
    check(
        &Image::depth_32fc1(header.clone(), 3, 2, &[0.1, 0.2, f32::NAN, 0.3, 0.0, 0.5]),
        &mut rng,
    );
    check(
        &CameraInfoMsg::from_camera_info(
            7,
            &membrane_core::CameraInfo::pinhole("left", 224, 171, 200.0),
        ),
        &mut rng,
    );
    check(
        &WrenchStamped {
            header: header.clone(),
            force: [0.1, -2.0, 3.0],
            torque: [0.0, 0.01, -0.02],
        },
        &mut rng,
    );
    check(
        &PoseStamped {
            header: header.clone(),
            position: [0.1, 0.2, 0.3],
            orientation: [0.0, 0.0, 0.0, 1.0],
        },
        &mut rng,
    );
    check(
        &TfMessage {
            transforms: vec![
                TransformStamped {
                    header: header.clone(),
                    child_frame_id: "grasp_frame".into(),
                    translation: [0.0, 0.1, 0.5],
                    rotation: [1.0, 0.0, 0.0, 0.0],
                };
                2
            ],
        },
        &mut rng,
    );
    check(
        &JointState {
            header: header.clone(),
            name: vec!["gripper_finger_joint".into(), "other".into()],
            position: vec![0.02, 1.0],
            velocity: vec![0.0],
            effort: Vec::new(),
        },
        &mut rng,
    );
    check(
        &JointTrajectory {
            header,
            joint_names: vec!["gripper_finger_joint".into()],
            points: vec![JointTrajectoryPoint {
                positions: vec![0.03],
                ..JointTrajectoryPoint::default()
            }],
        },
        &mut rng,
    );
    check(
        &StringMsg {
            data: "{\"op\":\"release\",\"id\":1}".into(),
        },
        &mut rng,
    );
}

/// Random text edits of `valid`: cuts, replaced and inserted characters.
fn texts(valid: &str, rng: &mut Rng) -> Vec<String> {
    const ALPHABET: &[u8] = b"{}[]\",:0123456789-.eE truefalsnul\\abcxyz_/";
    let bytes = valid.as_bytes();
    let mut out = vec![valid.to_owned()];
    for cut in 0..bytes.len() {
        out.push(String::from_utf8_lossy(&bytes[..cut]).into_owned());
    }
    for _ in 0..2000 {
        let mut v = bytes.to_vec();
        for _ in 0..1 + rng.below(3) {
            let c = ALPHABET[rng.below(ALPHABET.len())];
            let i = rng.below(v.len() + 1);
            if rng.next() & 1 == 0 && i < v.len() {
                v[i] = c;
            } else {
                v.insert(i, c);
            }
        }
        out.push(String::from_utf8_lossy(&v).into_owned());
    }
    out
}

#[test]
fn side_channel_parsers_survive_corrupted_json() {
    let mut rng = Rng(0xface_b00c);
    let truth = GroundTruthMsg {
        stamp_ns: 17,
        event_ns: 16,
        commands: 2,
        feeder_done: 3,
        feeder_error: Some("no".into()),
        label: None,
        world: WorldTruth {
            in_hand: Some([0.001, 0.002, 0.3]),
            x_world_grasp: [0.0, 0.1, 0.2, 0.0, 0.0, 0.0, 1.0],
            x_world_grasp_command: [0.0, 0.1, 0.2, 0.0, 0.0, 0.0, 1.0],
            env_force_world_n: [0.0, 0.0, 2.0],
            last_action_failed: false,
            dropped: false,
            ink: Some(InkRle {
                width_px: 40,
                height_px: 30,
                resolution_m: 0.001,
                runs: vec![[3, 4], [100, 20], [1199, 1]],
            }),
            contact: None,
        },
    };
    let mut parsed = 0;
    for text in texts(&serde_json::to_string(&truth).unwrap(), &mut rng) {
        if let Ok(m) = GroundTruthMsg::from_json(&text) {
            parsed += 1;
            if let Some(ink) = &m.world.ink {
                let mask = ink.to_mask().expect("a parsed message's ink is valid");
                assert_eq!(mask.iter().filter(|p| **p).count() as u64, ink.count());
            }
        }
    }
    assert!(parsed >= 1);
    for valid in [
        r#"{"id":4,"op":"feed","tool":"bullet_marker","width_m":0.02,"in_hand":[0.0,0.0,0.1]}"#,
        r#"{"id":5,"op":"move_to","x_world_grasp":[0.0,0.1,0.5,1.0,0.0,0.0,0.0]}"#,
        r#"{"id":6,"op":"release"}"#,
    ] {
        assert!(FeederRequest::from_json(valid).is_ok(), "{valid}");
        for text in texts(valid, &mut rng) {
            let _ = FeederRequest::from_json(&text);
        }
    }
}

#[test]
fn attachments_keys_and_tokens_survive_corrupted_input() {
    let mut rng = Rng(0xdead_beef);
    let valid = Attachment {
        sequence_number: 42,
        source_timestamp_ns: 1_700_000_000_000_000_000,
        source_gid: [7; 16],
    };
    for input in inputs(&valid.encode(), &mut rng) {
        if let Ok(a) = Attachment::decode(&input) {
            assert_eq!(Attachment::decode(&a.encode()).unwrap(), a);
        }
    }
    for key in [
        "11/netft_data/geometry_msgs::msg::dds_::WrenchStamped_/RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
        "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/11/MP/%/%/membrane/%netft_data/geometry_msgs::msg::dds_::WrenchStamped_/RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77/::,7:,:,:,,",
    ] {
        for text in texts(key, &mut rng) {
            let _ = parse_topic_key(&text);
            if let Ok(e) = Entity::parse(&text) {
                let _ = e.keyexpr();
                let _ = e.gid();
            }
        }
    }
}
