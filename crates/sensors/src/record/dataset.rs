//! Datasets of transitions `(s_t, z, a_t, s_t+1)` for learning membrane dynamics: the channels,
//! the message layouts, a writer and a streaming reader that yields `f32` training arrays.
//!
//! One MCAP file per collect run (or shard). Work is cut into *blocks* (a fixed number of
//! samples of one tool); each block is written as
//!
//! 1. one [`BlockMsg`] on [`BLOCK`] (task, tool, split, the tool's model points),
//! 2. per sample, one [`TransitionMsg`] on [`TRANSITION`] (what models may read) then one
//!    [`GroundTruthMsg`] on [`GROUND_TRUTH`] (simulator labels, never read by models),
//! 3. one [`BlockEndMsg`] on [`BLOCK_END`] (episodes, discarded sequences and why).
//!
//! A sample is complete once its ground-truth message is in the file; in a block without ground
//! truth ([`BlockMsg::ground_truth`] false, a live robot's) once its transition is. Every message is JSON
//! with a JSON schema (Foxglove's Raw Message and Plot panels read them; Python's `mcap` reads
//! them with `json`). Log times are synthetic and deterministic, so equal work gives equal
//! files: [`log_time_ns`]`(index, slot)`. The layout is documented in `docs/formats.md`.

use super::read::{McapReader, RecordedMessage};
use super::schema::{JsonSchema, Time};
use super::write::{Recorder, RecorderOptions};
use crate::error::{Error, Result};
use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, Write};
use std::path::Path;

/// Block headers (`membrane.DatasetBlock`).
pub const BLOCK: &str = "/dataset/block";
/// Transitions (`membrane.Transition`).
pub const TRANSITION: &str = "/dataset/transition";
/// Ground truth of each transition (`membrane.TransitionGroundTruth`), simulated runs only.
pub const GROUND_TRUTH: &str = "/ground_truth/transition";
/// Block trailers (`membrane.DatasetBlockEnd`).
pub const BLOCK_END: &str = "/dataset/block_end";

/// Pooled map width (columns).
pub const POOLED_WIDTH: usize = 25;
/// Pooled map height (rows).
pub const POOLED_HEIGHT: usize = 20;
/// Values of one side's pooled map.
pub const POOLED_LEN: usize = POOLED_WIDTH * POOLED_HEIGHT;

/// `membrane.DatasetBlock`.
pub const BLOCK_SCHEMA: JsonSchema = JsonSchema {
    name: "membrane.DatasetBlock",
    text: r##"{"title": "membrane.DatasetBlock", "description": "Start of a block of transitions of one tool", "type": "object", "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}, "task": {"type": "string"}, "tool": {"type": "string"}, "tool_kind": {"type": "string"}, "split": {"type": "string"}, "block": {"type": "integer"}, "first_index": {"type": "integer"}, "samples": {"type": "integer"}, "seed": {"type": "integer"}, "point_count": {"type": "integer"}, "points_tool": {"type": "string", "contentEncoding": "base64", "description": "little-endian float32 x, y, z per point, tool frame, metres"}, "ground_truth": {"type": "boolean", "description": "false: the block's samples have no ground truth (a live robot); absent: they have"}}}"##,
};

/// `membrane.Transition`.
pub const TRANSITION_SCHEMA: JsonSchema = JsonSchema {
    name: "membrane.Transition",
    text: r##"{"title": "membrane.Transition", "description": "One transition (s_t, z, a_t, s_t+1)", "type": "object", "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}, "index": {"type": "integer"}, "block": {"type": "integer"}, "tool": {"type": "string"}, "episode": {"type": "integer"}, "step": {"type": "integer"}, "policy": {"type": "string"}, "action": {"type": "object", "properties": {"grasp_width_m": {"type": "number"}, "dy_m": {"type": "number"}, "dz_m": {"type": "number"}, "dphi_rad": {"type": "number"}}}, "t": {"$ref": "#/$defs/state"}, "t1": {"$ref": "#/$defs/state"}}, "$defs": {"state": {"type": "object", "properties": {"stamp_ns": {"type": "integer"}, "pooled_width": {"type": "integer"}, "pooled_height": {"type": "integer"}, "pooled_left": {"type": "string", "contentEncoding": "base64"}, "pooled_right": {"type": "string", "contentEncoding": "base64"}, "wrench_ft": {"type": "array", "items": {"type": "number"}}, "x_world_grasp": {"type": "array", "items": {"type": "number"}}, "grasp_width_m": {"type": "number"}, "estimate": {"type": ["array", "null"], "items": {"type": "number"}}, "estimate_in_contact": {"type": "boolean"}, "estimate_fit_residual_m": {"type": ["number", "null"]}, "estimate_ambiguous": {"type": "boolean"}, "max_deformation_m": {"type": "number"}}}}}"##,
};

