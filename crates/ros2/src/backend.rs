//! The live backend: both bubble cameras, the wrist F/T sensor and the robot over ROS 2, behind
//! the hardware traits [`DepthCamera`], [`WrenchSensor`] and [`Robot`], so every task, the data
//! collection and the controller run on it unchanged.
//!
//! Subscribed: depth images and camera models of both cameras, the wrench, the measured grasp
//! pose (`/tf` or a `PoseStamped` topic) and the gripper's joint state. Published: the
//! commanded grasp pose (`geometry_msgs/msg/PoseStamped`) and the gripper width
//! (`trajectory_msgs/msg/JointTrajectory`). Every command is clamped by the task's
//! action bounds (the trait takes a [`BoundedAction`]), then by the robot's [`RobotLimits`] from
//! the TOML (width range, per-step motion, workspace box) from the last commanded pose, and
//! finally kept within [`GUARD_STEPS`] steps of the measured pose. While a command settles the
//! robot watches the wrist: once a wrench sensor of the backend has been biased, a force (the
//! norm after the bias) above `[limits] max_wrist_force_n` stops the motion where it is (the
//! measured pose becomes the target) and the command's [`StepReport`] says so.
//!
//! Faults: each stream has a deadline. A monitor thread checks them every
//! [`MONITOR_PERIOD`]; while any input is stale the robot holds (the measured pose is sent as
//! the target once, then nothing until every input is fresh again), `execute` refuses with an
//! error naming the stale streams, and cameras and the F/T sensor return
//! [`membrane_core::Error::Timeout`] instead of an old value. Malformed samples, wrong types
//! and encodings, sequence gaps and stale events are counted per stream ([`Health`]).

use crate::config::{PoseKind, Ros2Config};
use crate::error::{Error, Result};
use crate::liveliness::Qos;
use crate::node::{Node, Publisher, Received, SampleInfo, Subscription, unix_time_ns};
use crate::pose::{pose_from_parts, pose_to_parts};
use crate::stream::{Stream, StreamStats};
use membrane_core::math::{Pose3, UnitQuat, Vector3};
use membrane_core::{
    BoundedAction, CameraInfo, DepthCamera, DepthFrame, Robot, RobotLimits, Side, StepReport,
    Wrench, WrenchSample, WrenchSensor,
};
use membrane_sensors::record::decode::depth_pixels;
use membrane_sensors::record::ros2::{
    CameraInfoMsg, Duration as RosDuration, Header, Image, JointState, JointTrajectory,
    JointTrajectoryPoint, PoseStamped, TfMessage, WrenchStamped,
};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often the monitor re-checks every stream's deadline.
pub const MONITOR_PERIOD: Duration = Duration::from_millis(2);

/// How many per-step limits a target may lie from the measured pose (see [`Robot::execute`] of
/// [`Ros2Robot`]).
pub const GUARD_STEPS: f64 = 2.0;

/// Depth frames each camera stream holds for an in-order reader ([`Ros2Camera::set_in_order`]):
/// 0.35 s at 45 Hz.
pub const DEPTH_HISTORY: usize = 16;
/// Wrench samples the stream holds for an in-order reader ([`Ros2Wrench::set_in_order`]):
/// 1 s at 500 Hz.
pub const WRENCH_HISTORY: usize = 512;
/// Samples stamped too early that [`Ros2Wrench::read_after`] and [`Ros2Wrench::bias_after`]
/// skip before they give up.
const MAX_SKIPPED: usize = 10_000;

const LEFT: usize = 0;
const RIGHT: usize = 1;

/// The health of every stream and of the command path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Health {
    /// Per stream: left depth, right depth, left and right camera info, wrench, pose, gripper.
    pub streams: Vec<StreamStats>,
    /// Whether the robot holds now.
    pub holding: bool,
    /// Times a hold was commanded.
    pub holds: u64,
    /// Commands sent.
    pub commands: u64,
    /// Commands changed by the per-step limit, the workspace box or the width range.
    pub clamped_commands: u64,
    /// Commands stopped short because the wrist force reached `[limits] max_wrist_force_n`.
    pub force_stops: u64,
    /// Streams stale for longer than `deadlines.down_after_s` (an episode must end).
    pub down: Vec<String>,
}

struct Commander {
    pose: Publisher<PoseStamped>,
    gripper: Publisher<JointTrajectory>,
    /// Last commanded grasp pose.
    target: Option<Pose3>,
    holding: bool,
    holds: u64,
    commands: u64,
    clamped: u64,
    force_stops: u64,
}

