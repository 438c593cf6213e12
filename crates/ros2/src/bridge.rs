//! The other side of the backend: any set of cameras, F/T sensor and robot published on the
//! same topics and driven by the same commands, so the live backend can be run end to end on
//! one machine without a robot (`membrane ros2 sim-bridge` serves the simulated world).
//!
//! Published, as the real drivers do: depth images (`32FC1`, invalid pixels 0) and a camera
//! model per frame (`pico_flexx_driver`), wrenches (`netft_utils`), the grasp pose on `/tf`
//! (or as a `PoseStamped`) and the gripper's joint state. Obeyed: the target pose and the
//! gripper trajectory, executed by the robot as one relative action ([`Robot::execute`]) from
//! the previous target (the measured pose before the first), so a simulated robot moves its
//! command exactly as under a direct `execute`: the backend sends the width first and the pose
//! second, and the bridge executes on the pose (a width alone after [`WIDTH_ALONE_AFTER`]).
//!
//! The robot given to the bridge should have limits that do not bind (for example
//! `RobotLimits::reach`): the backend has applied the real ones before it sent the command.
//!
//! With a [`SimControl`] ([`BridgeDevices::sim`]) the bridge also serves the simulator's side
//! channel ([`crate::sim`]): it executes feeder requests (each id once, in the loop, between
//! commands) and publishes the ground truth after every command and feeder request (before
//! the robot state, which is published at once after them) and every
//! [`crate::sim::TRUTH_PERIOD`]. After a feeder request the next command starts from the
//! measured pose again (the hand was moved by the feeder).

use crate::config::{PoseKind, Ros2Config};
use crate::error::Result;
use crate::liveliness::{Qos, Reliability};
use crate::node::{Node, Publisher, Received, Subscription, unix_time_ns};
use crate::sim::{
    FEEDER_TOPIC, FeederRequest, GROUND_TRUTH_TOPIC, GroundTruthMsg, INK_PERIOD, SimControl,
    StringMsg, TRUTH_PERIOD,
};
use membrane_core::math::{Pose3, planar_from_pose};
use membrane_core::robot_model::{action_for_motion, grasp_motion};
use membrane_core::{ActionBounds, DepthCamera, DepthFrame, GripperAction, Robot, WrenchSensor};
use membrane_sensors::record::ros2::{
    CameraInfoMsg, Header, Image, JointState, JointTrajectory, PoseStamped, TfMessage,
    TransformStamped, WrenchStamped,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a width command waits for a pose target before it is executed alone.
pub const WIDTH_ALONE_AFTER: Duration = Duration::from_millis(20);

/// Rates of the published streams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeRates {
    /// Depth frames per second per camera (the PicoFlexx runs at 45).
    pub camera_hz: f64,
    /// Wrenches, robot state per second.
    pub state_hz: f64,
}

impl Default for BridgeRates {
    fn default() -> Self {
        Self {
            camera_hz: 45.0,
            state_hz: 500.0,
        }
    }
}

/// What the bridge publishes from and what obeys its commands.
pub struct BridgeDevices {
    /// Left camera.
    pub left: Box<dyn DepthCamera>,
    /// Right camera.
    pub right: Box<dyn DepthCamera>,
    /// F/T sensor.
    pub wrench: Box<dyn WrenchSensor>,
    /// Robot.
    pub robot: Box<dyn Robot>,
    /// The simulator's ground truth and feeder, served on [`crate::sim`]'s topics.
    pub sim: Option<Box<dyn SimControl>>,
}

/// Counters of a bridge run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct BridgeStats {
    /// Frames published per camera.
    pub frames: u64,
    /// Wrenches published.
    pub wrenches: u64,
    /// Commands executed.
    pub commands: u64,
    /// Device errors (a frame or sample that could not be read, a command that failed).
    pub device_errors: u64,
    /// Feeder requests executed.
    pub feeder_requests: u64,
    /// Feeder requests that failed.
    pub feeder_errors: u64,
}