/// `membrane.TransitionGroundTruth`.
pub const GROUND_TRUTH_SCHEMA: JsonSchema = JsonSchema {
    name: "membrane.TransitionGroundTruth",
    text: r##"{"title": "membrane.TransitionGroundTruth", "description": "Simulator ground truth at s_t and s_t+1 (evaluation only)", "type": "object", "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}, "index": {"type": "integer"}, "t": {"$ref": "#/$defs/label"}, "t1": {"$ref": "#/$defs/label"}}, "$defs": {"label": {"type": ["object", "null"], "properties": {"in_hand": {"type": ["array", "null"], "items": {"type": "number"}}, "grip_n": {"type": "array", "items": {"type": "number"}}, "patch_area_m2": {"type": "array", "items": {"type": "number"}}, "env_force_world_n": {"type": "array", "items": {"type": "number"}}, "env_contact": {"type": "boolean"}, "slip_translation": {"type": "boolean"}, "slip_rotation": {"type": "boolean"}, "env_sliding": {"type": "boolean"}, "dropped": {"type": "boolean"}, "converged": {"type": "boolean"}, "hidden": {"type": ["object", "null"], "properties": {"anchor_tool_m": {"type": "array", "items": {"type": "number"}}, "anchor_theta_rad": {"type": "number"}, "grasp_stiffness": {"type": "array", "items": {"type": "number"}}, "env_elastic_m": {"type": "number"}, "membrane_force_g": {"type": "array", "items": {"type": "number"}}, "wrench_ft_true": {"type": "array", "items": {"type": "number"}}}}}}}}"##,
};

/// `membrane.DatasetBlockEnd`.
pub const BLOCK_END_SCHEMA: JsonSchema = JsonSchema {
    name: "membrane.DatasetBlockEnd",
    text: r##"{"title": "membrane.DatasetBlockEnd", "description": "End of a block: episodes, discarded sequences, episode ends", "type": "object", "properties": {"timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}, "tool": {"type": "string"}, "block": {"type": "integer"}, "samples": {"type": "integer"}, "episodes": {"type": "integer"}, "discarded": {"type": "object", "additionalProperties": {"type": "integer"}}, "ends": {"type": "object", "additionalProperties": {"type": "integer"}}}}"##,
};

/// The schema of a dataset topic.
pub fn schema_of(topic: &str) -> Option<&'static JsonSchema> {
    match topic {
        BLOCK => Some(&BLOCK_SCHEMA),
        TRANSITION => Some(&TRANSITION_SCHEMA),
        GROUND_TRUTH => Some(&GROUND_TRUTH_SCHEMA),
        BLOCK_END => Some(&BLOCK_END_SCHEMA),
        _ => None,
    }
}

/// Slots of [`log_time_ns`], in the order a block's messages are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// The block header (at the block's first sample index).
    Block = 0,
    /// A transition.
    Transition = 1,
    /// Its ground truth.
    GroundTruth = 2,
    /// The block trailer (at the block's last sample index).
    BlockEnd = 3,
}

/// The synthetic log time of a message: 1 ms per sample index, 1 us per slot.
pub fn log_time_ns(index: u64, slot: Slot) -> u64 {
    index * 1_000_000 + slot as u64 * 1_000
}

