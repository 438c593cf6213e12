//! The live ROS 2 backend as an episode drives it (`membrane run --backend ros2`): the
//! backend's cameras, F/T sensor and robot, wrapped so that an episode rides through short
//! stalls and ends when a stream is down, a feeder, and the ground truth when the other side
//! is `membrane ros2 sim-bridge`.
//!
//! - **Stale and down streams.** While any input is stale the backend holds the robot and
//!   refuses commands; the wrappers here wait (the robot holding) and retry, polling every
//!   [`RIDE_POLL`], until the input is fresh again, or until a stream has been stale for
//!   `deadlines.down_after_s` ([`Health::down`](membrane_ros2::backend::Health)): then the call
//!   fails with an error naming the down streams, and the episode runner holds the robot,
//!   saves the partial log and returns that error (`membrane run` exits non-zero). A command
//!   refused while stale is sent again, from the measured pose, once the inputs are fresh.
//! - **Feeder.** On a live robot the operator feeds the tool ([`Ros2Feeder::Operator`]): on
//!   `release` the gripper opens to its widest and the operator has `feed_wait` to take the
//!   tool out; on `feed` the operator has `feed_wait` to hold the tool in the hand (the
//!   requested in-hand pose is printed) before the gripper closes; `move_to` walks the arm
//!   through free space ([`Robot::move_to`]). Against a sim bridge the simulator's feeder does
//!   it ([`Ros2Feeder::Bridge`], the side channel of [`membrane_ros2::sim`]).
//! - **Ground truth.** A bridge publishes its world's truth ([`BridgeTruth`], an
//!   [`EpisodeTruth`]): the episode is scored on the real ink and the true angle. After each
//!   command and feeder request the wrappers wait for the bridge's acknowledgement, then take
//!   only frames and wrenches stamped after it and a measured pose and width received after
//!   it, so every state is the one the command reached, as on the simulated backend. A live
//!   robot has no truth: a drawing's coverage is unavailable and pivoting is scored on the
//!   estimated angle.

use anyhow::Context;
use membrane_control::run_loop::{EpisodeTruth, Tap, TapCamera, TapWrench};
use membrane_core::math::{InHandPose, Pose3};
use membrane_core::{
    BoundedAction, CameraInfo, DepthCamera, DepthFrame, Robot, RobotLimits, Side, StepReport,
    WrenchSample, WrenchSensor,
};
use membrane_ros2::backend::{Ros2Backend, Ros2Camera, Ros2Robot, Ros2Wrench};
use membrane_ros2::pose::pose_to_array;
use membrane_ros2::sim::{
    FeederClient, FeederOp, GROUND_TRUTH_TOPIC, GroundTruthMsg, TruthListener,
};
use membrane_ros2::{Node, Ros2Config};
use membrane_scene::ToolModel;
use membrane_tasks::TaskName;
use membrane_tasks::rig::{Feeder, Label, Labeller, SensorRig};
use membrane_tasks::score::BoardMask;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How often a wrapper re-checks a stale or down input while it waits.
pub const RIDE_POLL: Duration = Duration::from_millis(10);

/// Frames stamped before an acknowledgement that a camera wrapper discards at most before it
/// reports an error (at 45 Hz, many seconds of frames; wrenches: `Ros2Wrench::read_after`).
pub const MAX_DISCARDED: usize = 10_000;

/// How the rig is set up.
#[derive(Debug, Clone)]
pub struct RigOptions {
    /// How long to wait for every input to deliver a first fresh value.
    pub ready_timeout: Duration,
    /// How long to listen for a sim bridge's ground truth before taking the other side for a
    /// live robot.
    pub truth_wait: Duration,
    /// Live robot: the operator's time to take out or put in the tool.
    pub feed_wait: Duration,
    /// Longest wait for a bridge's acknowledgement of a command or feeder request (its
    /// simulator computes the action meanwhile).
    pub ack_timeout: Duration,
    /// A data collection (`cargo xtask collect --backend ros2`): a hold of the robot (a stale
    /// input) or a command that the robot's limits changed fails the sequence's next robot
    /// call instead of being ridden through, and a wrist force above `max_force_n` holds the
    /// robot and fails the read, so that the sequence ends without being recorded. Each
    /// feeder request starts a new sequence.
    pub collect: bool,
    /// With `collect`: the largest force the wrist may measure (after its bias), N.
    pub max_force_n: Option<f64>,
    /// Live robot: prompt the operator on the terminal and wait for Enter (instead of giving
    /// `feed_wait`).
    pub prompt: bool,
    /// Set by Ctrl-C: every later call fails (the robot told to hold) and no prompt waits.
    pub stop: Option<Arc<AtomicBool>>,
}

