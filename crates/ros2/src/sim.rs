//! The simulator's side channel of `membrane ros2 sim-bridge`: its ground truth and its tool
//! feeder, on two topics of our own next to the robot's, so that `membrane run --backend ros2`
//! against the bridge plays the same episode as `--backend sim` and scores it the same way.
//!
//! A real robot has neither: the operator feeds the tool, and the score comes from what the
//! sensors measure. Against the bridge:
//!
//! - [`GROUND_TRUTH_TOPIC`] (`/membrane/sim/ground_truth`, `std_msgs/msg/String` holding one
//!   JSON object, [`GroundTruthMsg`]): the true in-hand tool pose, the measured and commanded
//!   grasp poses, the environment force, whether the last action failed, the board's ink
//!   (run-length encoded, [`InkRle`]), and two acknowledgements: how many robot commands and
//!   which feeder request the bridge has executed. It is published after every command and
//!   feeder request, before the robot state that follows them, and every
//!   [`TRUTH_PERIOD`] (the ink every [`INK_PERIOD`]).
//! - [`FEEDER_TOPIC`] (`/membrane/sim/feeder`, `std_msgs/msg/String`, [`FeederRequest`]):
//!   `release`, `feed` (a tool at an in-hand pose and a width) and `move_to` (the hand through
//!   free space), what the simulator's feeder does in `--backend sim`.
//!
//! JSON in a `std_msgs/msg/String` keeps both readable with `ros2 topic echo` and needs no
//! message package on the ROS side.

use crate::error::{Error, Result};
use crate::liveliness::Qos;
use crate::node::{Node, Publisher, Received, Subscription};
use crate::pose::pose_from_array;
use crate::type_hash::STRING;
use membrane_sensors::record::cdr::{CdrReader, CdrResult, CdrWriter, Endian};
use membrane_sensors::record::ros2::Message;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// The simulator's ground truth.
pub const GROUND_TRUTH_TOPIC: &str = "/membrane/sim/ground_truth";

/// Requests to the simulator's feeder.
pub const FEEDER_TOPIC: &str = "/membrane/sim/feeder";

/// How often the bridge publishes its ground truth besides after each command.
pub const TRUTH_PERIOD: Duration = Duration::from_millis(20);

/// How often the periodic ground truth carries the ink.
pub const INK_PERIOD: Duration = Duration::from_millis(500);

/// Largest ink mask accepted from the wire, pixels (a 4 m x 4 m board at 1 px/mm).
pub const MAX_INK_PIXELS: u64 = 16_000_000;

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StringMsg {
    /// The text.
    pub data: String,
}

impl Message for StringMsg {
    const TYPE_NAME: &'static str = STRING;

    fn decode_cdr(bytes: &[u8]) -> CdrResult<Self> {
        let mut r = CdrReader::new(bytes)?;
        Ok(Self { data: r.string()? })
    }

    fn encode_cdr(&self, endian: Endian) -> Vec<u8> {
        let mut w = CdrWriter::new(endian, false);
        w.string(&self.data);
        w.finish()
    }
}

/// A binary ink mask, run-length encoded: row-major pixels, `runs` of `[first, length]` inked
/// pixels in increasing order (the layout of `membrane_sim::InkMask`: rows along the board's
/// y axis, pixel (0, 0) at its (-x, -y) corner).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InkRle {
    /// Columns.
    pub width_px: u64,
    /// Rows.
    pub height_px: u64,
    /// Pixel size, metres.
    pub resolution_m: f64,
    /// Inked runs `[first pixel, length]`.
    pub runs: Vec<[u64; 2]>,
}