#[derive(Default)]
struct Pending {
    pose: Option<Pose3>,
    width_m: Option<f64>,
    width_since: Option<Instant>,
}

struct Outputs {
    depth: [Publisher<Image>; 2],
    info: [Publisher<CameraInfoMsg>; 2],
    wrench: Publisher<WrenchStamped>,
    tf: Option<Publisher<TfMessage>>,
    pose: Option<Publisher<PoseStamped>>,
    joints: Publisher<JointState>,
}

fn image(frame: &DepthFrame) -> Image {
    Image::depth_32fc1(
        Header::new(frame.stamp_sensor_ns, frame.frame_id.clone()),
        frame.width as u32,
        frame.height as u32,
        &frame.depth_m,
    )
}

/// Publishes `devices` on `config`'s topics and executes the commands it receives, until
/// `stop` is set or `duration` has passed.
pub fn run(
    node: &Node,
    config: &Ros2Config,
    mut devices: BridgeDevices,
    rates: BridgeRates,
    duration: Option<Duration>,
    stop: &AtomicBool,
) -> Result<BridgeStats> {
    // The sensor profile's depth, but reliable: a simulator loses no sample to a reader that
    // lags (under CPU load, best effort dropped frames and wrenches, and an in-order reader
    // then took other reads than the simulated backend); the sender waits instead. A
    // best-effort subscription (the backend's) takes a reliable publisher's samples.
    let sensor = Qos {
        reliability: Reliability::Reliable,
        ..Qos::sensor_data()
    };
    let out = Outputs {
        depth: [
            node.publisher(&config.left.depth, sensor)?,
            node.publisher(&config.right.depth, sensor)?,
        ],
        info: [
            node.publisher(&config.left.camera_info, sensor)?,
            node.publisher(&config.right.camera_info, sensor)?,
        ],
        wrench: node.publisher(&config.wrench.topic, sensor)?,
        tf: (config.pose.source == PoseKind::Tf)
            .then(|| node.publisher(&config.pose.topic, Qos::default()))
            .transpose()?,
        pose: (config.pose.source == PoseKind::PoseStamped)
            .then(|| node.publisher(&config.pose.topic, Qos::default()))
            .transpose()?,
        joints: node.publisher(&config.gripper.joint_states, Qos::default())?,
    };
    let pending = Arc::new(Mutex::new(Pending::default()));
    let _subs: Vec<Subscription> = {
        let p = Arc::clone(&pending);
        let frame = config.command.frame_id.clone();
        let poses = node.subscribe::<PoseStamped, _>(
            &config.command.target_pose,
            Qos::default(),
            move |r| {
                if let Received::Message(m, _) = r
                    && m.header.frame_id.trim_start_matches('/') == frame.trim_start_matches('/')
                    && let Some(pose) = crate::pose::pose_from_parts(m.position, m.orientation)
                {
                    p.lock().unwrap_or_else(|e| e.into_inner()).pose = Some(pose);
                }
            },
        )?;
        let p = Arc::clone(&pending);
        let g = config.gripper.clone();
        let widths =
            node.subscribe::<JointTrajectory, _>(&g.trajectory, Qos::default(), move |r| {
                if let Received::Message(m, _) = r {
                    let i = m.joint_names.iter().position(|n| *n == g.joint);
                    let last = m.points.last();
                    if let (Some(i), Some(pt)) = (i, last)
                        && let Some(pos) = pt.positions.get(i).filter(|v| v.is_finite())
                    {
                        let mut p = p.lock().unwrap_or_else(|e| e.into_inner());
                        p.width_m = Some(g.width_offset_m + g.width_per_position * pos);
                        p.width_since = Some(Instant::now());
                    }
                }
            })?;
        vec![poses, widths]
    };
    let mut sim = devices.sim.take();
    let requests: Arc<Mutex<Vec<FeederRequest>>> = Arc::default();
    let truth_out = match &sim {
        Some(_) => Some(node.publisher::<StringMsg>(GROUND_TRUTH_TOPIC, Qos::default())?),
        None => None,
    };
    let _feeder_sub = match &sim {
        Some(_) => {
            let q = Arc::clone(&requests);
            Some(
                node.subscribe::<StringMsg, _>(FEEDER_TOPIC, Qos::default(), move |r| {
                    if let Received::Message(m, _) = r
                        && let Ok(req) = FeederRequest::from_json(&m.data)
                    {
                        q.lock().unwrap_or_else(|e| e.into_inner()).push(req);
                    }
                })?,
            )
        }
        None => None,
    };
    let mut feeder_done = 0u64;
    let mut event_ns = 0u64;
    let mut feeder_error: Option<String> = None;
    let mut next_truth = Instant::now();
    let mut next_ink = Instant::now();
    let infos = [
        CameraInfoMsg::from_camera_info(0, devices.left.camera_info()),
        CameraInfoMsg::from_camera_info(0, devices.right.camera_info()),
    ];
    let mut stats = BridgeStats::default();
    let start = Instant::now();
    let camera_period = Duration::from_secs_f64(1.0 / rates.camera_hz);
    let state_period = Duration::from_secs_f64(1.0 / rates.state_hz);
    let mut next_frame = start;
    let mut next_state = start;
    // Wide bounds: the commands are absolute and were already limited by the backend.
    let wide = ActionBounds::new(
        GripperAction::new(0.0, -1e3, -1e3, -1e3),
        GripperAction::new(1e3, 1e3, 1e3, 1e3),
    )?;
    let mut reference: Option<Pose3> = None;
    while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| start.elapsed() < d) {
        let now = Instant::now();
        let command = {
            let mut p = pending.lock().unwrap_or_else(|e| e.into_inner());
            let width_due = p.width_since.is_some_and(|t| now - t >= WIDTH_ALONE_AFTER);
            if p.pose.is_some() || width_due {
                Some(std::mem::take(&mut *p))
            } else {
                None
            }
        };
        let mut event = false;
        if let Some(sim) = sim.as_mut() {
            let batch = std::mem::take(&mut *requests.lock().unwrap_or_else(|e| e.into_inner()));
            for req in batch {
                // Resent requests (no acknowledgement seen yet) are executed once.
                if req.id <= feeder_done {
                    continue;
                }
                feeder_error = sim.feed(&req.op).err();
                feeder_done = req.id;
                stats.feeder_requests += 1;
                stats.feeder_errors += u64::from(feeder_error.is_some());
                // The feeder moved the hand: the next command is relative to where it is.
                reference = None;
                event = true;
            }
        }
        if let Some(command) = command {
            let r = execute(devices.robot.as_mut(), &command, &mut reference, wide);
            stats.commands += 1;
            if r.is_err() {
                stats.device_errors += 1;
            }
            event = true;
        }
        if event {
            event_ns = unix_time_ns();
        }
        let now = Instant::now();
        if let (Some(sim), Some(out)) = (sim.as_mut(), &truth_out)
            && (event || now >= next_truth)
        {
            let with_ink = event || now >= next_ink;
            if let Some(world) = sim.world_truth(with_ink) {
                let msg = GroundTruthMsg {
                    stamp_ns: unix_time_ns(),
                    event_ns,
                    commands: stats.commands,
                    feeder_done,
                    feeder_error: feeder_error.clone(),
                    label: sim.label(),
                    world,
                };
                if let Ok(data) = serde_json::to_string(&msg) {
                    out.publish(&StringMsg { data })?;
                }
            } else {
                stats.device_errors += 1;
            }
            next_truth = now + TRUTH_PERIOD;
            if with_ink {
                next_ink = now + INK_PERIOD;
            }
        }
        if event {
            // The state after the event, frames included, follows its acknowledgement at
            // once: an in-order reader's first frame and sample after it are the new state's
            // first reads, as on the simulated backend.
            next_state = now;
            next_frame = now;
        }
        if now >= next_state {
            next_state += state_period;
            publish_state(&mut devices, &out, config, &mut stats)?;
        }
        if now >= next_frame {
            next_frame += camera_period;
            let stamp = unix_time_ns();
            for (i, cam) in [&mut devices.left, &mut devices.right]
                .into_iter()
                .enumerate()
            {
                match cam.capture() {
                    Ok(mut frame) => {
                        frame.stamp_sensor_ns = stamp;
                        out.depth[i].publish(&image(&frame))?;
                        let mut info = infos[i].clone();
                        info.header.sec = (stamp / 1_000_000_000) as i32;
                        info.header.nanosec = (stamp % 1_000_000_000) as u32;
                        out.info[i].publish(&info)?;
                    }
                    Err(_) => stats.device_errors += 1,
                }
            }
            stats.frames += 1;
        }
        let wake = next_state.min(next_frame);
        let now = Instant::now();
        if wake > now {
            std::thread::sleep((wake - now).min(Duration::from_millis(1)));
        }
    }
    Ok(stats)
}

