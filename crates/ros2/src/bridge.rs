//! The other side of the backend: any set of cameras, F/T sensor and robot published on the
//! same topics and driven by the same commands, so the live backend can be run end to end on
//! one machine without a robot (`membrane ros2 sim-bridge` serves the simulated world).
//!
//! Published, as the real drivers do: depth images (`32FC1`, invalid pixels 0) and a camera
//! model per frame (`pico_flexx_driver`), wrenches (`netft_utils`), the grasp pose on `/tf`
//! (or as a `PoseStamped`) and the gripper's joint state. Obeyed: the target pose and the
//! gripper trajectory, executed by the robot as one relative action from its measured pose.

use crate::config::{PoseKind, Ros2Config};
use crate::error::Result;
use crate::liveliness::Qos;
use crate::node::{Node, Publisher, Received, Subscription, unix_time_ns};
use membrane_core::math::{Pose3, planar_from_pose};
use membrane_core::{ActionBounds, DepthCamera, DepthFrame, GripperAction, Robot, WrenchSensor};
use membrane_sensors::record::ros2::{
    CameraInfoMsg, Header, Image, JointState, JointTrajectory, PoseStamped, TfMessage,
    TransformStamped, WrenchStamped,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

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
}

#[derive(Default)]
struct Pending {
    pose: Option<Pose3>,
    width_m: Option<f64>,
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
    let sensor = Qos::sensor_data();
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
                if let Received::Message(m, _) = r {
                    if m.header.frame_id.trim_start_matches('/') == frame.trim_start_matches('/') {
                        if let Some(pose) =
                            crate::backend::pose_from_parts(m.position, m.orientation)
                        {
                            p.lock().unwrap_or_else(|e| e.into_inner()).pose = Some(pose);
                        }
                    }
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
                    if let (Some(i), Some(pt)) = (i, last) {
                        if let Some(pos) = pt.positions.get(i).filter(|v| v.is_finite()) {
                            p.lock().unwrap_or_else(|e| e.into_inner()).width_m =
                                Some(g.width_offset_m + g.width_per_position * pos);
                        }
                    }
                }
            })?;
        vec![poses, widths]
    };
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
    let wide = ActionBounds {
        low: GripperAction::new(0.0, -1e3, -1e3, -1e3),
        high: GripperAction::new(1e3, 1e3, 1e3, 1e3),
    };
    while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| start.elapsed() < d) {
        let now = Instant::now();
        let command = std::mem::take(&mut *pending.lock().unwrap_or_else(|e| e.into_inner()));
        if command.pose.is_some() || command.width_m.is_some() {
            let r = execute(devices.robot.as_mut(), &command, wide);
            stats.commands += 1;
            if r.is_err() {
                stats.device_errors += 1;
            }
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

fn execute(robot: &mut dyn Robot, command: &Pending, bounds: ActionBounds) -> Result<()> {
    let measured = robot.grasp_pose()?;
    let width = match command.width_m {
        Some(w) => w,
        None => robot.gripper_width_m()?,
    };
    let (dy, dz, dphi) = match &command.pose {
        Some(target) => {
            let q = planar_from_pose(&(measured.inverse() * target));
            (q.y_m, q.z_m, q.theta_rad)
        }
        None => (0.0, 0.0, 0.0),
    };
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
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    let header = Header::new(stamp, config.pose.parent_frame.clone());
    if let Some(tf) = &out.tf {
        tf.publish(&TfMessage {
            transforms: vec![TransformStamped {
                header: header.clone(),
                child_frame_id: config.pose.child_frame.clone(),
                translation: [t.x, t.y, t.z],
                rotation: [q.i, q.j, q.k, q.w],
            }],
        })?;
    }
    if let Some(p) = &out.pose {
        p.publish(&PoseStamped {
            header: header.clone(),
            position: [t.x, t.y, t.z],
            orientation: [q.i, q.j, q.k, q.w],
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
