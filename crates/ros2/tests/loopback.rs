//! The backend over real Zenoh sessions on loopback (127.0.0.1 only): publisher to subscriber,
//! liveliness, stale streams, refused samples, and the bridge driving the backend end to end.
//! Every wait is bounded.

use membrane_core::Side;
use membrane_core::math::{Pose3, Vector3, planar_from_pose};
use membrane_core::{
    ActionBounds, BoundedAction, CameraInfo, DepthCamera, DepthFrame, GripperAction, Robot,
    RobotLimits, Wrench, WrenchSample, WrenchSensor,
};
use membrane_ros2::backend::Ros2Backend;
use membrane_ros2::bridge::{self, BridgeDevices, BridgeRates};
use membrane_ros2::liveliness::{Entity, EntityKind, Qos};
use membrane_ros2::node::{Node, Received};
use membrane_ros2::session::{SessionOptions, resolve};
use membrane_ros2::{KeyMode, Ros2Config};
use membrane_sensors::record::ros2::{
    Header, Image, JointState, TfMessage, TransformStamped, WrenchStamped,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Upper bound of every wait in these tests.
const PATIENCE: Duration = Duration::from_secs(20);

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

/// Two peers on loopback, the second connected to the first.
fn two_sessions() -> (zenoh::Session, zenoh::Session) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let a = resolve(
        &Default::default(),
        None,
        &SessionOptions::peer(std::slice::from_ref(&endpoint), &[]),
    )
    .open()
    .unwrap();
    let b = resolve(
        &Default::default(),
        None,
        &SessionOptions::peer(&[], &[endpoint]),
    )
    .open()
    .unwrap();
    (a, b)
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + PATIENCE;
    while !f() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn wrench_msg(fz: f64) -> WrenchStamped {
    WrenchStamped {
        header: Header::new(1_000, "ft_sensor"),
        force: [0.0, 0.0, fz],
        torque: [0.0; 3],
    }
}

#[test]
fn messages_and_attachments_cross_loopback() {
    let (a, b) = two_sessions();
    let pub_node = Node::new(a, 11, KeyMode::RmwZenoh, "/", "talker").unwrap();
    let sub_node = Node::new(b, 11, KeyMode::RmwZenoh, "/", "listener").unwrap();
    let got = Arc::new(Mutex::new(Vec::new()));
    let g = Arc::clone(&got);
    let _sub = sub_node
        .subscribe::<WrenchStamped, _>("/netft_data", Qos::sensor_data(), move |r| {
            if let Received::Message(m, info) = r {
                g.lock().unwrap().push((m, info));
            }
        })
        .unwrap();
    let publisher = pub_node
        .publisher::<WrenchStamped>("/netft_data", Qos::sensor_data())
        .unwrap();
    assert!(publisher.key().starts_with(
        "11/netft_data/geometry_msgs::msg::dds_::WrenchStamped_/RIHS01_8dc3deaf06b2ab28"
    ));
    // Publish until the subscription is matched and has five samples.
    let mut i = 0.0;
    wait_until("five wrenches", || {
        i += 1.0;
        publisher.publish(&wrench_msg(i)).unwrap();
        got.lock().unwrap().len() >= 5
    });
    let got = got.lock().unwrap();
    let (m, info) = &got[0];
    assert_eq!(m.header.frame_id, "ft_sensor");
    let a0 = info.attachment.unwrap();
    // Sequence numbers count up by one from the publisher's first sample.
    for (k, (m, info)) in got.iter().enumerate() {
        let att = info.attachment.unwrap();
        assert_eq!(att.sequence_number, a0.sequence_number + k as i64);
        assert_eq!(att.source_gid, a0.source_gid);
        assert_eq!(m.force[2], att.sequence_number as f64);
    }
}

#[test]
fn liveliness_tokens_announce_node_publishers_and_subscriptions() {
    let (a, b) = two_sessions();
    let node = Node::new(a, 12, KeyMode::RmwZenoh, "/", "membrane").unwrap();
    let _p = node
        .publisher::<WrenchStamped>("/cmd_wrench", Qos::default())
        .unwrap();
    let _s = node
        .subscribe::<Image, _>("/pico_flexx_left/image_depth", Qos::sensor_data(), |_| {})
        .unwrap();
    let mut kinds = Vec::new();
    wait_until("three tokens", || {
        let replies = b.liveliness().get("@ros2_lv/12/**").wait().unwrap();
        kinds = replies
            .iter()
            .filter_map(|r| r.into_result().ok())
            .map(|s| Entity::parse(s.key_expr().as_str()).unwrap())
            .collect::<Vec<_>>();
        kinds.len() >= 3
    });
    let names: Vec<(EntityKind, Option<String>)> = kinds
        .iter()
        .map(|e| (e.kind, e.topic.as_ref().map(|t| t.name.clone())))
        .collect();
    assert!(names.contains(&(EntityKind::Node, None)));
    assert!(names.contains(&(EntityKind::Publisher, Some("/cmd_wrench".into()))));
    assert!(names.contains(&(
        EntityKind::Subscription,
        Some("/pico_flexx_left/image_depth".into())
    )));
    assert!(kinds.iter().all(|e| e.node_name == "membrane"));
}

/// The publishers of a fake rig: both cameras' info and depth, the wrist wrench, the grasp
/// pose and the gripper's joint, on the topics of `c`.
struct RigPublishers {
    infos: Vec<membrane_ros2::node::Publisher<membrane_sensors::record::ros2::CameraInfoMsg>>,
    depths: Vec<membrane_ros2::node::Publisher<Image>>,
    wrench: membrane_ros2::node::Publisher<WrenchStamped>,
    tf: membrane_ros2::node::Publisher<TfMessage>,
    joints: membrane_ros2::node::Publisher<JointState>,
    joint: String,
    info: CameraInfo,
}

impl RigPublishers {
    fn new(node: &Node, c: &Ros2Config) -> Self {
        use membrane_sensors::record::ros2::CameraInfoMsg;
        let infos = [&c.left, &c.right]
            .iter()
            .map(|cam| {
                node.publisher::<CameraInfoMsg>(&cam.camera_info, Qos::sensor_data())
                    .unwrap()
            })
            .collect();
        let depths = [&c.left, &c.right]
            .iter()
            .map(|cam| {
                node.publisher::<Image>(&cam.depth, Qos::sensor_data())
                    .unwrap()
            })
            .collect();
        Self {
            infos,
            depths,
            wrench: node
                .publisher::<WrenchStamped>(&c.wrench.topic, Qos::sensor_data())
                .unwrap(),
            tf: node
                .publisher::<TfMessage>(&c.pose.topic, Qos::default())
                .unwrap(),
            joints: node
                .publisher::<JointState>(&c.gripper.joint_states, Qos::default())
                .unwrap(),
            joint: c.gripper.joint.clone(),
            info: CameraInfo::pinhole("cam", 4, 3, 100.0),
        }
    }

    /// Both cameras' info and a flat depth image.
    fn cameras(&self) {
        use membrane_sensors::record::ros2::CameraInfoMsg;
        for (i, d) in self.infos.iter().zip(&self.depths) {
            i.publish(&CameraInfoMsg::from_camera_info(1, &self.info))
                .unwrap();
            d.publish(&Image::depth_16uc1(
                Header::new(1, "cam"),
                4,
                3,
                &[0.05; 12],
            ))
            .unwrap();
        }
    }

    /// The grasp pose at height `z_m`.
    fn pose(&self, z_m: f64) {
        self.tf
            .publish(&TfMessage {
                transforms: vec![TransformStamped {
                    header: Header::new(1, "world"),
                    child_frame_id: "grasp_frame".into(),
                    translation: [0.1, 0.2, z_m],
                    rotation: [0.0, 0.0, 0.0, 1.0],
                }],
            })
            .unwrap();
    }

    /// The gripper's joint at 20 mm.
    fn joint(&self) {
        self.joints
            .publish(&JointState {
                header: Header::new(1, ""),
                name: vec![self.joint.clone()],
                position: vec![0.02],
                ..JointState::default()
            })
            .unwrap();
    }
}

/// A publishing thread that stops and is joined when dropped.
struct Publishing {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Publishing {
    /// Runs `tick` every `period` until dropped (or for three patience spans at most).
    fn spawn(period: Duration, mut tick: impl FnMut() + Send + 'static) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let st = Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let end = Instant::now() + PATIENCE * 3;
            while !st.load(Ordering::Relaxed) && Instant::now() < end {
                tick();
                std::thread::sleep(period);
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Publishing {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A fake robot side: publishes the inputs the backend needs at 200 Hz from a thread, the
/// wrench only while `wrench_on`.
struct FakeRobot {
    /// Keeps the node (and its tokens) alive while the thread publishes.
    _node: Arc<Node>,
    wrench_on: Arc<AtomicBool>,
    _publishing: Publishing,
}

impl FakeRobot {
    fn spawn(node: Arc<Node>, c: &Ros2Config) -> Self {
        let rig = RigPublishers::new(&node, c);
        let wrench_on = Arc::new(AtomicBool::new(true));
        let w_on = Arc::clone(&wrench_on);
        let publishing = Publishing::spawn(Duration::from_millis(5), move || {
            rig.cameras();
            if w_on.load(Ordering::Relaxed) {
                rig.wrench.publish(&wrench_msg(1.0)).unwrap();
            }
            rig.pose(0.3);
            rig.joint();
        });
        Self {
            _node: node,
            wrench_on,
            _publishing: publishing,
        }
    }
}

/// A config with generous deadlines (a loaded 2-core machine) and a short settle timeout.
fn test_config(domain: u32) -> Ros2Config {
    let mut c = Ros2Config {
        domain: Some(domain),
        ..Ros2Config::default()
    };
    c.deadlines.depth_ms = 500;
    c.deadlines.wrench_ms = 300;
    c.deadlines.pose_ms = 500;
    c.deadlines.gripper_ms = 500;
    c.command.settle_timeout_s = 0.05;
    c
}

#[test]
fn a_stale_stream_makes_the_robot_hold() {
    let (a, b) = two_sessions();
    let config = test_config(13);
    let fake_node = Node::new(a, 13, KeyMode::RmwZenoh, "/", "fake_robot").unwrap();
    let targets = Arc::new(Mutex::new(Vec::new()));
    let t = Arc::clone(&targets);
    let _targets = fake_node
        .subscribe::<membrane_sensors::record::ros2::PoseStamped, _>(
            &config.command.target_pose,
            Qos::default(),
            move |r| {
                if let Received::Message(m, _) = r {
                    t.lock().unwrap().push(m);
                }
            },
        )
        .unwrap();
    let fake = FakeRobot::spawn(fake_node, &config);
    let backend = Ros2Backend::new(
        Node::new(b, 13, KeyMode::RmwZenoh, "/", "membrane").unwrap(),
        config.clone(),
    )
    .unwrap();
    backend.wait_ready(PATIENCE).unwrap();
    let mut robot = backend.robot();
    let pose = robot.grasp_pose().unwrap();
    assert_eq!(pose.translation.vector, Vector3::new(0.1, 0.2, 0.3));
    // A command while everything is fresh is sent (and ends any start-up hold).
    wait_until("a command accepted", || {
        robot
            .execute(bounds().clamp(GripperAction::new(0.02, 0.001, 0.0, 0.0)))
            .is_ok()
    });
    assert!(!backend.health().holding);
    let sent = targets.lock().unwrap().len();
    // The wrench stream stops: within its deadline plus the monitor period the robot holds.
    fake.wrench_on.store(false, Ordering::Relaxed);
    wait_until("a hold", || backend.health().holding);
    let health = backend.health();
    let wrench = health
        .streams
        .iter()
        .find(|s| s.topic == config.wrench.topic)
        .unwrap();
    assert!(wrench.stale && wrench.stale_events >= 1);
    assert!(health.holds >= 1);
    // The hold target is the measured pose.
    wait_until("the hold target", || targets.lock().unwrap().len() > sent);
    let hold = targets.lock().unwrap().last().unwrap().clone();
    assert_eq!(hold.position, [0.1, 0.2, 0.3]);
    // Commands are refused while stale, naming the stream; no new target is sent.
    let e = robot
        .execute(bounds().clamp(GripperAction::new(0.02, 0.001, 0.0, 0.0)))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("holding") && e.contains(&config.wrench.topic),
        "{e}"
    );
    let mut ft = backend.wrench_sensor();
    assert!(ft.read().is_err());
    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(targets.lock().unwrap().len(), sent + 1);
    // The stream comes back: commands go through again.
    fake.wrench_on.store(true, Ordering::Relaxed);
    wait_until("commands accepted again", || {
        robot
            .execute(bounds().clamp(GripperAction::new(0.02, 0.0, 0.0, 0.0)))
            .is_ok()
    });
}

#[test]
fn malformed_payloads_and_wrong_types_are_counted_not_used() {
    let (a, b) = two_sessions();
    let config = test_config(14);
    let fake_node = Node::new(a.clone(), 14, KeyMode::RmwZenoh, "/", "fake").unwrap();
    let wrench_key = fake_node
        .publisher::<WrenchStamped>(&config.wrench.topic, Qos::sensor_data())
        .unwrap()
        .key()
        .to_owned();
    let wrong_type = fake_node
        .publisher::<WrenchStamped>(&config.left.depth, Qos::sensor_data())
        .unwrap();
    let colour = fake_node
        .publisher::<Image>(&config.right.depth, Qos::sensor_data())
        .unwrap();
    let _fake = FakeRobot::spawn(fake_node, &config);
    let backend = Ros2Backend::new(
        Node::new(b, 14, KeyMode::RmwZenoh, "/", "membrane").unwrap(),
        config.clone(),
    )
    .unwrap();
    backend.wait_ready(PATIENCE).unwrap();
    // Garbage on the wrench key, a WrenchStamped on the depth topic, an 8-bit colour image.
    let garbage = a.declare_publisher(wrench_key).wait().unwrap();
    let mut rgb = Image::depth_32fc1(Header::new(1, "cam"), 4, 3, &[0.05; 12]);
    rgb.encoding = "rgb8".into();
    // A well-formed wrench in another representation (PL_CDR_LE): a wrong encoding.
    let mut pl_cdr = {
        use membrane_sensors::record::cdr::Endian;
        use membrane_sensors::record::ros2::Message;
        wrench_msg(1.0).encode_cdr(Endian::Little)
    };
    pl_cdr[1] = 0x03;
    wait_until("every fault counted", || {
        garbage.put(vec![0u8, 1, 0, 0, 9]).wait().unwrap();
        garbage.put(Vec::<u8>::new()).wait().unwrap();
        wrong_type.publish(&wrench_msg(0.0)).unwrap();
        colour.publish(&rgb).unwrap();
        let h = backend.health();
        let s = |t: &str| h.streams.iter().find(|s| s.topic == t).unwrap().clone();
        s(&config.wrench.topic).malformed >= 2
            && s(&config.left.depth).wrong_type >= 1
            && s(&config.right.depth).rejected >= 1
    });
    wait_until("the wrong encoding counted", || {
        garbage.put(pl_cdr.clone()).wait().unwrap();
        let h = backend.health();
        let s = h.streams.iter().find(|s| s.topic == config.wrench.topic);
        s.unwrap()
            .last_fault
            .as_deref()
            .is_some_and(|f| f.contains("representation"))
    });
    // Only good frames come out.
    let mut cam = backend.camera(Side::Right).unwrap();
    for _ in 0..5 {
        let frame = cam.capture().unwrap();
        assert_eq!(frame.get(0, 0), Some(0.05));
    }
    assert_eq!(backend.camera(Side::Left).unwrap().camera_info().width, 4);
}

/// A device set for the bridge: flat frames, a constant wrench, a perfectly tracking robot.
#[derive(Clone)]
struct Rig {
    pose: Arc<Mutex<(Pose3, f64)>>,
    executed: Arc<Mutex<Vec<GripperAction>>>,
}

struct RigCamera(CameraInfo, u64);
impl DepthCamera for RigCamera {
    fn camera_info(&self) -> &CameraInfo {
        &self.0
    }
    fn capture(&mut self) -> membrane_core::Result<DepthFrame> {
        self.1 += 1;
        let mut f = DepthFrame::new(self.0.frame_id.clone(), 4, 3, vec![0.04; 12])?;
        f.seq = self.1;
        Ok(f)
    }
}

struct RigWrench;
impl WrenchSensor for RigWrench {
    fn frame_id(&self) -> &str {
        "ft_sensor"
    }
    fn read(&mut self) -> membrane_core::Result<WrenchSample> {
        Ok(WrenchSample {
            frame_id: "ft_sensor".into(),
            seq: 0,
            stamp_sensor_ns: 0,
            stamp_host_ns: 0,
            wrench: Wrench::new(Vector3::new(0.0, 0.0, -2.0), Vector3::zeros()),
        })
    }
    fn bias(&mut self) -> membrane_core::Result<()> {
        Ok(())
    }
}

impl Robot for Rig {
    fn grasp_pose(&mut self) -> membrane_core::Result<Pose3> {
        Ok(self.pose.lock().unwrap().0)
    }
    fn gripper_width_m(&mut self) -> membrane_core::Result<f64> {
        Ok(self.pose.lock().unwrap().1)
    }
    fn limits(&self) -> RobotLimits {
        RobotLimits::reach(10.0).unwrap()
    }
    fn execute(
        &mut self,
        action: BoundedAction,
    ) -> membrane_core::Result<membrane_core::StepReport> {
        let a = action.get();
        self.executed.lock().unwrap().push(a);
        let mut p = self.pose.lock().unwrap();
        p.0 = membrane_core::robot_model::next_grasp_pose(&p.0, &a);
        p.1 = a.grasp_width_m;
        Ok(membrane_core::StepReport::default())
    }
    fn move_to(&mut self, x_world_grasp: Pose3) -> membrane_core::Result<()> {
        self.pose.lock().unwrap().0 = x_world_grasp;
        Ok(())
    }
    fn set_width(&mut self, width_m: f64) -> membrane_core::Result<()> {
        self.pose.lock().unwrap().1 = width_m;
        Ok(())
    }
    fn hold(&mut self) -> membrane_core::Result<()> {
        Ok(())
    }
}

/// The drawing task's action box (the paper's).
fn bounds() -> ActionBounds {
    ActionBounds::new(
        GripperAction::new(0.010, 0.0, -0.005, -0.1),
        GripperAction::new(0.040, 0.020, 0.005, 0.1),
    )
    .unwrap()
}

#[test]
fn the_bridge_serves_the_backend_end_to_end() {
    let (a, b) = two_sessions();
    let mut config = test_config(15);
    config.command.settle_timeout_s = 2.0;
    let rig = Rig {
        pose: Arc::new(Mutex::new((Pose3::translation(0.0, 0.0, 0.5), 0.03))),
        executed: Arc::default(),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let bridge_node = Node::new(a, 15, KeyMode::RmwZenoh, "/", "sim_bridge").unwrap();
    let (cfg, r, s) = (config.clone(), rig.clone(), Arc::clone(&stop));
    let bridge = std::thread::spawn(move || {
        let devices = BridgeDevices {
            left: Box::new(RigCamera(CameraInfo::pinhole("left", 4, 3, 100.0), 0)),
            right: Box::new(RigCamera(CameraInfo::pinhole("right", 4, 3, 100.0), 0)),
            wrench: Box::new(RigWrench),
            robot: Box::new(r),
            sim: None,
        };
        bridge::run(
            &bridge_node,
            &cfg,
            devices,
            BridgeRates::default(),
            Some(PATIENCE),
            &s,
        )
    });
    let backend = Ros2Backend::new(
        Node::new(b, 15, KeyMode::RmwZenoh, "/", "membrane").unwrap(),
        config,
    )
    .unwrap();
    backend.wait_ready(PATIENCE).unwrap();
    let mut left = backend.camera(Side::Left).unwrap();
    assert_eq!(left.camera_info().frame_id, "left");
    let f1 = left.capture().unwrap();
    let f2 = left.capture().unwrap();
    assert!(f2.seq > f1.seq);
    assert_eq!(f1.get(1, 1), Some(0.04));
    let mut ft = backend.wrench_sensor();
    assert_eq!(ft.read().unwrap().wrench.force_n.z, -2.0);
    let mut robot = backend.robot();
    let before = robot.grasp_pose().unwrap();
    let action = GripperAction::new(0.02, 0.004, -0.002, 0.0);
    robot.execute(bounds().clamp(action)).unwrap();
    // The bridge executed it (in the action frame, `robot_model`) and the backend measured
    // the new pose.
    let want = membrane_core::robot_model::next_grasp_pose(&before, &action);
    wait_until("the new pose measured", || {
        robot.grasp_pose().is_ok_and(|p| {
            let q = planar_from_pose(&(want.inverse() * p));
            q.y_m.abs() < 1e-9 && q.z_m.abs() < 1e-9 && q.theta_rad.abs() < 1e-9
        })
    });
    wait_until("the new width measured", || {
        robot
            .gripper_width_m()
            .is_ok_and(|w| (w - 0.02).abs() < 1e-9)
    });
    // A command beyond the per-step limit is shortened to it.
    let far = before * membrane_core::math::planar_pose(0.5, 0.0, 0.0);
    let mut r2 = backend.robot();
    r2.move_to(far).unwrap();
    stop.store(true, Ordering::Relaxed);
    let stats = bridge.join().unwrap().unwrap();
    assert!(stats.frames > 0 && stats.commands > 0);
    assert!(backend.health().commands >= 2);
    let executed = rig.executed.lock().unwrap();
    let max_step = executed
        .iter()
        .map(|a| a.dy_m.hypot(a.dz_m))
        .fold(0.0, f64::max);
    assert!(
        max_step <= Ros2Config::default().limits.max_step_m + 1e-9,
        "{max_step}"
    );
}

/// A client whose listener comes up late still connects (it retries for `connect_timeout_ms`
/// instead of Zenoh's single client attempt), and one with nothing to reach fails once that
/// time has passed, naming the endpoint.
#[test]
fn a_client_retries_a_late_listener_and_gives_up_after_its_timeout() {
    use membrane_ros2::config::ZenohConfig;
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let client = |timeout_ms: u64| {
        resolve(
            &ZenohConfig {
                connect_timeout_ms: timeout_ms,
                ..ZenohConfig::default()
            },
            None,
            &SessionOptions {
                connect: vec![endpoint.clone()],
                ..SessionOptions::default()
            },
        )
    };
    let started = Instant::now();
    let err = client(300).open().unwrap_err().to_string();
    assert!(err.contains(&endpoint), "{err}");
    assert!(started.elapsed() < PATIENCE, "{:?}", started.elapsed());

    let late = {
        let endpoint = endpoint.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(500));
            resolve(
                &Default::default(),
                None,
                &SessionOptions::peer(&[endpoint], &[]),
            )
            .open()
            .unwrap()
        })
    };
    let resolved = client(15_000);
    assert_eq!(resolved.mode, "client");
    let session = resolved.open().unwrap();
    let listener = late.join().unwrap();
    // Connected: a sample crosses.
    let got = Arc::new(Mutex::new(0usize));
    let g = Arc::clone(&got);
    let _sub = listener
        .declare_subscriber("late/**")
        .callback(move |_| *g.lock().unwrap() += 1)
        .wait()
        .unwrap();
    wait_until("a sample from the late-connected client", || {
        session.put("late/x", vec![1u8]).wait().unwrap();
        *got.lock().unwrap() > 0
    });
}

/// A fake arm over a board: it walks its measured pose towards the last target at 0.1 mm per
/// 2 ms tick and publishes a wrench of 2000 N/m times its depth below `board_z_m`, on top of a
/// constant -12 N (the hand's weight, which the bias removes).
struct PressingArm {
    _node: Arc<Node>,
    _targets: membrane_ros2::node::Subscription,
    _publishing: Publishing,
    /// The largest wrist force (less the hand's weight) the arm has published, N.
    peak_n: Arc<Mutex<f64>>,
    /// The force it publishes now, N.
    now_n: Arc<Mutex<f64>>,
}

impl PressingArm {
    const K_N_PER_M: f64 = 2000.0;
    const HAND_N: f64 = -12.0;

    fn spawn(node: Arc<Node>, c: &Ros2Config, start_z_m: f64, board_z_m: f64) -> Self {
        use membrane_sensors::record::ros2::PoseStamped;
        let rig = RigPublishers::new(&node, c);
        let target = Arc::new(Mutex::new(start_z_m));
        let t = Arc::clone(&target);
        let targets = node
            .subscribe::<PoseStamped, _>(&c.command.target_pose, Qos::default(), move |r| {
                if let Received::Message(m, _) = r {
                    *t.lock().unwrap() = m.position[2];
                }
            })
            .unwrap();
        let peak_n = Arc::new(Mutex::new(0.0f64));
        let now_n = Arc::new(Mutex::new(0.0f64));
        let (peak, now) = (Arc::clone(&peak_n), Arc::clone(&now_n));
        let mut z = start_z_m;
        let mut tick = 0u64;
        let publishing = Publishing::spawn(Duration::from_millis(2), move || {
            let goal = *target.lock().unwrap();
            z += (goal - z).clamp(-1e-4, 1e-4);
            let f = Self::K_N_PER_M * (board_z_m - z).max(0.0);
            *now.lock().unwrap() = f;
            let mut p = peak.lock().unwrap();
            *p = p.max(f);
            drop(p);
            rig.wrench.publish(&wrench_msg(Self::HAND_N + f)).unwrap();
            rig.pose(z);
            if tick.is_multiple_of(5) {
                rig.cameras();
                rig.joint();
            }
            tick += 1;
        });
        Self {
            _node: node,
            _targets: targets,
            _publishing: publishing,
            peak_n,
            now_n,
        }
    }
}

#[test]
fn the_wrist_force_limit_stops_a_press_into_the_board() {
    let (a, b) = two_sessions();
    let mut config = test_config(17);
    config.command.settle_timeout_s = 5.0;
    config.limits.max_wrist_force_n = 20.0;
    let arm = PressingArm::spawn(
        Node::new(a, 17, KeyMode::RmwZenoh, "/", "pressing_arm").unwrap(),
        &config,
        0.3,
        0.295,
    );
    let backend = Ros2Backend::new(
        Node::new(b, 17, KeyMode::RmwZenoh, "/", "membrane").unwrap(),
        config.clone(),
    )
    .unwrap();
    backend.wait_ready(PATIENCE).unwrap();
    let mut ft = backend.wrench_sensor();
    ft.bias().unwrap();
    let mut robot = backend.robot();
    assert_eq!(robot.limits().max_wrist_force_n(), 20.0);
    // 5 mm down per command (+dz is the downward vertical): the board is 5 mm below, so the
    // third command would reach 20 N and the fourth 30 N.
    let down = bounds().clamp(GripperAction::new(0.02, 0.0, 0.005, 0.0));
    let mut reports = Vec::new();
    for _ in 0..5 {
        reports.push(robot.execute(down).unwrap());
    }
    let first = reports
        .iter()
        .position(|r| r.force_limited)
        .unwrap_or_else(|| panic!("no command stopped at the limit: {reports:?}"));
    assert!(first >= 2, "{reports:?}");
    assert!(reports[..first].iter().all(|r| !r.force_limited));
    assert!(backend.health().force_stops >= 1);
    // The arm stops within a few ticks of the limit (the samples' and the hold's transport):
    // nowhere near the 40 N that five commands ask for.
    std::thread::sleep(Duration::from_millis(100));
    let (peak, now) = (*arm.peak_n.lock().unwrap(), *arm.now_n.lock().unwrap());
    assert!(peak <= 20.0 + 3.0, "peak {peak} N, {reports:?}");
    assert!((17.0..=23.0).contains(&now), "now {now} N");
    // The biased reading (the hand's weight removed) is what the robot judged by.
    let read = ft.read().unwrap().wrench.force_n.z;
    assert!((read - now).abs() < 1.0, "{read} vs {now}");
    // A command away from the board is not stopped.
    let up = bounds().clamp(GripperAction::new(0.02, 0.0, -0.005, 0.0));
    assert!(!robot.execute(up).unwrap().force_limited);
}