/// The header of a block.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockMsg {
    /// Log time.
    pub timestamp: Time,
    /// `drawing` or `pivoting`.
    pub task: String,
    /// Tool name.
    pub tool: String,
    /// `marker` or `pivot`.
    pub tool_kind: String,
    /// `train` or `test`.
    pub split: String,
    /// Block index within the tool.
    pub block: u64,
    /// Run-wide index of the block's first sample.
    pub first_index: u64,
    /// Samples in the block.
    pub samples: u64,
    /// The block's seed.
    pub seed: u64,
    /// Number of model points.
    pub point_count: u64,
    /// base64 of little-endian `f32` x, y, z per point (tool frame, metres).
    pub points_tool: String,
    /// Whether each sample of the block has its [`GroundTruthMsg`] on [`GROUND_TRUTH`]: false
    /// on a live robot (written only then; absent means true).
    #[serde(default = "truth_default", skip_serializing_if = "is_true")]
    pub ground_truth: bool,
}

fn truth_default() -> bool {
    true
}

fn is_true(v: &bool) -> bool {
    *v
}

/// An action.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionMsg {
    /// Absolute grasp width, m.
    pub grasp_width_m: f64,
    /// Grasp-frame y displacement, m.
    pub dy_m: f64,
    /// Grasp-frame z displacement, m.
    pub dz_m: f64,
    /// Rotation about grasp x, rad.
    pub dphi_rad: f64,
}

/// One state of a transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateMsg {
    /// Host stamp of the newest reading, ns.
    pub stamp_ns: u64,
    /// Pooled map width (25).
    pub pooled_width: u32,
    /// Pooled map height (20).
    pub pooled_height: u32,
    /// base64 of the left pooled map, little-endian `f32` metres, row-major, `NaN` invalid.
    pub pooled_left: String,
    /// The right pooled map, as the left.
    pub pooled_right: String,
    /// Wrist wrench, F/T frame, `[fx, fy, fz, tx, ty, tz]` (N, N m).
    pub wrench_ft: [f64; 6],
    /// Grasp pose in the world, position then axis-angle (m, rad).
    pub x_world_grasp: [f64; 6],
    /// Gripper width, m.
    pub grasp_width_m: f64,
    /// Observation model estimate `(y, z, theta)` in the grasp frame, `null` when it failed.
    pub estimate: Option<[f64; 3]>,
    /// The observation model detected environment contact.
    pub estimate_in_contact: bool,
    /// How well the estimate agrees with the state (`membrane_observation::Estimate::
    /// fit_residual_m`), m; `null` without an estimate (and in files written before it).
    #[serde(default)]
    pub estimate_fit_residual_m: Option<f64>,
    /// A differing hypothesis fitted the state almost as well: the estimate is a choice
    /// between them (`false` in files written before it).
    #[serde(default)]
    pub estimate_ambiguous: bool,
    /// Largest full-resolution deformation over both membranes, m.
    pub max_deformation_m: f64,
}

/// A transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionMsg {
    /// Log time.
    pub timestamp: Time,
    /// Run-wide sample index.
    pub index: u64,
    /// Block index within the tool.
    pub block: u64,
    /// Tool name.
    pub tool: String,
    /// Episode (sequence) within the block.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// The policy that chose the action.
    pub policy: String,
    /// The executed action.
    pub action: ActionMsg,
    /// `s_t`.
    pub t: StateMsg,
    /// `s_t+1`.
    pub t1: StateMsg,
}

/// Ground truth of one state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LabelMsg {
    /// True in-hand pose `(y, z, theta)`, `null` when no tool is held.
    pub in_hand: Option<[f64; 3]>,
    /// Grip per bubble, N.
    pub grip_n: [f64; 2],
    /// Contact patch per bubble, m^2.
    pub patch_area_m2: [f64; 2],
    /// Environment force on the tool, world, N.
    pub env_force_world_n: [f64; 3],
    /// The tool touches the environment.
    pub env_contact: bool,
    /// Translational grasp slip.
    pub slip_translation: bool,
    /// Torsional grasp slip.
    pub slip_rotation: bool,
    /// The environment contact slid.
    pub env_sliding: bool,
    /// The tool has dropped.
    pub dropped: bool,
    /// The simulator's last solve converged.
    pub converged: bool,
    /// The mechanics' state beyond the pose; absent in files written before it was recorded
    /// and from a bridge that does not send it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hidden: Option<HiddenMsg>,
}