impl Default for RigOptions {
    fn default() -> Self {
        Self {
            ready_timeout: Duration::from_secs(30),
            truth_wait: Duration::from_secs(1),
            feed_wait: Duration::from_secs(10),
            ack_timeout: Duration::from_secs(120),
            collect: false,
            max_force_n: None,
            prompt: false,
            stop: None,
        }
    }
}

/// What the wrappers share: the backend, the bridge's truth, and what the last
/// acknowledgement requires of the next samples.
pub struct RigSync {
    backend: Arc<Ros2Backend>,
    truth: Option<Arc<TruthListener>>,
    /// Commands the bridge and we had counted when the rig was made.
    base_bridge: u64,
    base_ours: u64,
    /// Frames and wrenches stamped before this (the bridge's clock, ns) are from before the
    /// last acknowledged command.
    min_stamp_ns: AtomicU64,
    /// Pose and width counts the next reads must exceed.
    pose_after: Mutex<Option<u64>>,
    width_after: Mutex<Option<u64>>,
    ack_timeout: Duration,
    /// [`RigOptions::collect`].
    collect: bool,
    /// [`RigOptions::max_force_n`].
    max_force_n: Option<f64>,
    /// The backend's hold count when the current sequence began.
    holds_base: AtomicU64,
    /// [`RigOptions::stop`].
    stop: Option<Arc<AtomicBool>>,
}

fn device(device: &str, reason: impl Into<String>) -> membrane_core::Error {
    membrane_core::Error::Device {
        device: device.to_owned(),
        reason: reason.into(),
    }
}

impl RigSync {
    /// Whether Ctrl-C was pressed.
    pub fn interrupted(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    }

    /// A new sequence begins (a feeder request): holds before now no longer end it.
    fn new_sequence(&self) {
        self.holds_base
            .store(self.backend.health().holds, Ordering::SeqCst);
    }

    /// With [`RigOptions::collect`]: the error of a sequence during which the robot held.
    fn held(&self) -> membrane_core::Result<()> {
        if self.collect && self.backend.health().holds > self.holds_base.load(Ordering::SeqCst) {
            return Err(device(
                "ros2 robot",
                "the robot held during the sequence (a stale input): the sequence ends unrecorded",
            ));
        }
        Ok(())
    }

    /// The error of the streams that are down, or of Ctrl-C, if any.
    fn down(&self) -> Option<membrane_core::Error> {
        if self.interrupted() {
            let _ = self.backend.robot().hold();
            return Some(device("operator", "interrupted (Ctrl-C): the robot holds"));
        }
        let h = self.backend.health();
        if h.down.is_empty() {
            return None;
        }
        Some(device(
            &h.down.join(", "),
            format!(
                "stream down: no data for longer than {} s (deadlines.down_after_s); the episode ends",
                self.backend.config().deadlines.down_after_s
            ),
        ))
    }

    /// Calls `f` until it succeeds, waiting out stale inputs, failing when a stream is down
    /// or with any other error.
    fn ride<T>(&self, mut f: impl FnMut() -> membrane_core::Result<T>) -> membrane_core::Result<T> {
        loop {
            if let Some(e) = self.down() {
                return Err(e);
            }
            match f() {
                Ok(v) => return Ok(v),
                Err(e) => {
                    let stale = matches!(e, membrane_core::Error::Timeout { .. })
                        || !self.backend.stale_inputs().is_empty();
                    if !stale {
                        return Err(e);
                    }
                    if let Some(down) = self.down() {
                        return Err(down);
                    }
                    std::thread::sleep(RIDE_POLL);
                }
            }
        }
    }

    /// After an acknowledgement of an event at `stamp_ns`: later samples only.
    fn acknowledged(&self, stamp_ns: u64) {
        self.min_stamp_ns.fetch_max(stamp_ns, Ordering::SeqCst);
        *self.pose_after.lock().unwrap_or_else(|p| p.into_inner()) =
            Some(self.backend.pose_count());
        *self.width_after.lock().unwrap_or_else(|p| p.into_inner()) =
            Some(self.backend.width_count());
    }

