//! Summaries of a recording: channels, schemas, counts, time range, depth and wrench statistics.
//!
//! This is the library half of `membrane inspect`; the JSON form of [`Inspection`] is that
//! command's `--json` output.

use super::decode::{self, ChannelKind};
use super::read::McapReader;
use crate::error::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// Statistics over the decoded frames of a depth channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DepthStats {
    /// Width of the last decoded frame, pixels.
    pub width: usize,
    /// Height of the last decoded frame, pixels.
    pub height: usize,
    /// Mean over frames of the fraction of valid pixels.
    pub valid_fraction_mean: f64,
    /// Smallest valid depth, metres.
    pub depth_min_m: f64,
    /// Largest valid depth, metres.
    pub depth_max_m: f64,
    /// Mean valid depth, metres.
    pub depth_mean_m: f64,
}

/// Statistics over the decoded samples of a wrench channel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WrenchStats {
    /// Mean force `[fx, fy, fz]`, N.
    pub force_mean_n: [f64; 3],
    /// Mean force magnitude, N.
    pub force_norm_mean_n: f64,
    /// Largest force magnitude, N.
    pub force_norm_max_n: f64,
    /// Mean torque magnitude, N m.
    pub torque_norm_mean_nm: f64,
    /// Largest torque magnitude, N m.
    pub torque_norm_max_nm: f64,
}

/// One channel of an [`Inspection`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelSummary {
    /// Topic.
    pub topic: String,
    /// Schema name (empty for schemaless channels).
    pub schema: String,
    /// Schema encoding (`jsonschema`, `ros2msg`, ...).
    pub schema_encoding: String,
    /// Message encoding (`json`, `cdr`, ...).
    pub encoding: String,
    /// Messages read.
    pub messages: u64,
    /// Messages that decoded: into typed values for depth, wrench, camera-info and transform
    /// channels, as JSON for other JSON channels, never for other encodings.
    pub decoded: u64,
    /// What the channel carries.
    pub kind: ChannelKind,
    /// The first decoding error, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub first_error: Option<String>,
    /// Depth statistics (depth channels with decoded frames).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthStats>,
    /// Wrench statistics (wrench channels with decoded samples).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wrench: Option<WrenchStats>,
}

/// What `membrane inspect` reports about a file.
#[derive(Debug, Serialize)]
pub struct Inspection {
    /// Channels in id order.
    pub channels: Vec<ChannelSummary>,
    /// Earliest log time, ns (`None` without messages).
    pub start_ns: Option<u64>,
    /// Latest log time, ns.
    pub end_ns: Option<u64>,
    /// The error that stopped reading (truncated or corrupt file); everything above covers the
    /// messages before it.
    #[serde(skip)]
    pub error: Option<Error>,
}

#[derive(Default)]
struct Acc {
    frames: u64,
    valid_fraction_sum: f64,
    depth_sum: f64,
    depth_count: u64,
    depth_min: f64,
    depth_max: f64,
    size: (usize, usize),
    force_sum: [f64; 3],
    force_norm_sum: f64,
    force_norm_max: f64,
    torque_norm_sum: f64,
    torque_norm_max: f64,
}

fn empty_summary(ch: &super::read::Channel) -> ChannelSummary {
    ChannelSummary {
        topic: ch.topic.clone(),
        schema: ch.schema_name().to_owned(),
        schema_encoding: ch
            .schema
            .as_ref()
            .map_or(String::new(), |s| s.encoding.clone()),
        encoding: ch.message_encoding.clone(),
        messages: 0,
        decoded: 0,
        kind: ChannelKind::of(ch),
        first_error: None,
        depth: None,
        wrench: None,
    }
}

/// Inspects a file; `Err` only when it cannot be opened.
pub fn inspect(path: impl AsRef<Path>) -> Result<Inspection> {
    Ok(inspect_reader(McapReader::open(path)?))
}