/// The simulator's in-hand state that the pose does not give, and the wrist's load without
/// bias or noise (`docs/formats.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HiddenMsg {
    /// The tool-frame point `(y, z)` the membranes stick to, m.
    pub anchor_tool_m: [f64; 2],
    /// The tool angle at which the grasp's torsional spring is relaxed, rad.
    pub anchor_theta_rad: f64,
    /// The grasp's (shear N/m, torsion N m/rad) stiffness.
    pub grasp_stiffness: [f64; 2],
    /// The environment contact's elastic tangential displacement, m.
    pub env_elastic_m: f64,
    /// The membranes' force `(y, z)` on the tool in the measured grasp frame, N, and their
    /// torque about the grasp axis, N m.
    pub membrane_force_g: [f64; 3],
    /// The load on the wrist in the F/T frame without bias or noise, N and N m.
    pub wrench_ft_true: [f64; 6],
}

/// Ground truth of a transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthMsg {
    /// Log time.
    pub timestamp: Time,
    /// Run-wide sample index.
    pub index: u64,
    /// At `s_t`.
    pub t: Option<LabelMsg>,
    /// At `s_t+1`.
    pub t1: Option<LabelMsg>,
}

/// The trailer of a block.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockEndMsg {
    /// Log time.
    pub timestamp: Time,
    /// Tool name.
    pub tool: String,
    /// Block index within the tool.
    pub block: u64,
    /// Samples written.
    pub samples: u64,
    /// Episodes (sequences) started.
    pub episodes: u64,
    /// Discarded episodes by reason.
    pub discarded: BTreeMap<String, u64>,
    /// How kept episodes ended, by reason.
    pub ends: BTreeMap<String, u64>,
}

/// Encodes `f32` values as base64 of their little-endian bytes.
pub fn encode_f32(values: &[f32]) -> String {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    BASE64.encode(&bytes)
}

/// Decodes base64 little-endian `f32` values into `out` (appending); `false` when malformed.
pub fn decode_f32_into(text: &str, out: &mut Vec<f32>) -> bool {
    let Ok(bytes) = BASE64.decode(text) else {
        return false;
    };
    if bytes.len() % 4 != 0 {
        return false;
    }
    out.extend(
        bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
    );
    true
}

/// Writes a dataset through a [`Recorder`].
pub struct DatasetWriter<W: Write + Seek = BufWriter<File>> {
    recorder: Recorder<W>,
}

impl DatasetWriter<BufWriter<File>> {
    /// Creates (or truncates) a file.
    pub fn create(path: impl AsRef<Path>, options: RecorderOptions) -> Result<Self> {
        Ok(Self {
            recorder: Recorder::create(path, options)?,
        })
    }
}

impl<W: Write + Seek> DatasetWriter<W> {
    /// A writer over a recorder.
    pub fn new(recorder: Recorder<W>) -> Self {
        Self { recorder }
    }

    fn json<T: Serialize>(&mut self, topic: &str, log_time: u64, value: &T) -> Result<()> {
        let data = serde_json::to_vec(value).map_err(|e| Error::InvalidParameter {
            field: format!("message on {topic}"),
            reason: format!("does not serialise to JSON: {e}"),
        })?;
        let schema = schema_of(topic).ok_or_else(|| Error::InvalidParameter {
            field: format!("topic {topic}"),
            reason: "not a dataset topic".into(),
        })?;
        self.recorder
            .message(topic, schema, 0, log_time, log_time, &data)
    }

    /// Writes a block header (its `timestamp` is set from `first_index`).
    pub fn block(&mut self, msg: &BlockMsg) -> Result<()> {
        let t = log_time_ns(msg.first_index, Slot::Block);
        let msg = BlockMsg {
            timestamp: Time::from_ns(t),
            ..msg.clone()
        };
        self.json(BLOCK, t, &msg)
    }