impl InkRle {
    /// Encodes a row-major mask of `width_px` x `height_px` pixels.
    pub fn from_mask(width_px: usize, height_px: usize, resolution_m: f64, data: &[bool]) -> Self {
        let mut runs = Vec::new();
        let mut start: Option<usize> = None;
        for (i, inked) in data.iter().enumerate() {
            match (start, *inked) {
                (None, true) => start = Some(i),
                (Some(s), false) => {
                    runs.push([s as u64, (i - s) as u64]);
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            runs.push([s as u64, (data.len() - s) as u64]);
        }
        Self {
            width_px: width_px as u64,
            height_px: height_px as u64,
            resolution_m,
            runs,
        }
    }

    /// Inked pixels.
    pub fn count(&self) -> u64 {
        self.runs.iter().map(|r| r[1]).sum()
    }

    /// The mask, row-major; an error naming what is wrong when the size is zero or too large,
    /// the resolution not positive, or a run out of order or outside the mask.
    pub fn to_mask(&self) -> Result<Vec<bool>> {
        let bad = |reason: String| Error::Sample {
            topic: GROUND_TRUTH_TOPIC.to_owned(),
            reason: format!("ink: {reason}"),
        };
        let n = self
            .width_px
            .checked_mul(self.height_px)
            .filter(|n| *n > 0 && *n <= MAX_INK_PIXELS)
            .ok_or_else(|| {
                bad(format!(
                    "size {}x{} is empty or above {MAX_INK_PIXELS} pixels",
                    self.width_px, self.height_px
                ))
            })?;
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return Err(bad(format!("resolution {} m", self.resolution_m)));
        }
        let mut mask = vec![false; n as usize];
        let mut end = 0u64;
        for &[first, len] in &self.runs {
            let stop = first
                .checked_add(len)
                .filter(|s| first >= end && len > 0 && *s <= n)
                .ok_or_else(|| bad(format!("run [{first}, {len}] out of order or outside")))?;
            mask[first as usize..stop as usize].fill(true);
            end = stop;
        }
        Ok(mask)
    }
}

/// What the simulated world reports (the world's part of [`GroundTruthMsg`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldTruth {
    /// True in-hand tool pose `[y_m, z_m, theta_rad]` in the grasp frame, `None` with the
    /// hand empty.
    pub in_hand: Option<[f64; 3]>,
    /// The true grasp pose, world frame, `[x, y, z, qx, qy, qz, qw]`.
    pub x_world_grasp: [f64; 7],
    /// The commanded grasp pose, world frame.
    pub x_world_grasp_command: [f64; 7],
    /// Force of the environment on the tool, world frame, N.
    pub env_force_world_n: [f64; 3],
    /// The last action could not be brought to equilibrium (rejected; the hand stayed).
    pub last_action_failed: bool,
    /// The tool has dropped.
    pub dropped: bool,
    /// The board's ink, when this message carries it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ink: Option<InkRle>,
    /// The contact labels a data collection records beside its samples, when the bridge
    /// sends them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<ContactTruth>,
}

/// The simulator's contact labels of the current state (what `cargo xtask collect` records
/// as ground truth besides the in-hand pose, the environment force and the drop).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactTruth {
    /// Grip force per bubble (left, right), N.
    pub grip_n: [f64; 2],
    /// Contact patch area per bubble, m^2.
    pub patch_area_m2: [f64; 2],
    /// The tool touches the environment.
    pub env_contact: bool,
    /// Translational slip of the grasp in the last step.
    pub slip_translation: bool,
    /// Torsional slip of the grasp in the last step.
    pub slip_rotation: bool,
    /// The environment contact slid.
    pub env_sliding: bool,
    /// The simulator's last equilibrium solve converged.
    pub converged: bool,
}

/// One message of [`GROUND_TRUTH_TOPIC`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthMsg {
    /// When the bridge published it, ns since the Unix epoch (the bridge's clock, the one
    /// that stamps its depth frames and wrenches).
    pub stamp_ns: u64,
    /// When the bridge finished executing its last command or feeder request (its clock; 0:
    /// none yet): the frames and samples of the state that followed are stamped at or after
    /// it, the ones of the state before it earlier.
    #[serde(default)]
    pub event_ns: u64,
    /// Robot commands (target poses) the bridge has executed since it started.
    pub commands: u64,
    /// Id of the last feeder request executed (0: none).
    pub feeder_done: u64,
    /// Why that request failed, if it did.
    pub feeder_error: Option<String>,
    /// What world the bridge serves (its task, tool and seed; [`SimControl::label`]).
    #[serde(default)]
    pub label: Option<String>,
    /// The world.
    #[serde(flatten)]
    pub world: WorldTruth,
}