    /// Waits until the bridge has executed every command we sent (no bridge: returns at once).
    fn after_command(&self) -> membrane_core::Result<()> {
        let Some(truth) = &self.truth else {
            return Ok(());
        };
        let sent = self
            .backend
            .health()
            .commands
            .saturating_sub(self.base_ours);
        let end = Instant::now() + self.ack_timeout;
        loop {
            if let Some(e) = self.down() {
                return Err(e);
            }
            let base = self.base_bridge;
            if let Some(t) = truth.wait(Duration::from_millis(100), |t| {
                t.commands.saturating_sub(base) >= sent
            }) {
                self.acknowledged(t.acknowledged_ns());
                return Ok(());
            }
            if Instant::now() >= end {
                return Err(membrane_core::Error::Timeout {
                    device: GROUND_TRUTH_TOPIC.to_owned(),
                    waiting_for: format!("the bridge executing command {sent}"),
                    after_ms: self.ack_timeout.as_millis() as u64,
                });
            }
        }
    }

    fn min_stamp(&self) -> u64 {
        self.min_stamp_ns.load(Ordering::SeqCst)
    }

    /// Waits for a value counted after `slot`'s count, once.
    fn wait_after(
        &self,
        slot: &Mutex<Option<u64>>,
        what: &str,
        wait: impl Fn(u64, Duration) -> Option<u64>,
    ) -> membrane_core::Result<()> {
        let after = slot.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let Some(after) = after {
            let end = Instant::now() + self.ack_timeout;
            loop {
                if let Some(e) = self.down() {
                    return Err(e);
                }
                if wait(after, Duration::from_millis(100)).is_some() {
                    break;
                }
                if Instant::now() >= end {
                    return Err(membrane_core::Error::Timeout {
                        device: what.to_owned(),
                        waiting_for: "a value after the acknowledged command".to_owned(),
                        after_ms: self.ack_timeout.as_millis() as u64,
                    });
                }
            }
        }
        Ok(())
    }
}

/// A bubble camera that waits out stale streams and, against a bridge, returns only frames
/// stamped after the last acknowledged command.
pub struct SyncCamera {
    inner: Ros2Camera,
    sync: Arc<RigSync>,
}

impl DepthCamera for SyncCamera {
    fn camera_info(&self) -> &CameraInfo {
        self.inner.camera_info()
    }

    fn capture(&mut self) -> membrane_core::Result<DepthFrame> {
        let sync = Arc::clone(&self.sync);
        sync.ride(|| {
            for _ in 0..MAX_DISCARDED {
                let f = self.inner.capture()?;
                if f.stamp_sensor_ns >= sync.min_stamp() {
                    return Ok(f);
                }
            }
            Err(device(
                &self.inner.camera_info().frame_id,
                "no frame stamped after the acknowledged command",
            ))
        })
    }
}

/// The wrist sensor that waits out a stale stream and, against a bridge, returns only
/// samples stamped after the last acknowledged command.
pub struct SyncWrench {
    inner: Ros2Wrench,
    sync: Arc<RigSync>,
    /// Whether a bias has been taken: the force limit applies to the biased force (what the
    /// environment and the tool add to the unloaded hand), not to the hand's own weight.
    biased: bool,
}

impl WrenchSensor for SyncWrench {
    fn frame_id(&self) -> &str {
        self.inner.frame_id()
    }

    fn read(&mut self) -> membrane_core::Result<WrenchSample> {
        let sync = Arc::clone(&self.sync);
        let sample = sync.ride(|| self.inner.read_after(sync.min_stamp()))?;
        if let Some(limit) = sync.max_force_n.filter(|_| sync.collect && self.biased) {
            let force = sample.wrench.force_n.norm();
            if force > limit {
                let _ = sync.backend.robot().hold();
                return Err(device(
                    self.inner.frame_id(),
                    format!(
                        "force {force:.1} N above the limit {limit:.1} N: the robot holds, the sequence ends unrecorded"
                    ),
                ));
            }
        }
        Ok(sample)
    }

    /// Biases on samples after the last acknowledged command.
    fn bias(&mut self) -> membrane_core::Result<()> {
        let sync = Arc::clone(&self.sync);
        sync.ride(|| self.inner.bias_after(sync.min_stamp()))?;
        self.biased = true;
        Ok(())
    }
}

/// The robot that waits out stale inputs (holding), fails when a stream is down, and against
/// a bridge returns from a command once the bridge has executed it.
pub struct SyncRobot {
    inner: Ros2Robot,
    sync: Arc<RigSync>,
}