    /// Writes one sample: the transition, then its ground truth (timestamps from `index`).
    /// Non-finite wrenches, poses or actions are refused (JSON has no `NaN`).
    pub fn sample(&mut self, transition: &TransitionMsg, truth: &GroundTruthMsg) -> Result<()> {
        self.transition(transition)?;
        let g = log_time_ns(transition.index, Slot::GroundTruth);
        let gt = GroundTruthMsg {
            timestamp: Time::from_ns(g),
            index: transition.index,
            ..truth.clone()
        };
        self.json(GROUND_TRUTH, g, &gt)
    }

    /// Writes the transition of a sample without ground truth (a block with
    /// [`BlockMsg::ground_truth`] false; the sample is complete once it is written).
    pub fn transition(&mut self, transition: &TransitionMsg) -> Result<()> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let a = &transition.action;
        let ok = finite(&[a.grasp_width_m, a.dy_m, a.dz_m, a.dphi_rad])
            && [&transition.t, &transition.t1].iter().all(|s| {
                finite(&s.wrench_ft)
                    && finite(&s.x_world_grasp)
                    && s.grasp_width_m.is_finite()
                    && s.max_deformation_m.is_finite()
                    && s.estimate.is_none_or(|e| finite(&e))
            });
        if !ok {
            return Err(Error::InvalidParameter {
                field: format!("transition {}", transition.index),
                reason: "non-finite action, wrench, pose, width or estimate".into(),
            });
        }
        let t = log_time_ns(transition.index, Slot::Transition);
        let tr = TransitionMsg {
            timestamp: Time::from_ns(t),
            ..transition.clone()
        };
        self.json(TRANSITION, t, &tr)
    }

    /// Writes a block trailer; `last_index` is the block's last sample index.
    pub fn block_end(&mut self, last_index: u64, msg: &BlockEndMsg) -> Result<()> {
        let t = log_time_ns(last_index, Slot::BlockEnd);
        let msg = BlockEndMsg {
            timestamp: Time::from_ns(t),
            ..msg.clone()
        };
        self.json(BLOCK_END, t, &msg)
    }

    /// Copies a message read from another dataset file unchanged.
    pub fn copy(&mut self, msg: &RecordedMessage) -> Result<()> {
        let topic = &msg.channel.topic;
        let schema = schema_of(topic).ok_or_else(|| Error::InvalidParameter {
            field: format!("topic {topic}"),
            reason: "not a dataset topic".into(),
        })?;
        self.recorder.message(
            topic,
            schema,
            msg.sequence,
            msg.log_time_ns,
            msg.publish_time_ns,
            &msg.data,
        )
    }

    /// Closes the current chunk and flushes it to the file.
    pub fn flush(&mut self) -> Result<()> {
        self.recorder.flush()
    }

    /// Writes the summary and footer.
    pub fn finish(self) -> Result<W> {
        self.recorder.finish()
    }
}

/// One transition as training arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Run-wide sample index.
    pub index: u64,
    /// Block index within the tool.
    pub block: u64,
    /// Episode within the block.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// Tool name.
    pub tool: String,
    /// Policy name.
    pub policy: String,
    /// Pooled maps at t, `[side][row 0..20][col 0..25]`, metres (`NaN` invalid).
    pub pooled_t: Vec<f32>,
    /// Pooled maps at t+1, same layout.
    pub pooled_t1: Vec<f32>,
    /// Wrench at t (F/T frame).
    pub wrench_t: [f32; 6],
    /// Wrench at t+1.
    pub wrench_t1: [f32; 6],
    /// Grasp pose at t, position + axis-angle, world.
    pub pose_t: [f32; 6],
    /// Grasp pose at t+1.
    pub pose_t1: [f32; 6],
    /// Action `(grasp width, dy, dz, dphi)`.
    pub action: [f32; 4],
    /// Gripper width at t and t+1, m.
    pub width: [f32; 2],
    /// The observation model's estimate `(y, z, theta)` at t (`NaN` when it failed).
    pub estimate_t: [f32; 3],
    /// The estimate at t+1.
    pub estimate_t1: [f32; 3],
}