struct Shared {
    config: Ros2Config,
    depth: [Stream<DepthFrame>; 2],
    info: [Stream<CameraInfo>; 2],
    wrench: Stream<WrenchSample>,
    pose: Stream<Pose3>,
    width: Stream<f64>,
    limits: RobotLimits,
    commander: Mutex<Commander>,
    stop: AtomicBool,
    /// The bias last taken by a wrench sensor of this backend: the force limit applies to the
    /// biased force (an unbiased reading holds the hand's weight and the sensor's offset).
    wrench_bias: Mutex<Option<Wrench>>,
}

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn device_err(device: &str, reason: impl Into<String>) -> membrane_core::Error {
    membrane_core::Error::Device {
        device: device.to_owned(),
        reason: reason.into(),
    }
}

fn strip(frame: &str) -> &str {
    frame.trim_start_matches('/')
}

impl Shared {
    fn inputs(&self) -> [(&str, bool); 5] {
        let now = Instant::now();
        [
            (self.config.left.depth.as_str(), self.depth[LEFT].check(now)),
            (
                self.config.right.depth.as_str(),
                self.depth[RIGHT].check(now),
            ),
            (self.config.wrench.topic.as_str(), self.wrench.check(now)),
            (self.config.pose.topic.as_str(), self.pose.check(now)),
            (
                self.config.gripper.joint_states.as_str(),
                self.width.check(now),
            ),
        ]
    }

    fn stale_inputs(&self) -> Vec<String> {
        self.inputs()
            .iter()
            .filter(|(_, stale)| *stale)
            .map(|(t, _)| (*t).to_owned())
            .collect()
    }

    fn stats(&self) -> Vec<StreamStats> {
        vec![
            self.depth[LEFT].stats(),
            self.depth[RIGHT].stats(),
            self.info[LEFT].stats(),
            self.info[RIGHT].stats(),
            self.wrench.stats(),
            self.pose.stats(),
            self.width.stats(),
        ]
    }

    fn lock_commander(&self) -> std::sync::MutexGuard<'_, Commander> {
        self.commander.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn publish_target(
        &self,
        c: &mut Commander,
        target: &Pose3,
        width_m: Option<f64>,
    ) -> Result<()> {
        // The width goes first: a receiver that executes on the pose then has both.
        if let Some(w) = width_m {
            let g = &self.config.gripper;
            c.gripper.publish(&JointTrajectory {
                header: Header::default(),
                joint_names: vec![g.joint.clone()],
                points: vec![JointTrajectoryPoint {
                    positions: vec![(w - g.width_offset_m) / g.width_per_position],
                    time_from_start: RosDuration::from_ns((g.motion_s * 1e9) as u64),
                    ..JointTrajectoryPoint::default()
                }],
            })?;
        }
        let (position, orientation) = pose_to_parts(target);
        c.pose.publish(&PoseStamped {
            header: Header::new(unix_time_ns(), self.config.command.frame_id.clone()),
            position,
            orientation,
        })?;
        c.target = Some(*target);
        c.commands += 1;
        Ok(())
    }

    /// Commands a hold at the measured pose (once per stale period).
    fn hold(&self) -> Result<()> {
        let mut c = self.lock_commander();
        if c.holding {
            return Ok(());
        }
        c.holding = true;
        c.holds += 1;
        // The last measured pose, however old: the controller stays where the arm is. Before
        // our first command the controller holds its own target: nothing is sent.
        if c.target.is_none() {
            return Ok(());
        }
        if let Some(measured) = self.pose.latest() {
            self.publish_target(&mut c, &measured, None)?;
        }
        Ok(())
    }

    /// The last guard before a target is sent: at most [`GUARD_STEPS`] steps (`max_step_m`,
    /// `max_step_rad`) from the **measured** pose, so that an impedance controller lagging
    /// behind its targets (pressing into a surface) is never pulled further, and inside the
    /// workspace box. Within that the commands are the simulated robot's.
    fn guard(&self, measured: &Pose3, desired: &Pose3) -> Pose3 {
        let l = &self.limits;
        let (max_m, max_rad) = (GUARD_STEPS * l.max_step_m(), GUARD_STEPS * l.max_step_rad());
        let mut dt = desired.translation.vector - measured.translation.vector;
        let (lo, hi) = (l.workspace_min_world_m(), l.workspace_max_world_m());
        let dr = desired.rotation * measured.rotation.inverse();
        let t = desired.translation.vector;
        let inside = (0..3).all(|i| (lo[i]..=hi[i]).contains(&t[i]));
        if dt.norm() <= max_m && dr.angle() <= max_rad && inside {
            // Nothing to limit: the desired pose itself, bit for bit.
            return *desired;
        }
        if dt.norm() > max_m {
            dt *= max_m / dt.norm();
        }
        let mut p = measured.translation.vector + dt;
        for i in 0..3 {
            p[i] = p[i].clamp(lo[i], hi[i]);
        }
        let dr = match dr.axis_angle() {
            Some((axis, angle)) if angle > max_rad => UnitQuat::from_axis_angle(&axis, max_rad),
            _ => dr,
        };
        Pose3::from_parts(p.into(), dr * measured.rotation)
    }