impl Robot for SyncRobot {
    fn grasp_pose(&mut self) -> membrane_core::Result<Pose3> {
        let s = Arc::clone(&self.sync);
        s.wait_after(&s.pose_after, &s.backend.config().pose.topic, |after, t| {
            s.backend.wait_pose(after, t).map(|(_, n)| n)
        })?;
        let pose = s.ride(|| self.inner.grasp_pose())?;
        s.held()?;
        Ok(pose)
    }

    fn gripper_width_m(&mut self) -> membrane_core::Result<f64> {
        let s = Arc::clone(&self.sync);
        s.wait_after(
            &s.width_after,
            &s.backend.config().gripper.joint_states,
            |after, t| s.backend.wait_width(after, t).map(|(_, n)| n),
        )?;
        let width = s.ride(|| self.inner.gripper_width_m())?;
        s.held()?;
        Ok(width)
    }

    fn limits(&self) -> RobotLimits {
        self.inner.limits()
    }

    /// With [`RigOptions::collect`], a command the robot's limits changed (the per-step and
    /// workspace limits, or the wrist force limit stopping it), or a hold during the
    /// sequence, is an error once the command is done.
    fn execute(&mut self, action: BoundedAction) -> membrane_core::Result<StepReport> {
        let s = Arc::clone(&self.sync);
        s.held()?;
        let clamped = s.backend.health().clamped_commands;
        let report = s.ride(|| self.inner.execute(action))?;
        s.after_command()?;
        s.held()?;
        if s.collect && (report.force_limited || s.backend.health().clamped_commands > clamped) {
            return Err(device(
                "ros2 robot",
                "the robot's limits changed the command ([limits]): the sequence ends unrecorded",
            ));
        }
        Ok(report)
    }

    fn move_to(&mut self, x_world_grasp: Pose3) -> membrane_core::Result<()> {
        let s = Arc::clone(&self.sync);
        s.ride(|| self.inner.move_to(x_world_grasp))?;
        s.after_command()
    }

    fn set_width(&mut self, width_m: f64) -> membrane_core::Result<()> {
        let s = Arc::clone(&self.sync);
        s.ride(|| self.inner.set_width(width_m))?;
        s.after_command()
    }

    /// Holds at once, without waiting for anything (also when the streams are down).
    fn hold(&mut self) -> membrane_core::Result<()> {
        self.inner.hold()
    }
}

/// Who puts the tool into the hand.
pub enum Ros2Feeder {
    /// The simulator's feeder behind a sim bridge.
    Bridge {
        /// Sends the requests.
        client: FeederClient,
        /// Acknowledges them.
        truth: Arc<TruthListener>,
        /// The wrappers' shared state (reset after each request).
        sync: Arc<RigSync>,
    },
    /// A person at a live robot, given `wait` for each step (or prompted to press Enter);
    /// the robot opens and closes the gripper and walks to poses.
    Operator {
        /// The arm and gripper.
        robot: SyncRobot,
        /// The operator's time per step.
        wait: Duration,
        /// Prompt and wait for Enter instead of `wait`.
        prompt: bool,
    },
}

/// Waits for the operator: Enter on the terminal when `prompt`, else `wait`; fails on Ctrl-C
/// or when the terminal is closed.
fn operator_wait(sync: &RigSync, prompt: bool, wait: Duration) -> membrane_tasks::Result<()> {
    if sync.interrupted() {
        return Err(membrane_tasks::Error::Hardware(device(
            "operator",
            "interrupted (Ctrl-C)",
        )));
    }
    if !prompt {
        std::thread::sleep(wait);
        return Ok(());
    }
    eprint!("operator: press Enter when done ");
    let mut line = String::new();
    let n = std::io::stdin()
        .read_line(&mut line)
        .map_err(|e| feeder_err(format!("reading the terminal: {e}")))?;
    if n == 0 {
        return Err(feeder_err(
            "the terminal is closed: no operator to feed the tool",
        ));
    }
    if sync.interrupted() {
        return Err(membrane_tasks::Error::Hardware(device(
            "operator",
            "interrupted (Ctrl-C)",
        )));
    }
    Ok(())
}

fn feeder_err(e: impl std::fmt::Display) -> membrane_tasks::Error {
    membrane_tasks::Error::Hardware(device("feeder", e.to_string()))
}

impl Ros2Feeder {
    /// A new block of a data collection with seed `seed`: against a sim bridge its world is
    /// replaced with a fresh one of that seed (the simulated backend's world of the block); a
    /// live robot has nothing to do.
    pub fn new_world(&mut self, seed: u64) -> membrane_tasks::Result<()> {
        self.request(FeederOp::NewWorld { seed })
    }