impl GroundTruthMsg {
    /// Where the state after the acknowledged event begins on the bridge's clock: the event's
    /// time, or the message's own stamp from a bridge that does not send it.
    pub fn acknowledged_ns(&self) -> u64 {
        if self.event_ns > 0 {
            self.event_ns
        } else {
            self.stamp_ns
        }
    }

    /// Parses and validates a message (finite values, a valid ink mask).
    pub fn from_json(text: &str) -> Result<Self> {
        let bad = |reason: String| Error::Sample {
            topic: GROUND_TRUTH_TOPIC.to_owned(),
            reason,
        };
        let m: Self = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        let w = &m.world;
        let finite = w
            .x_world_grasp
            .iter()
            .chain(&w.x_world_grasp_command)
            .chain(&w.env_force_world_n)
            .chain(w.in_hand.iter().flatten())
            .chain(
                w.contact
                    .iter()
                    .flat_map(|c| c.grip_n.iter().chain(&c.patch_area_m2)),
            )
            .all(|v| v.is_finite());
        if !finite {
            return Err(bad("non-finite value".to_owned()));
        }
        if let Some(ink) = &w.ink {
            ink.to_mask()?;
        }
        Ok(m)
    }
}

/// One request to the simulator's feeder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum FeederOp {
    /// Take the tool out of the hand.
    Release,
    /// Feed the tool `tool` (a name the bridge knows) at in-hand pose `[y_m, z_m, theta_rad]`
    /// and close the gripper to `width_m`.
    Feed {
        /// Tool name.
        tool: String,
        /// Grasp width, metres.
        width_m: f64,
        /// In-hand pose `[y_m, z_m, theta_rad]`.
        in_hand: [f64; 3],
    },
    /// Move the hand through free space to a grasp pose (world frame).
    MoveTo {
        /// `[x, y, z, qx, qy, qz, qw]`.
        x_world_grasp: [f64; 7],
    },
    /// Replace the world with a fresh one seeded with `seed`, the hand empty, as the simulated
    /// backend builds one for each block of a data collection (`cargo xtask collect --backend
    /// ros2` against the bridge; a real robot has no such thing).
    NewWorld {
        /// The world's seed (the block's seed).
        seed: u64,
    },
}

/// A feeder request with its id (ids increase; the bridge executes each id once).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeederRequest {
    /// Request id.
    pub id: u64,
    /// What to do.
    #[serde(flatten)]
    pub op: FeederOp,
}

impl FeederRequest {
    /// Parses and validates a request (a positive id, a finite width and pose).
    pub fn from_json(text: &str) -> Result<Self> {
        let bad = |reason: String| Error::Sample {
            topic: FEEDER_TOPIC.to_owned(),
            reason,
        };
        let r: Self = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        let finite = match &r.op {
            FeederOp::Release => true,
            FeederOp::Feed {
                width_m, in_hand, ..
            } => width_m.is_finite() && in_hand.iter().all(|v| v.is_finite()),
            FeederOp::MoveTo { x_world_grasp } => pose_from_array(x_world_grasp).is_some(),
            FeederOp::NewWorld { .. } => true,
        };
        if r.id == 0 || !finite {
            return Err(bad(format!(
                "request {} has a zero id or a non-finite value",
                r.id
            )));
        }
        Ok(r)
    }
}

/// The simulator behind a bridge: its ground truth and its feeder.
pub trait SimControl: Send {
    /// The world now (with the ink when `with_ink`); `None` when it cannot be read.
    fn world_truth(&mut self, with_ink: bool) -> Option<WorldTruth>;

    /// Executes a feeder request; the error says why it failed.
    fn feed(&mut self, op: &FeederOp) -> std::result::Result<(), String>;

    /// What world this is (for example its task, tool and seed), so that an episode can tell
    /// whether the bridge serves the world it expects.
    fn label(&self) -> Option<String> {
        None
    }
}

#[derive(Default)]
struct TruthState {
    latest: Option<GroundTruthMsg>,
    /// The latest message that carried the ink.
    ink: Option<InkRle>,
    received: u64,
    malformed: u64,
}

/// The latest ground truth of a bridge, as received.
pub struct TruthListener {
    state: Arc<(Mutex<TruthState>, Condvar)>,
    _subscription: Subscription,
}