    /// The width clamped to the range; a non-finite width becomes the smallest one, as
    /// [`RobotLimits::limit`] does.
    fn clamp_width(&self, w: f64) -> f64 {
        let [lo, hi] = self.limits.width_range_m();
        if w.is_finite() { w.clamp(lo, hi) } else { lo }
    }

    fn refuse_if_stale(&self) -> membrane_core::Result<()> {
        let stale = self.stale_inputs();
        if stale.is_empty() {
            return Ok(());
        }
        self.hold()
            .map_err(|e| device_err("ros2 robot", e.to_string()))?;
        Err(device_err(
            "ros2 robot",
            format!("holding: {} stale", stale.join(", ")),
        ))
    }

    /// Sends one guarded target and waits for the measured pose and width to reach it, or for
    /// the wrist force to reach the limit ([`Shared::wait_settled`]); `limited` says that the
    /// caller's limits already changed the command.
    fn command(
        &self,
        desired: Pose3,
        width_m: Option<f64>,
        limited: bool,
    ) -> membrane_core::Result<StepReport> {
        self.refuse_if_stale()?;
        let now = Instant::now();
        let measured = self
            .pose
            .fresh(now)
            .ok_or_else(|| device_err("ros2 robot", "grasp pose stale"))?;
        let target = self.guard(&measured, &desired);
        let width = width_m.map(|w| self.clamp_width(w));
        {
            let mut c = self.lock_commander();
            c.holding = false;
            let changed = (target.translation.vector - desired.translation.vector).norm() > 1e-12
                || target.rotation.angle_to(&desired.rotation) > 1e-12
                || matches!((width, width_m), (Some(a), Some(b)) if a != b);
            if changed || limited {
                c.clamped += 1;
            }
            self.publish_target(&mut c, &target, width)
                .map_err(|e| device_err("ros2 robot", e.to_string()))?;
        }
        self.wait_settled(&target, width)
    }