    fn request(&mut self, op: FeederOp) -> membrane_tasks::Result<()> {
        let Self::Bridge {
            client,
            truth,
            sync,
        } = self
        else {
            return Ok(());
        };
        if let Some(e) = sync.down() {
            return Err(e.into());
        }
        sync.new_sequence();
        let give_up = || sync.down().map(|e| e.to_string());
        let ack = client
            .request_unless(op, truth, sync.ack_timeout, &give_up)
            .map_err(feeder_err)?;
        // The feeder moved the hand: the next command starts from the measured pose.
        sync.backend.reset_target();
        sync.acknowledged(ack.acknowledged_ns());
        Ok(())
    }
}

impl Feeder for Ros2Feeder {
    fn release(&mut self) -> membrane_tasks::Result<()> {
        match self {
            Self::Bridge { .. } => self.request(FeederOp::Release),
            Self::Operator {
                robot,
                wait,
                prompt,
            } => {
                let open = robot.limits().width_range_m()[1];
                robot.sync.new_sequence();
                eprintln!(
                    "operator: take the tool out of the hand (the gripper opens to {:.1} mm{})",
                    open * 1e3,
                    if *prompt {
                        String::new()
                    } else {
                        format!("; {:.0} s", wait.as_secs_f64())
                    }
                );
                robot.set_width(open)?;
                operator_wait(&robot.sync, *prompt, *wait)
            }
        }
    }

    fn feed(
        &mut self,
        tool: &ToolModel,
        width_m: f64,
        in_hand: [f64; 3],
    ) -> membrane_tasks::Result<()> {
        match self {
            Self::Bridge { .. } => self.request(FeederOp::Feed {
                tool: tool.name.clone(),
                width_m,
                in_hand,
            }),
            Self::Operator {
                robot,
                wait,
                prompt,
            } => {
                robot.sync.new_sequence();
                eprintln!(
                    "operator: hold {} in the hand at y {:.1} mm, z {:.1} mm, theta {:.1} deg; the gripper closes to {:.1} mm {}",
                    tool.name,
                    in_hand[0] * 1e3,
                    in_hand[1] * 1e3,
                    in_hand[2].to_degrees(),
                    width_m * 1e3,
                    if *prompt {
                        "when you press Enter".to_owned()
                    } else {
                        format!("in {:.0} s", wait.as_secs_f64())
                    }
                );
                operator_wait(&robot.sync, *prompt, *wait)?;
                robot.set_width(width_m)?;
                Ok(())
            }
        }
    }

    fn move_to(&mut self, x_world_grasp: &Pose3) -> membrane_tasks::Result<()> {
        match self {
            Self::Bridge { .. } => self.request(FeederOp::MoveTo {
                x_world_grasp: pose_to_array(x_world_grasp),
            }),
            Self::Operator { robot, .. } => {
                robot.sync.new_sequence();
                Ok(robot.move_to(*x_world_grasp)?)
            }
        }
    }
}

/// A sim bridge's ground truth as an episode reads it.
pub struct BridgeTruth {
    listener: Arc<TruthListener>,
}

impl BridgeTruth {
    /// The latest message.
    pub fn latest(&self) -> Option<GroundTruthMsg> {
        self.listener.latest()
    }
}

/// The bridge's truth as a data collection's labels (the simulated backend's
/// [`membrane_control::sim_rig::SimLabeller`] over the wire): `None` from a bridge that sends
/// no contact labels.
impl Labeller for BridgeTruth {
    fn label(&mut self) -> Option<Label> {
        let w = self.listener.latest()?.world;
        let c = w.contact?;
        Some(Label {
            in_hand: w.in_hand,
            grip_n: c.grip_n,
            patch_area_m2: c.patch_area_m2,
            env_force_world_n: w.env_force_world_n,
            env_contact: c.env_contact,
            slip_translation: c.slip_translation,
            slip_rotation: c.slip_rotation,
            env_sliding: c.env_sliding,
            dropped: w.dropped,
            converged: c.converged,
            // The bridge's truth message carries no mechanics state.
            hidden: None,
        })
    }
}

impl EpisodeTruth for BridgeTruth {
    fn in_hand(&self) -> Option<InHandPose> {
        self.listener
            .latest()
            .and_then(|t| t.world.in_hand)
            .map(|[y, z, theta]| InHandPose::new(y, z, theta))
    }