/// One relative action from `reference` (the previous target) to the command's pose.
fn execute(
    robot: &mut dyn Robot,
    command: &Pending,
    reference: &mut Option<Pose3>,
    bounds: ActionBounds,
) -> Result<()> {
    let base = match reference {
        Some(p) => *p,
        None => robot.grasp_pose()?,
    };
    let width = match command.width_m {
        Some(w) => w,
        None => robot.gripper_width_m()?,
    };
    let (dy, dz, dphi) = match &command.pose {
        Some(target) => action_for_motion(&base, &planar_from_pose(&(base.inverse() * target))),
        None => (0.0, 0.0, 0.0),
    };
    *reference = Some(base * grasp_motion(&base, dy, dz, dphi));
    robot.execute(bounds.clamp(GripperAction::new(width, dy, dz, dphi)))?;
    Ok(())
}

fn publish_state(
    devices: &mut BridgeDevices,
    out: &Outputs,
    config: &Ros2Config,
    stats: &mut BridgeStats,
) -> Result<()> {
    let stamp = unix_time_ns();
    match devices.wrench.read() {
        Ok(w) => {
            let f = w.wrench.force_n;
            let t = w.wrench.torque_nm;
            out.wrench.publish(&WrenchStamped {
                header: Header::new(stamp, w.frame_id),
                force: [f.x, f.y, f.z],
                torque: [t.x, t.y, t.z],
            })?;
            stats.wrenches += 1;
        }
        Err(_) => stats.device_errors += 1,
    }
    let (pose, width) = match (devices.robot.grasp_pose(), devices.robot.gripper_width_m()) {
        (Ok(p), Ok(w)) => (p, w),
        _ => {
            stats.device_errors += 1;
            return Ok(());
        }
    };
    let (t, q) = crate::pose::pose_to_parts(&pose);
    let header = Header::new(stamp, config.pose.parent_frame.clone());
    if let Some(tf) = &out.tf {
        tf.publish(&TfMessage {
            transforms: vec![TransformStamped {
                header: header.clone(),
                child_frame_id: config.pose.child_frame.clone(),
                translation: t,
                rotation: q,
            }],
        })?;
    }
    if let Some(p) = &out.pose {
        p.publish(&PoseStamped {
            header: header.clone(),
            position: t,
            orientation: q,
        })?;
    }
    let g = &config.gripper;
    out.joints.publish(&JointState {
        header: Header::new(stamp, String::new()),
        name: vec![g.joint.clone()],
        position: vec![(width - g.width_offset_m) / g.width_per_position],
        velocity: Vec::new(),
        effort: Vec::new(),
    })?;
    Ok(())
}