/// Inspects any recording (in-memory ones, for tests and fuzzing).
pub fn inspect_reader<R: Read>(mut reader: McapReader<R>) -> Inspection {
    let mut summaries: BTreeMap<u16, (ChannelSummary, Acc)> = BTreeMap::new();
    let mut range: Option<(u64, u64)> = None;
    let mut error = None;
    for item in reader.by_ref() {
        let msg = match item {
            Ok(msg) => msg,
            Err(e) => {
                error = Some(e);
                break;
            }
        };
        range = Some(match range {
            None => (msg.log_time_ns, msg.log_time_ns),
            Some((a, b)) => (a.min(msg.log_time_ns), b.max(msg.log_time_ns)),
        });
        let ch = &msg.channel;
        let (summary, acc) = summaries.entry(ch.id).or_insert_with(|| {
            (
                empty_summary(ch),
                Acc {
                    depth_min: f64::INFINITY,
                    depth_max: f64::NEG_INFINITY,
                    ..Acc::default()
                },
            )
        });
        let index = summary.messages;
        summary.messages += 1;
        let outcome: Result<()> = match summary.kind {
            ChannelKind::Depth => decode::depth_frame(&msg, index).map(|f| {
                acc.frames += 1;
                acc.size = (f.width, f.height);
                let n = f.depth_m.len().max(1) as f64;
                let mut valid = 0u64;
                for &d in f.depth_m.iter().filter(|d| d.is_finite()) {
                    let d = f64::from(d);
                    valid += 1;
                    acc.depth_sum += d;
                    acc.depth_min = acc.depth_min.min(d);
                    acc.depth_max = acc.depth_max.max(d);
                }
                acc.depth_count += valid;
                acc.valid_fraction_sum += valid as f64 / n;
            }),
            ChannelKind::Wrench => decode::wrench_sample(&msg, index).map(|s| {
                let f = s.wrench.force_n;
                let t = s.wrench.torque_nm;
                for (sum, v) in acc.force_sum.iter_mut().zip(f.iter()) {
                    *sum += v;
                }
                acc.force_norm_sum += f.norm();
                acc.force_norm_max = acc.force_norm_max.max(f.norm());
                acc.torque_norm_sum += t.norm();
                acc.torque_norm_max = acc.torque_norm_max.max(t.norm());
            }),
            ChannelKind::CameraInfo => decode::camera_info(&msg, index).map(|_| ()),
            ChannelKind::Transform => decode::transform(&msg, index).map(|_| ()),
            ChannelKind::Other if summary.encoding == "json" => {
                serde_json::from_slice::<serde_json::Value>(&msg.data)
                    .map(|_| ())
                    .map_err(|e| Error::Decode {
                        channel: summary.topic.clone(),
                        index,
                        reason: format!("bad JSON: {e}"),
                    })
            }
            ChannelKind::Other => continue,
        };
        match outcome {
            Ok(()) => summary.decoded += 1,
            Err(e) => {
                if summary.first_error.is_none() {
                    summary.first_error = Some(e.to_string());
                }
            }
        }
    }
    // Channels declared but without messages are listed too.
    for ch in reader.channels() {
        summaries
            .entry(ch.id)
            .or_insert_with(|| (empty_summary(ch), Acc::default()));
    }
    let channels = summaries
        .into_values()
        .map(|(mut s, acc)| {
            if s.kind == ChannelKind::Depth && acc.frames > 0 {
                let frames = acc.frames as f64;
                let count = acc.depth_count.max(1) as f64;
                s.depth = Some(DepthStats {
                    width: acc.size.0,
                    height: acc.size.1,
                    valid_fraction_mean: acc.valid_fraction_sum / frames,
                    depth_min_m: acc.depth_min,
                    depth_max_m: acc.depth_max,
                    depth_mean_m: acc.depth_sum / count,
                });
            }
            if s.kind == ChannelKind::Wrench && s.decoded > 0 {
                let n = s.decoded as f64;
                s.wrench = Some(WrenchStats {
                    force_mean_n: acc.force_sum.map(|v| v / n),
                    force_norm_mean_n: acc.force_norm_sum / n,
                    force_norm_max_n: acc.force_norm_max,
                    torque_norm_mean_nm: acc.torque_norm_sum / n,
                    torque_norm_max_nm: acc.torque_norm_max,
                });
            }
            s
        })
        .collect();
    Inspection {
        channels,
        start_ns: range.map(|r| r.0),
        end_ns: range.map(|r| r.1),
        error,
    }
}