    /// The biased wrist force of the latest wrench sample, N; `None` before any bias.
    fn biased_force_n(&self) -> Option<f64> {
        let bias = (*self
            .wrench_bias
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner))?;
        let w = self.wrench.latest()?;
        Some((w.wrench.force_n - bias.force_n).norm())
    }

    /// Waits until the measured pose and width reach the target (or the settle timeout
    /// passes). Meanwhile a biased wrist force above the limit (and above the force at the
    /// start) stops the motion: the measured pose becomes the target and the report says so.
    fn wait_settled(
        &self,
        target: &Pose3,
        width: Option<f64>,
    ) -> membrane_core::Result<StepReport> {
        let c = &self.config.command;
        let end = Instant::now() + Duration::from_secs_f64(c.settle_timeout_s);
        let mut report = StepReport::default();
        // A command that starts above the limit may lower the force: it stops only when the
        // force rises past where it started.
        let start_n = self.biased_force_n().unwrap_or(0.0);
        loop {
            self.refuse_if_stale()?;
            let now = Instant::now();
            if let Some(f) = self.biased_force_n() {
                report.peak_force_n = Some(report.peak_force_n.map_or(f, |p| p.max(f)));
                if self.limits.force_exceeded(f) && f > start_n {
                    let measured = self
                        .pose
                        .fresh(now)
                        .ok_or_else(|| device_err("ros2 robot", "grasp pose stale"))?;
                    let mut cm = self.lock_commander();
                    cm.force_stops += 1;
                    self.publish_target(&mut cm, &measured, None)
                        .map_err(|e| device_err("ros2 robot", e.to_string()))?;
                    report.force_limited = true;
                    return Ok(report);
                }
            }
            let pose_ok = self.pose.fresh(now).is_some_and(|m| {
                (m.translation.vector - target.translation.vector).norm() <= c.settle_tolerance_m
                    && m.rotation.angle_to(&target.rotation) <= c.settle_tolerance_rad
            });
            let width_ok = match width {
                None => true,
                Some(w) => self
                    .width
                    .fresh(now)
                    .is_some_and(|m| (m - w).abs() <= c.settle_tolerance_width_m),
            };
            // In contact the target may be out of reach (impedance control): the motion has
            // settled when the timeout passes.
            if (pose_ok && width_ok) || now >= end {
                return Ok(report);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// The backend: one node, its subscriptions and the monitor.
pub struct Ros2Backend {
    node: Arc<Node>,
    shared: Arc<Shared>,
    _subscriptions: Vec<Subscription>,
    monitor: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Ros2Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ros2Backend")
            .field("node", &self.node)
            .finish()
    }
}

fn on<M, F>(stream_fault: F) -> impl Fn(Received<M>) -> Option<(M, SampleInfo)>
where
    F: Fn(&crate::node::FaultKind),
{
    move |r| match r {
        Received::Message(m, info) => Some((m, info)),
        Received::Fault(f) => {
            stream_fault(&f.kind);
            None
        }
    }
}

impl Ros2Backend {
    /// Subscribes to every input and declares the command publishers on `node`.
    pub fn new(node: Arc<Node>, config: Ros2Config) -> Result<Self> {
        config.validate("ros2 config")?;
        let limits = config.limits.robot_limits()?;
        let d = &config.deadlines;
        let commander = Commander {
            pose: node.publisher(&config.command.target_pose, Qos::default())?,
            gripper: node.publisher(&config.gripper.trajectory, Qos::default())?,
            target: None,
            holding: false,
            holds: 0,
            commands: 0,
            clamped: 0,
            force_stops: 0,
        };
        let shared = Arc::new(Shared {
            depth: [
                Stream::with_history(&config.left.depth, ms(d.depth_ms), DEPTH_HISTORY),
                Stream::with_history(&config.right.depth, ms(d.depth_ms), DEPTH_HISTORY),
            ],
            info: [
                Stream::new(&config.left.camera_info, ms(d.camera_info_ms)),
                Stream::new(&config.right.camera_info, ms(d.camera_info_ms)),
            ],
            wrench: Stream::with_history(&config.wrench.topic, ms(d.wrench_ms), WRENCH_HISTORY),
            pose: Stream::new(&config.pose.topic, ms(d.pose_ms)),
            width: Stream::new(&config.gripper.joint_states, ms(d.gripper_ms)),
            limits,
            commander: Mutex::new(commander),
            stop: AtomicBool::new(false),
            wrench_bias: Mutex::new(None),
            config,
        });
        let mut subs = Vec::new();
        let cfg = shared.config.clone();
        for (side, cam) in [(LEFT, &cfg.left), (RIGHT, &cfg.right)] {
            let s = Arc::clone(&shared);
            let take = on(move |k| s.depth[side].fault(k));
            let s = Arc::clone(&shared);
            subs.push(
                node.subscribe::<Image, _>(&cam.depth, Qos::sensor_data(), move |r| {
                    if let Some((img, info)) = take(r) {
                        match depth_frame(
                            &img,
                            &info,
                            s.info[side].latest().as_ref(),
                            s.depth[side].count(),
                        ) {
                            Ok(frame) => s.depth[side].push(frame, &info),
                            Err(reason) => s.depth[side].reject(reason),
                        }
                    }
                })?,
            );
            let s = Arc::clone(&shared);
            let take = on(move |k| s.info[side].fault(k));
            let s = Arc::clone(&shared);
            subs.push(node.subscribe::<CameraInfoMsg, _>(
                &cam.camera_info,
                Qos::sensor_data(),
                move |r| {
                    if let Some((m, info)) = take(r) {
                        match camera_info(m) {
                            Ok(c) => s.info[side].push(c, &info),
                            Err(reason) => s.info[side].reject(reason),
                        }
                    }
                },
            )?);
        }
        {
            let s = Arc::clone(&shared);
            let take = on(move |k| s.wrench.fault(k));
            let s = Arc::clone(&shared);
            subs.push(node.subscribe::<WrenchStamped, _>(
                &cfg.wrench.topic,
                Qos::sensor_data(),
                move |r| {
                    if let Some((m, info)) = take(r) {
                        match wrench_sample(&m, &info, s.wrench.count()) {
                            Ok(w) => s.wrench.push(w, &info),
                            Err(reason) => s.wrench.reject(reason),
                        }
                    }
                },
            )?);
        }
        match cfg.pose.source {
            PoseKind::Tf => {
                let s = Arc::clone(&shared);
                let take = on(move |k| s.pose.fault(k));
                let s = Arc::clone(&shared);
                let (parent, child) = (cfg.pose.parent_frame.clone(), cfg.pose.child_frame.clone());
                subs.push(node.subscribe::<TfMessage, _>(
                    &cfg.pose.topic,
                    Qos::default(),
                    move |r| {
                        if let Some((m, info)) = take(r) {
                            // `/tf` carries every frame: only ours counts, others are ignored.
                            for t in &m.transforms {
                                if strip(&t.header.frame_id) == strip(&parent)
                                    && strip(&t.child_frame_id) == strip(&child)
                                {
                                    match pose_from_parts(t.translation, t.rotation) {
                                        Some(p) => s.pose.push(p, &info),
                                        None => s.pose.reject(format!(
                                            "{parent} -> {child}: non-finite or non-unit transform"
                                        )),
                                    }
                                }
                            }
                        }
                    },
                )?);
            }
            PoseKind::PoseStamped => {
                let s = Arc::clone(&shared);
                let take = on(move |k| s.pose.fault(k));
                let s = Arc::clone(&shared);
                let parent = cfg.pose.parent_frame.clone();
                subs.push(node.subscribe::<PoseStamped, _>(
                    &cfg.pose.topic,
                    Qos::default(),
                    move |r| {
                        if let Some((m, info)) = take(r) {
                            if strip(&m.header.frame_id) != strip(&parent) {
                                s.pose.reject(format!(
                                    "pose in frame {:?}, expected {parent:?}",
                                    m.header.frame_id
                                ));
                            } else {
                                match pose_from_parts(m.position, m.orientation) {
                                    Some(p) => s.pose.push(p, &info),
                                    None => s.pose.reject("non-finite or non-unit pose".to_owned()),
                                }
                            }
                        }
                    },
                )?);
            }
        }
        {
            let s = Arc::clone(&shared);
            let take = on(move |k| s.width.fault(k));
            let s = Arc::clone(&shared);
            let g = cfg.gripper.clone();
            subs.push(node.subscribe::<JointState, _>(
                &g.joint_states,
                Qos::default(),
                move |r| {
                    if let Some((m, info)) = take(r)
                        && let Some(i) = m.name.iter().position(|n| *n == g.joint)
                    {
                        match m.position.get(i) {
                            Some(p) if p.is_finite() => s
                                .width
                                .push(g.width_offset_m + g.width_per_position * p, &info),
                            _ => s
                                .width
                                .reject(format!("joint {} has no finite position", g.joint)),
                        }
                    }
                },
            )?);
        }
        let monitor = {
            let s = Arc::clone(&shared);
            std::thread::Builder::new()
                .name("ros2-monitor".to_owned())
                .spawn(move || {
                    // Holding needs a measured pose to hold at: only once one has arrived.
                    while !s.stop.load(Ordering::Relaxed) {
                        let any_stale = s.inputs().iter().any(|(_, stale)| *stale);
                        if any_stale && s.pose.latest().is_some() {
                            let _ = s.hold();
                        }
                        std::thread::sleep(MONITOR_PERIOD);
                    }
                })
                .map_err(|source| Error::Io {
                    context: "spawning the ros2 monitor thread".to_owned(),
                    source,
                })?
        };
        Ok(Self {
            node,
            shared,
            _subscriptions: subs,
            monitor: Some(monitor),
        })
    }

    /// The node.
    pub fn node(&self) -> &Arc<Node> {
        &self.node
    }

    /// The configuration.
    pub fn config(&self) -> &Ros2Config {
        &self.shared.config
    }

    /// Waits up to `timeout` until every input has delivered a fresh value.
    pub fn wait_ready(&self, timeout: Duration) -> Result<()> {
        let end = Instant::now() + timeout;
        loop {
            let mut missing = self.shared.stale_inputs();
            let now = Instant::now();
            for (i, cam) in [&self.shared.config.left, &self.shared.config.right]
                .iter()
                .enumerate()
            {
                if self.shared.info[i].latest().is_none() {
                    missing.push(cam.camera_info.clone());
                }
            }
            if missing.is_empty() {
                return Ok(());
            }
            if now >= end {
                return Err(Error::Sample {
                    topic: missing.join(", "),
                    reason: format!("no fresh data within {} ms", timeout.as_millis()),
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// One bubble's camera; needs its camera model, waited for up to the camera-info
    /// deadline.
    pub fn camera(&self, side: Side) -> Result<Ros2Camera> {
        let s = &self.shared;
        let side = side.index();
        let stream = &s.info[side];
        let info = match stream.latest() {
            Some(i) => i,
            None => stream
                .wait_newer(0, stream.deadline())
                .map(|(i, _)| i)
                .ok_or_else(|| Error::Sample {
                    topic: stream.stats().topic,
                    reason: format!("no camera info within {} ms", stream.deadline().as_millis()),
                })?,
        };
        Ok(Ros2Camera {
            shared: Arc::clone(s),
            side,
            info,
            taken: s.depth[side].count(),
            in_order: false,
        })
    }

    /// The wrist F/T sensor.
    pub fn wrench_sensor(&self) -> Ros2Wrench {
        Ros2Wrench {
            shared: Arc::clone(&self.shared),
            frame_id: "ft_sensor".to_owned(),
            taken: self.shared.wrench.count(),
            bias: Wrench::default(),
            in_order: false,
        }
    }

    /// The robot, enforcing the TOML's `[limits]` ([`Robot::limits`]) on every command.
    pub fn robot(&self) -> Ros2Robot {
        Ros2Robot {
            shared: Arc::clone(&self.shared),
        }
    }

    /// Every stream's counters and the command path's state.
    pub fn health(&self) -> Health {
        let s = &self.shared;
        let streams = s.stats();
        let down_after = s.config.deadlines.down_after_s * 1e3;
        let down = streams
            .iter()
            .filter(|st| st.stale && st.age_ms.is_none_or(|a| a > down_after))
            .map(|st| st.topic.clone())
            .collect();
        let c = s.lock_commander();
        Health {
            streams,
            holding: c.holding,
            holds: c.holds,
            commands: c.commands,
            clamped_commands: c.clamped,
            force_stops: c.force_stops,
            down,
        }
    }

    /// Waits for a measured grasp pose newer than the `after`-th; returns it with the new count
    /// (the recorder's way to log every pose once).
    pub fn wait_pose(&self, after: u64, timeout: Duration) -> Option<(Pose3, u64)> {
        self.shared.pose.wait_newer(after, timeout)
    }

    /// Waits for a gripper width newer than the `after`-th.
    pub fn wait_width(&self, after: u64, timeout: Duration) -> Option<(f64, u64)> {
        self.shared.width.wait_newer(after, timeout)
    }

    /// Measured grasp poses received so far (for [`Ros2Backend::wait_pose`]).
    pub fn pose_count(&self) -> u64 {
        self.shared.pose.count()
    }

    /// Gripper widths received so far (for [`Ros2Backend::wait_width`]).
    pub fn width_count(&self) -> u64 {
        self.shared.width.count()
    }

    /// The inputs (depth streams, wrench, pose, gripper state) that are stale now.
    pub fn stale_inputs(&self) -> Vec<String> {
        self.shared.stale_inputs()
    }

    /// Forgets the last commanded pose: someone else (an operator, a feeder) has moved the
    /// arm, so the next relative command starts from the measured pose. Nothing is sent.
    pub fn reset_target(&self) {
        let mut c = self.shared.lock_commander();
        c.target = None;
        c.holding = false;
    }

    /// When `topic`'s stream was found stale (for dead-stream detection times).
    pub fn stale_since(&self, topic: &str) -> Option<Instant> {
        let s = &self.shared;
        let c = &s.config;
        if topic == c.left.depth {
            s.depth[LEFT].stale_since()
        } else if topic == c.right.depth {
            s.depth[RIGHT].stale_since()
        } else if topic == c.wrench.topic {
            s.wrench.stale_since()
        } else if topic == c.pose.topic {
            s.pose.stale_since()
        } else if topic == c.gripper.joint_states {
            s.width.stale_since()
        } else {
            None
        }
    }
}

impl Drop for Ros2Backend {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.monitor.take() {
            let _ = h.join();
        }
    }
}

/// Converts an image into a frame: size and encoding checked against the camera model.
fn depth_frame(
    img: &Image,
    info: &SampleInfo,
    model: Option<&CameraInfo>,
    seq: u64,
) -> std::result::Result<DepthFrame, String> {
    let (w, h) = (img.width as usize, img.height as usize);
    if let Some(m) = model
        && (m.width, m.height) != (w, h)
    {
        return Err(format!(
            "image {w}x{h} does not match its camera model {}x{}",
            m.width, m.height
        ));
    }
    let depth = depth_pixels(
        &img.encoding,
        img.is_bigendian != 0,
        w,
        h,
        img.step as usize,
        &img.data,
    )?;
    let mut frame =
        DepthFrame::new(img.header.frame_id.clone(), w, h, depth).map_err(|e| e.to_string())?;
    frame.seq = seq;
    frame.stamp_sensor_ns = img.header.stamp_ns().ok_or("negative or malformed stamp")?;
    frame.stamp_host_ns = info.received_unix_ns;
    Ok(frame)
}

fn camera_info(m: CameraInfoMsg) -> std::result::Result<CameraInfo, String> {
    let k = m.k;
    if m.width == 0
        || m.height == 0
        || !(k[0] > 0.0 && k[4] > 0.0)
        || k.iter().any(|v| !v.is_finite())
    {
        return Err(format!(
            "invalid camera model: {}x{}, K = {k:?}",
            m.width, m.height
        ));
    }
    Ok(CameraInfo {
        frame_id: m.header.frame_id,
        width: m.width as usize,
        height: m.height as usize,
        k,
        distortion_model: m.distortion_model,
        d: m.d,
    })
}

fn wrench_sample(
    m: &WrenchStamped,
    info: &SampleInfo,
    seq: u64,
) -> std::result::Result<WrenchSample, String> {
    if !m.force.iter().chain(&m.torque).all(|v| v.is_finite()) {
        return Err("non-finite wrench".to_owned());
    }
    Ok(WrenchSample {
        frame_id: m.header.frame_id.clone(),
        seq,
        stamp_sensor_ns: m.header.stamp_ns().ok_or("negative or malformed stamp")?,
        stamp_host_ns: info.received_unix_ns,
        wrench: Wrench::new(
            Vector3::new(m.force[0], m.force[1], m.force[2]),
            Vector3::new(m.torque[0], m.torque[1], m.torque[2]),
        ),
    })
}

/// One bubble camera over ROS 2.
pub struct Ros2Camera {
    shared: Arc<Shared>,
    side: usize,
    info: CameraInfo,
    taken: u64,
    in_order: bool,
}

impl Ros2Camera {
    /// With `true`, [`DepthCamera::capture`] returns every frame in arrival order (from the
    /// oldest of the last [`DEPTH_HISTORY`] not yet returned) instead of the latest: for a
    /// peer that serves each state's frames in sequence, the sim bridge, whose `k`-th frame
    /// after a command is the simulated backend's `k`-th. A live robot wants the latest.
    pub fn set_in_order(&mut self, in_order: bool) {
        self.in_order = in_order;
    }
}

impl DepthCamera for Ros2Camera {
    fn camera_info(&self) -> &CameraInfo {
        &self.info
    }

    /// The latest frame not yet returned (in order: the next one); [`membrane_core::Error::Timeout`]
    /// when none arrives within the depth deadline.
    fn capture(&mut self) -> membrane_core::Result<DepthFrame> {
        let stream = &self.shared.depth[self.side];
        let next = if self.in_order {
            stream.wait_next(self.taken, stream.deadline())
        } else {
            stream.wait_newer(self.taken, stream.deadline())
        };
        match next {
            Some((frame, n)) => {
                self.taken = n;
                Ok(frame)
            }
            None => Err(membrane_core::Error::Timeout {
                device: stream.stats().topic,
                waiting_for: "depth image".to_owned(),
                after_ms: stream.deadline().as_millis() as u64,
            }),
        }
    }
}

/// The wrist F/T sensor over ROS 2.
pub struct Ros2Wrench {
    shared: Arc<Shared>,
    frame_id: String,
    taken: u64,
    bias: Wrench,
    in_order: bool,
}

/// Samples averaged by [`WrenchSensor::bias`] (the same count as the simulated backend's).
pub use membrane_core::BIAS_SAMPLES;

impl Ros2Wrench {
    /// With `true`, reads return every sample in arrival order (from the oldest of the last
    /// [`WRENCH_HISTORY`] not yet returned) instead of the latest; see
    /// [`Ros2Camera::set_in_order`].
    pub fn set_in_order(&mut self, in_order: bool) {
        self.in_order = in_order;
    }

    /// Biases on the mean of [`BIAS_SAMPLES`] samples, the first of them the first sample
    /// stamped at or after `min_stamp_ns` (the sender's clock); earlier ones are skipped.
    pub fn bias_after(&mut self, min_stamp_ns: u64) -> membrane_core::Result<()> {
        let first = self.next_raw_after(min_stamp_ns)?;
        let (mut f, mut t) = (first.wrench.force_n, first.wrench.torque_nm);
        for _ in 1..BIAS_SAMPLES {
            let s = self.next_raw()?;
            f += s.wrench.force_n;
            t += s.wrench.torque_nm;
        }
        let n = BIAS_SAMPLES as f64;
        self.bias = Wrench::new(f / n, t / n);
        *self
            .shared
            .wrench_bias
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(self.bias);
        Ok(())
    }

    /// [`WrenchSensor::read`] of the first sample stamped at or after `min_stamp_ns` (the
    /// sender's clock); earlier ones are skipped.
    pub fn read_after(&mut self, min_stamp_ns: u64) -> membrane_core::Result<WrenchSample> {
        let s = self.next_raw_after(min_stamp_ns)?;
        Ok(self.unbiased(s))
    }

    /// The next raw sample stamped at or after `min_stamp_ns`, skipping at most
    /// [`MAX_SKIPPED`] earlier ones.
    fn next_raw_after(&mut self, min_stamp_ns: u64) -> membrane_core::Result<WrenchSample> {
        for _ in 0..=MAX_SKIPPED {
            let s = self.next_raw()?;
            if s.stamp_sensor_ns >= min_stamp_ns {
                return Ok(s);
            }
        }
        Err(device_err(
            &self.shared.config.wrench.topic,
            "no wrench stamped after the acknowledged command",
        ))
    }

    fn unbiased(&self, mut s: WrenchSample) -> WrenchSample {
        s.wrench = Wrench::new(
            s.wrench.force_n - self.bias.force_n,
            s.wrench.torque_nm - self.bias.torque_nm,
        );
        s
    }

    fn next_raw(&mut self) -> membrane_core::Result<WrenchSample> {
        let stream = &self.shared.wrench;
        let next = if self.in_order {
            stream.wait_next(self.taken, stream.deadline())
        } else {
            stream.wait_newer(self.taken, stream.deadline())
        };
        match next {
            Some((w, n)) => {
                self.taken = n;
                Ok(w)
            }
            None => Err(membrane_core::Error::Timeout {
                device: stream.stats().topic,
                waiting_for: "wrench".to_owned(),
                after_ms: stream.deadline().as_millis() as u64,
            }),
        }
    }
}

impl WrenchSensor for Ros2Wrench {
    fn frame_id(&self) -> &str {
        &self.frame_id
    }

    fn read(&mut self) -> membrane_core::Result<WrenchSample> {
        let s = self.next_raw()?;
        Ok(self.unbiased(s))
    }

    /// The mean of the next [`BIAS_SAMPLES`] samples becomes the bias.
    fn bias(&mut self) -> membrane_core::Result<()> {
        self.bias_after(0)
    }
}

/// The arm and gripper over ROS 2.
pub struct Ros2Robot {
    shared: Arc<Shared>,
}

impl Ros2Robot {
    fn measured(&self) -> membrane_core::Result<Pose3> {
        self.shared
            .pose
            .fresh(Instant::now())
            .ok_or_else(|| device_err(&self.shared.config.pose.topic, "grasp pose stale"))
    }

    /// The pose the next command starts from: the last target, or the measured pose after a
    /// hold or before the first command.
    fn base(&self) -> membrane_core::Result<Pose3> {
        let last = {
            let c = self.shared.lock_commander();
            if c.holding { None } else { c.target }
        };
        match last {
            Some(p) => Ok(p),
            None => self.measured(),
        }
    }
}

impl Robot for Ros2Robot {
    fn grasp_pose(&mut self) -> membrane_core::Result<Pose3> {
        self.measured()
    }

    fn gripper_width_m(&mut self) -> membrane_core::Result<f64> {
        self.shared.width.fresh(Instant::now()).ok_or_else(|| {
            device_err(
                &self.shared.config.gripper.joint_states,
                "gripper width stale",
            )
        })
    }

    /// The TOML's `[limits]`.
    fn limits(&self) -> RobotLimits {
        self.shared.limits
    }

    /// The grasp frame moves as `membrane_core::robot_model::next_grasp_pose` says from the last
    /// commanded pose (the measured one after a hold), after [`RobotLimits::limit`] from that
    /// pose, as the simulated robot does; the target is then kept within [`GUARD_STEPS`] steps
    /// of the measured pose and inside the workspace box. Blocks until settled, or until the
    /// biased wrist force exceeds `[limits] max_wrist_force_n` (the motion stops there).
    fn execute(&mut self, action: BoundedAction) -> membrane_core::Result<StepReport> {
        self.shared.refuse_if_stale()?;
        let base = self.base()?;
        let a = action.get();
        let limited = self.shared.limits.limit(&base, &a);
        let desired = base
            * membrane_core::robot_model::grasp_motion(
                &base,
                limited.dy_m,
                limited.dz_m,
                limited.dphi_rad,
            );
        self.shared
            .command(desired, Some(limited.grasp_width_m), limited != a)
    }

    /// A straight walk from the measured pose in steps of at most the per-step limit; a target
    /// outside the workspace box is an error and nothing is sent.
    fn move_to(&mut self, x_world_grasp: Pose3) -> membrane_core::Result<()> {
        let l = self.shared.limits;
        if !l.contains(&x_world_grasp.translation.vector) {
            return Err(membrane_core::Error::InvalidParameter {
                field: "x_world_grasp".to_owned(),
                reason: format!(
                    "target {:?} is outside the robot's workspace",
                    x_world_grasp.translation.vector.as_slice()
                ),
            });
        }
        self.shared.refuse_if_stale()?;
        let measured = self.measured()?;
        let dist = (x_world_grasp.translation.vector - measured.translation.vector).norm();
        let angle = x_world_grasp.rotation.angle_to(&measured.rotation);
        let steps = (dist / l.max_step_m())
            .max(angle / l.max_step_rad())
            .ceil()
            .clamp(1.0, 1e6) as usize;
        for i in 1..=steps {
            let s = i as f64 / steps as f64;
            let target = measured.lerp_slerp(&x_world_grasp, s);
            if self.shared.command(target, None, false)?.force_limited {
                return Err(device_err(
                    "ros2 robot",
                    format!(
                        "the move stopped: the wrist force reached the limit of {} N",
                        self.shared.limits.max_wrist_force_n()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Moves the gripper only (the last target is sent again with the width).
    fn set_width(&mut self, width_m: f64) -> membrane_core::Result<()> {
        self.shared.refuse_if_stale()?;
        let pose = self.base()?;
        self.shared.command(pose, Some(width_m), false)?;
        Ok(())
    }

    /// The measured pose becomes the target; no new targets until the next command.
    fn hold(&mut self) -> membrane_core::Result<()> {
        self.shared
            .hold()
            .map_err(|e| device_err("ros2 robot", e.to_string()))
    }
}