/// A tool as recorded in a block header.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedTool {
    /// Name.
    pub name: String,
    /// `marker` or `pivot`.
    pub kind: String,
    /// `train` or `test`.
    pub split: String,
    /// Model points, `x, y, z` per point, tool frame, metres.
    pub points_tool: Vec<f32>,
}

/// Streams the transitions of a dataset file.
///
/// Each transition is decoded once, straight into `f32` arrays; only one message is held at a
/// time. Tools (with their model points) are collected from the block headers as they pass.
pub struct DatasetReader<R: Read> {
    inner: McapReader<R>,
    tools: HashMap<String, RecordedTool>,
    counts: HashMap<String, u64>,
    done: bool,
}

fn decode_err(topic: &str, index: u64, reason: impl Into<String>) -> Error {
    Error::Decode {
        channel: topic.to_owned(),
        index,
        reason: reason.into(),
    }
}

fn f32s<const N: usize>(v: &[f64; N]) -> [f32; N] {
    std::array::from_fn(|i| v[i] as f32)
}

impl DatasetReader<BufReader<File>> {
    /// Opens a file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Ok(Self::new(McapReader::open(path)?))
    }
}

/// One decoded state: wrench, grasp pose (position + axis-angle), width, pose estimate.
type StateArrays = ([f32; 6], [f32; 6], f32, [f32; 3]);

impl<R: Read> DatasetReader<R> {
    /// A reader over any MCAP reader.
    pub fn new(inner: McapReader<R>) -> Self {
        Self {
            inner,
            tools: HashMap::new(),
            counts: HashMap::new(),
            done: false,
        }
    }

    /// The tools seen so far (from block headers), by name.
    pub fn tools(&self) -> &HashMap<String, RecordedTool> {
        &self.tools
    }

    fn index_of(&mut self, topic: &str) -> u64 {
        let c = self.counts.entry(topic.to_owned()).or_default();
        *c += 1;
        *c - 1
    }

    fn state(topic: &str, index: u64, s: &StateMsg, pooled: &mut Vec<f32>) -> Result<StateArrays> {
        if s.pooled_width as usize != POOLED_WIDTH || s.pooled_height as usize != POOLED_HEIGHT {
            return Err(decode_err(
                topic,
                index,
                format!(
                    "pooled maps are {}x{}, expected {POOLED_WIDTH}x{POOLED_HEIGHT}",
                    s.pooled_width, s.pooled_height
                ),
            ));
        }
        pooled.clear();
        pooled.reserve(2 * POOLED_LEN);
        for text in [&s.pooled_left, &s.pooled_right] {
            let before = pooled.len();
            if !decode_f32_into(text, pooled) || pooled.len() - before != POOLED_LEN {
                return Err(decode_err(
                    topic,
                    index,
                    "a pooled map is not 500 base64 f32",
                ));
            }
        }
        let est = s.estimate.map_or([f32::NAN; 3], |e| f32s(&e));
        Ok((
            f32s(&s.wrench_ft),
            f32s(&s.x_world_grasp),
            s.grasp_width_m as f32,
            est,
        ))
    }