    fn last_action_failed(&self) -> bool {
        self.listener
            .latest()
            .is_some_and(|t| t.world.last_action_failed)
    }

    fn ink(&self) -> membrane_control::Result<Option<BoardMask>> {
        let Some(ink) = self.listener.ink() else {
            return Ok(None);
        };
        let data = membrane_control::Context::context(ink.to_mask(), "the bridge's ink")?;
        Ok(Some(BoardMask::from_parts(
            ink.width_px as usize,
            ink.height_px as usize,
            ink.resolution_m,
            data,
        )?))
    }
}

/// The rig of an episode over ROS 2.
pub type Ros2EpisodeRig =
    SensorRig<TapCamera<SyncCamera>, TapWrench<SyncWrench>, SyncRobot, Ros2Feeder>;

/// A connected rig: the rig, the bridge's truth (if the other side is a sim bridge) and the
/// backend (for its health report).
pub struct Ros2Rig {
    /// The sensors, the robot and the feeder.
    pub rig: Ros2EpisodeRig,
    /// What the wrappers share (Ctrl-C, the sequence's holds).
    pub sync: Arc<RigSync>,
    /// The ground truth, against a sim bridge.
    pub truth: Option<BridgeTruth>,
    /// The backend.
    pub backend: Arc<Ros2Backend>,
}

/// Subscribes the backend on `node`, waits for every input, listens for a sim bridge's
/// ground truth, and builds the rig of `task` (sensors wrapped in [`TapCamera`] /
/// [`TapWrench`] on `tap`).
pub fn connect_rig(
    node: Arc<Node>,
    config: Ros2Config,
    task: TaskName,
    tap: Arc<Mutex<Tap>>,
    options: &RigOptions,
) -> crate::Result<Ros2Rig> {
    let backend = Arc::new(Ros2Backend::new(Arc::clone(&node), config)?);
    backend
        .wait_ready(options.ready_timeout)
        .context("waiting for the robot's streams")?;
    let listener = Arc::new(TruthListener::new(&node)?);
    let first = listener.wait(options.truth_wait, |_| true);
    let truth = first.as_ref().map(|_| Arc::clone(&listener));
    let sync = Arc::new(RigSync {
        backend: Arc::clone(&backend),
        truth: truth.clone(),
        base_bridge: first.as_ref().map_or(0, |t| t.commands),
        base_ours: backend.health().commands,
        min_stamp_ns: AtomicU64::new(0),
        pose_after: Mutex::new(None),
        width_after: Mutex::new(None),
        ack_timeout: options.ack_timeout,
        collect: options.collect,
        max_force_n: options.max_force_n,
        holds_base: AtomicU64::new(backend.health().holds),
        stop: options.stop.clone(),
    });
    let robot = |sync: &Arc<RigSync>| SyncRobot {
        inner: backend.robot(),
        sync: Arc::clone(sync),
    };
    let feeder = match &truth {
        Some(t) => Ros2Feeder::Bridge {
            client: FeederClient::new(&node, t)?,
            truth: Arc::clone(t),
            sync: Arc::clone(&sync),
        },
        None => Ros2Feeder::Operator {
            robot: robot(&sync),
            wait: options.feed_wait,
            prompt: options.prompt,
        },
    };
    // A sim bridge serves each state's frames and samples in sequence, the simulated
    // backend's reads: take all of them in order. A live robot: the latest.
    let in_order = truth.is_some();
    let camera = |side: Side| -> crate::Result<TapCamera<SyncCamera>> {
        let mut inner = backend
            .camera(side)
            .with_context(|| format!("the {} camera", side.name()))?;
        inner.set_in_order(in_order);
        Ok(TapCamera::new(
            SyncCamera {
                inner,
                sync: Arc::clone(&sync),
            },
            side,
            Arc::clone(&tap),
        ))
    };
    let cameras = [camera(Side::Left)?, camera(Side::Right)?];
    let mut wrench_inner = backend.wrench_sensor();
    wrench_inner.set_in_order(in_order);
    let wrench = TapWrench::new(
        SyncWrench {
            inner: wrench_inner,
            sync: Arc::clone(&sync),
            biased: false,
        },
        Arc::clone(&tap),
    );
    let rig = SensorRig::new(cameras, wrench, robot(&sync), feeder, task.action_bounds()?);
    Ok(Ros2Rig {
        rig,
        sync,
        truth: truth.map(|listener| BridgeTruth { listener }),
        backend,
    })
}