impl std::fmt::Debug for TruthListener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TruthListener").finish()
    }
}

impl TruthListener {
    /// Subscribes to [`GROUND_TRUTH_TOPIC`] on `node`.
    pub fn new(node: &Node) -> Result<Self> {
        let state: Arc<(Mutex<TruthState>, Condvar)> = Arc::default();
        let s = Arc::clone(&state);
        let subscription =
            node.subscribe::<StringMsg, _>(GROUND_TRUTH_TOPIC, Qos::default(), move |r| {
                let (lock, cond) = &*s;
                let mut g = lock.lock().unwrap_or_else(|p| p.into_inner());
                match r {
                    Received::Message(m, _) => match GroundTruthMsg::from_json(&m.data) {
                        Ok(mut t) => {
                            if let Some(ink) = t.world.ink.take() {
                                g.ink = Some(ink);
                            }
                            g.latest = Some(t);
                            g.received += 1;
                        }
                        Err(_) => g.malformed += 1,
                    },
                    Received::Fault(_) => g.malformed += 1,
                }
                drop(g);
                cond.notify_all();
            })?;
        Ok(Self {
            state,
            _subscription: subscription,
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, TruthState> {
        self.state.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The latest message (its ink moved to [`TruthListener::ink`]).
    pub fn latest(&self) -> Option<GroundTruthMsg> {
        self.lock().latest.clone()
    }

    /// The latest ink received.
    pub fn ink(&self) -> Option<InkRle> {
        self.lock().ink.clone()
    }

    /// Messages received and messages refused.
    pub fn counts(&self) -> (u64, u64) {
        let g = self.lock();
        (g.received, g.malformed)
    }

    /// Waits up to `timeout` for a message that satisfies `pred`.
    pub fn wait(
        &self,
        timeout: Duration,
        pred: impl Fn(&GroundTruthMsg) -> bool,
    ) -> Option<GroundTruthMsg> {
        let end = Instant::now() + timeout;
        let (_, cond) = &*self.state;
        let mut g = self.lock();
        loop {
            if let Some(t) = g.latest.as_ref().filter(|t| pred(t)) {
                return Some(t.clone());
            }
            let now = Instant::now();
            if now >= end {
                return None;
            }
            g = cond
                .wait_timeout(g, end - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

/// How often an unanswered feeder request is sent again (the bridge executes each id once).
pub const FEEDER_RESEND: Duration = Duration::from_millis(500);

/// Sends feeder requests to a bridge and waits for their acknowledgement.
pub struct FeederClient {
    publisher: Publisher<StringMsg>,
    next_id: AtomicU64,
}

impl std::fmt::Debug for FeederClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeederClient").finish()
    }
}

impl FeederClient {
    /// A client on `node`, numbering its requests after the last one `truth` has seen done.
    pub fn new(node: &Node, truth: &TruthListener) -> Result<Self> {
        let done = truth.latest().map_or(0, |t| t.feeder_done);
        Ok(Self {
            publisher: node.publisher(FEEDER_TOPIC, Qos::default())?,
            next_id: AtomicU64::new(done + 1),
        })
    }

    /// Sends `op` and waits up to `timeout` until the bridge reports it done; returns that
    /// ground truth, or an error with the bridge's reason or the timeout.
    pub fn request(
        &self,
        op: FeederOp,
        truth: &TruthListener,
        timeout: Duration,
    ) -> Result<GroundTruthMsg> {
        self.request_unless(op, truth, timeout, &|| None)
    }

    /// [`FeederClient::request`], giving up early with the reason `give_up` returns (checked
    /// before each resend, every [`FEEDER_RESEND`]; for example the robot's streams down).
    pub fn request_unless(
        &self,
        op: FeederOp,
        truth: &TruthListener,
        timeout: Duration,
        give_up: &dyn Fn() -> Option<String>,
    ) -> Result<GroundTruthMsg> {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let name = match &op {
            FeederOp::Release => "release",
            FeederOp::Feed { .. } => "feed",
            FeederOp::MoveTo { .. } => "move_to",
            FeederOp::NewWorld { .. } => "new_world",
        };
        let text = serde_json::to_string(&FeederRequest { id, op }).map_err(|e| Error::Sample {
            topic: FEEDER_TOPIC.to_owned(),
            reason: e.to_string(),
        })?;
        let end = Instant::now() + timeout;
        loop {
            self.publisher.publish(&StringMsg { data: text.clone() })?;
            let wait = FEEDER_RESEND.min(end.saturating_duration_since(Instant::now()));
            if let Some(t) = truth.wait(wait, |t| t.feeder_done >= id) {
                return match &t.feeder_error {
                    Some(reason) if t.feeder_done == id => Err(Error::Sample {
                        topic: FEEDER_TOPIC.to_owned(),
                        reason: format!("the bridge's feeder refused {name}: {reason}"),
                    }),
                    _ => Ok(t),
                };
            }
            if let Some(reason) = give_up() {
                return Err(Error::Sample {
                    topic: FEEDER_TOPIC.to_owned(),
                    reason: format!("{name} abandoned: {reason}"),
                });
            }
            if Instant::now() >= end {
                return Err(Error::Sample {
                    topic: GROUND_TRUTH_TOPIC.to_owned(),
                    reason: format!(
                        "feeder request {id} ({name}) not acknowledged within {} ms",
                        timeout.as_millis()
                    ),
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ink_round_trips_and_bad_runs_are_errors() {
        let mut data = vec![false; 12];
        for i in [0, 1, 5, 6, 7, 11] {
            data[i] = true;
        }
        let rle = InkRle::from_mask(4, 3, 0.001, &data);
        assert_eq!(rle.runs, vec![[0, 2], [5, 3], [11, 1]]);
        assert_eq!(rle.count(), 6);
        assert_eq!(rle.to_mask().unwrap(), data);
        for runs in [
            vec![[11, 2]],
            vec![[5, 1], [4, 1]],
            vec![[u64::MAX, 2]],
            vec![[0, 0]],
        ] {
            let bad = InkRle {
                runs,
                ..rle.clone()
            };
            assert!(bad.to_mask().is_err(), "{:?}", bad.runs);
        }
        let huge = InkRle {
            width_px: u64::MAX,
            height_px: 2,
            ..rle.clone()
        };
        assert!(huge.to_mask().is_err());
    }

    #[test]
    fn messages_round_trip_through_json_and_cdr() {
        let m = GroundTruthMsg {
            stamp_ns: 5,
            event_ns: 4,
            commands: 3,
            feeder_done: 2,
            feeder_error: None,
            label: Some("drawing".into()),
            world: WorldTruth {
                in_hand: Some([0.001, -0.002, 0.3]),
                x_world_grasp: [0.0, 0.1, 0.2, 0.0, 0.0, 0.0, 1.0],
                x_world_grasp_command: [0.0, 0.1, 0.2, 1.0, 0.0, 0.0, 0.0],
                env_force_world_n: [0.0, 0.0, 1.5],
                last_action_failed: false,
                dropped: false,
                ink: Some(InkRle::from_mask(2, 2, 0.001, &[true, false, false, true])),
                contact: Some(ContactTruth {
                    grip_n: [1.5, 1.25],
                    patch_area_m2: [1e-4, 2e-4],
                    env_contact: true,
                    slip_translation: false,
                    slip_rotation: true,
                    env_sliding: false,
                    converged: true,
                }),
            },
        };
        let text = serde_json::to_string(&m).unwrap();
        assert_eq!(GroundTruthMsg::from_json(&text).unwrap(), m);
        let s = StringMsg { data: text };
        for endian in [Endian::Little, Endian::Big] {
            assert_eq!(StringMsg::decode_cdr(&s.encode_cdr(endian)).unwrap(), s);
        }
        assert!(GroundTruthMsg::from_json("{}").is_err());
        assert!(GroundTruthMsg::from_json(&s.data.replace("1.5", "1e999")).is_err());
        let req = FeederRequest {
            id: 4,
            op: FeederOp::Feed {
                tool: "bullet_marker".into(),
                width_m: 0.02,
                in_hand: [0.0, 0.0, 0.1],
            },
        };
        let text = serde_json::to_string(&req).unwrap();
        assert!(text.contains("\"op\":\"feed\""), "{text}");
        assert_eq!(serde_json::from_str::<FeederRequest>(&text).unwrap(), req);
    }
}