    fn handle(&mut self, msg: RecordedMessage) -> Result<Option<Transition>> {
        let topic = msg.channel.topic.clone();
        let index = self.index_of(&topic);
        match topic.as_str() {
            BLOCK => {
                let b: BlockMsg = serde_json::from_slice(&msg.data)
                    .map_err(|e| decode_err(&topic, index, e.to_string()))?;
                let mut points = Vec::new();
                if !decode_f32_into(&b.points_tool, &mut points)
                    || points.len() as u64 != 3 * b.point_count
                {
                    return Err(decode_err(
                        &topic,
                        index,
                        "points_tool does not match point_count",
                    ));
                }
                self.tools.insert(
                    b.tool.clone(),
                    RecordedTool {
                        name: b.tool,
                        kind: b.tool_kind,
                        split: b.split,
                        points_tool: points,
                    },
                );
                Ok(None)
            }
            TRANSITION => {
                let m: TransitionMsg = serde_json::from_slice(&msg.data)
                    .map_err(|e| decode_err(&topic, index, e.to_string()))?;
                let mut pooled_t = Vec::new();
                let mut pooled_t1 = Vec::new();
                let (wrench_t, pose_t, w0, estimate_t) =
                    Self::state(&topic, index, &m.t, &mut pooled_t)?;
                let (wrench_t1, pose_t1, w1, estimate_t1) =
                    Self::state(&topic, index, &m.t1, &mut pooled_t1)?;
                let a = m.action;
                Ok(Some(Transition {
                    index: m.index,
                    block: m.block,
                    episode: m.episode,
                    step: m.step,
                    tool: m.tool,
                    policy: m.policy,
                    pooled_t,
                    pooled_t1,
                    wrench_t,
                    wrench_t1,
                    pose_t,
                    pose_t1,
                    action: f32s(&[a.grasp_width_m, a.dy_m, a.dz_m, a.dphi_rad]),
                    width: [w0, w1],
                    estimate_t,
                    estimate_t1,
                }))
            }
            _ => Ok(None),
        }
    }

    /// Reads up to `max` transitions appending to `batch`'s contiguous arrays; returns how
    /// many were read (0 at the end of the file).
    pub fn read_into(&mut self, batch: &mut TransitionArrays, max: usize) -> Result<usize> {
        let mut n = 0;
        while n < max {
            match self.next() {
                None => break,
                Some(Err(e)) => return Err(e),
                Some(Ok(t)) => {
                    batch.push(&t);
                    n += 1;
                }
            }
        }
        Ok(n)
    }
}

impl<R: Read> Iterator for DatasetReader<R> {
    type Item = Result<Transition>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        loop {
            match self.inner.next()? {
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
                Ok(msg) => match self.handle(msg) {
                    Ok(Some(t)) => return Some(Ok(t)),
                    Ok(None) => continue,
                    Err(e) => {
                        self.done = true;
                        return Some(Err(e));
                    }
                },
            }
        }
    }
}

/// Transitions as contiguous `f32` arrays, row `i` of each array is transition `i`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TransitionArrays {
    /// `n x 1000` pooled maps at t (`[side][row][col]`).
    pub pooled_t: Vec<f32>,
    /// `n x 1000` pooled maps at t+1.
    pub pooled_t1: Vec<f32>,
    /// `n x 6` wrenches at t.
    pub wrench_t: Vec<f32>,
    /// `n x 6` wrenches at t+1.
    pub wrench_t1: Vec<f32>,
    /// `n x 6` grasp poses at t.
    pub pose_t: Vec<f32>,
    /// `n x 6` grasp poses at t+1.
    pub pose_t1: Vec<f32>,
    /// `n x 4` actions.
    pub action: Vec<f32>,
    /// `n x 3` estimates at t.
    pub estimate_t: Vec<f32>,
    /// `n x 3` estimates at t+1.
    pub estimate_t1: Vec<f32>,
    /// Tool name per transition.
    pub tool: Vec<String>,
    /// `(block, episode, step)` per transition.
    pub ids: Vec<(u64, u32, u32)>,
}

impl TransitionArrays {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.tool.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.tool.is_empty()
    }

    /// Appends one transition.
    pub fn push(&mut self, t: &Transition) {
        self.pooled_t.extend_from_slice(&t.pooled_t);
        self.pooled_t1.extend_from_slice(&t.pooled_t1);
        self.wrench_t.extend_from_slice(&t.wrench_t);
        self.wrench_t1.extend_from_slice(&t.wrench_t1);
        self.pose_t.extend_from_slice(&t.pose_t);
        self.pose_t1.extend_from_slice(&t.pose_t1);
        self.action.extend_from_slice(&t.action);
        self.estimate_t.extend_from_slice(&t.estimate_t);
        self.estimate_t1.extend_from_slice(&t.estimate_t1);
        self.tool.push(t.tool.clone());
        self.ids.push((t.block, t.episode, t.step));
    }
}
