//! `cargo xtask merge OUT.mcap IN.mcap...`: joins collect shards into one file equal to an
//! unsharded run, and the dataset summary (`FILE.summary.json`) both commands write.

use crate::collect::RunInfo;
use anyhow::{Context, Result, bail};
use membrane_sensors::record::dataset::{
    self, BlockEndMsg, BlockMsg, DatasetWriter, GroundTruthMsg, TransitionMsg,
};
use membrane_sensors::record::{McapReader, RecordedMessage, RecorderOptions};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `FILE.summary.json` beside `FILE.mcap`.
pub fn summary_path(file: &Path) -> PathBuf {
    let mut name = file
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".summary.json");
    file.with_file_name(name)
}

/// The messages of one block, header to trailer.
struct Block {
    first_index: u64,
    key: (String, u64),
    messages: Vec<RecordedMessage>,
}

fn read_blocks(path: &Path) -> Result<Vec<Block>> {
    let mut blocks = Vec::new();
    let mut current: Option<Block> = None;
    for m in McapReader::open(path)? {
        let m = m.with_context(|| format!("reading shard {}", path.display()))?;
        match m.channel.topic.as_str() {
            dataset::BLOCK => {
                if current.is_some() {
                    bail!(
                        "{}: a block header inside an unfinished block",
                        path.display()
                    );
                }
                let b: BlockMsg = serde_json::from_slice(&m.data)
                    .with_context(|| format!("{}: block header", path.display()))?;
                current = Some(Block {
                    first_index: b.first_index,
                    key: (b.tool, b.block),
                    messages: vec![m],
                });
            }
            dataset::BLOCK_END => {
                let Some(mut b) = current.take() else {
                    bail!("{}: a block trailer without a header", path.display());
                };
                b.messages.push(m);
                blocks.push(b);
            }
            dataset::TRANSITION | dataset::GROUND_TRUTH => match &mut current {
                Some(b) => b.messages.push(m),
                None => bail!("{}: a sample outside a block", path.display()),
            },
            other => bail!("{}: unexpected topic {other} in a dataset", path.display()),
        }
    }
    if current.is_some() {
        bail!(
            "{}: ends inside a block (an interrupted shard: finish it with --resume first)",
            path.display()
        );
    }
    Ok(blocks)
}

/// Merges shard files into `out` in canonical block order.
pub fn merge(out: &Path, inputs: &[PathBuf]) -> Result<u64> {
    if inputs.is_empty() {
        bail!("merge needs at least one input file");
    }
    let mut blocks = Vec::new();
    for p in inputs {
        if p == out {
            bail!("{}: the output cannot also be an input", out.display());
        }
        blocks.extend(read_blocks(p)?);
    }
    blocks.sort_by_key(|b| b.first_index);
    for w in blocks.windows(2) {
        if w[0].key == w[1].key || w[0].first_index == w[1].first_index {
            bail!(
                "block {} of tool {} appears in more than one input",
                w[1].key.1,
                w[1].key.0
            );
        }
    }
    let options = RecorderOptions {
        flush_every_messages: 64,
        ..RecorderOptions::default()
    };
    let mut writer = DatasetWriter::create(out, options)?;
    let mut samples = 0u64;
    for b in &blocks {
        for m in &b.messages {
            samples += u64::from(m.channel.topic == dataset::TRANSITION);
            writer.copy(m)?;
        }
    }
    writer.finish()?;
    Ok(samples)
}

/// Runs `cargo xtask merge`.
pub fn run(out: &Path, inputs: &[PathBuf]) -> Result<()> {
    let started = Instant::now();
    let samples = merge(out, inputs)?;
    let task = first_task(out)?.unwrap_or_default();
    let summary = summarize(
        out,
        &RunInfo {
            task,
            wall_time_s: started.elapsed().as_secs_f64(),
            ..RunInfo::default()
        },
    )?;
    let path = summary_path(out);
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    eprintln!(
        "{}: {samples} samples from {} files; summary {}",
        out.display(),
        inputs.len(),
        path.display()
    );
    Ok(())
}

fn first_task(path: &Path) -> Result<Option<String>> {
    for m in McapReader::open(path)? {
        let m = m?;
        if m.channel.topic == dataset::BLOCK {
            let b: BlockMsg = serde_json::from_slice(&m.data)?;
            return Ok(Some(b.task));
        }
    }
    Ok(None)
}

fn percentiles(mut v: Vec<f64>) -> Value {
    if v.is_empty() {
        return Value::Null;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    json!({
        "min": at(0.0), "p5": at(0.05), "p25": at(0.25), "p50": at(0.5),
        "p75": at(0.75), "p95": at(0.95), "max": at(1.0), "count": v.len(),
    })
}

/// A state's recorded estimate `(y, z, theta)` and contact flag.
type StateEstimate = (Option<[f64; 3]>, bool);

/// The summary of a dataset file (computed from the file, so a resumed or merged file has the
/// summary of an uninterrupted run apart from the timing fields).
pub fn summarize(path: &Path, info: &RunInfo) -> Result<Value> {
    let mut samples = 0u64;
    let mut blocks = 0u64;
    let mut episodes = 0u64;
    let mut discarded: BTreeMap<String, u64> = BTreeMap::new();
    let mut ends: BTreeMap<String, u64> = BTreeMap::new();
    let mut tools: BTreeMap<String, (String, u64)> = BTreeMap::new();
    // Blocks with and without ground truth (a live robot's have none).
    let (mut truth_blocks, mut live_blocks) = (0u64, 0u64);
    let mut policies: BTreeMap<String, u64> = BTreeMap::new();
    let (mut contact, mut labelled, mut drops, mut est_fail, mut est_contact) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut angles = Vec::new();
    let mut est_angles = Vec::new();
    let mut depths = Vec::new();
    // The estimates of each transition's two states, until its ground truth (written right
    // after it, docs/formats.md) arrives.
    let mut estimates: BTreeMap<u64, (String, [StateEstimate; 2])> = BTreeMap::new();
    let mut perception = membrane_tasks::perception::PerceptionSummary::new();
    for m in McapReader::open(path)? {
        let m = m.with_context(|| format!("summarising {}", path.display()))?;
        match m.channel.topic.as_str() {
            dataset::BLOCK => {
                let b: BlockMsg = serde_json::from_slice(&m.data)?;
                if b.ground_truth {
                    truth_blocks += 1;
                } else {
                    live_blocks += 1;
                }
                tools.entry(b.tool).or_insert((b.split, 0));
            }
            dataset::BLOCK_END => {
                let b: BlockEndMsg = serde_json::from_slice(&m.data)?;
                blocks += 1;
                episodes += b.episodes;
                for (k, v) in b.discarded {
                    *discarded.entry(k).or_default() += v;
                }
                for (k, v) in b.ends {
                    *ends.entry(k).or_default() += v;
                }
            }
            dataset::TRANSITION => {
                let t: TransitionMsg = serde_json::from_slice(&m.data)?;
                samples += 1;
                if let Some(e) = tools.get_mut(&t.tool) {
                    e.1 += 1;
                }
                *policies.entry(t.policy).or_default() += 1;
                depths.push(t.t.max_deformation_m * 1e3);
                match t.t.estimate {
                    Some(e) => est_angles.push(e[2].to_degrees()),
                    None => est_fail += 1,
                }
                est_contact += u64::from(t.t.estimate_in_contact);
                let states = [&t.t, &t.t1].map(|s| (s.estimate, s.estimate_in_contact));
                estimates.insert(t.index, (t.tool, states));
            }
            dataset::GROUND_TRUTH => {
                let g: GroundTruthMsg = serde_json::from_slice(&m.data)?;
                if let Some(l) = &g.t {
                    labelled += 1;
                    contact += u64::from(l.env_contact);
                    if let Some(q) = l.in_hand {
                        angles.push(q[2].to_degrees());
                    }
                }
                if let Some(l) = &g.t1 {
                    drops += u64::from(l.dropped);
                }
                if let Some((tool, states)) = estimates.remove(&g.index) {
                    for ((estimate, estimate_in_contact), label) in
                        states.into_iter().zip([g.t, g.t1])
                    {
                        if let Some(l) = label
                            && let Some(truth) = l.in_hand
                        {
                            let s = membrane_tasks::perception::PerceptionSample {
                                estimate,
                                estimate_in_contact,
                                truth,
                                truth_contact: l.env_contact,
                            };
                            perception.add(&tool, s);
                        }
                    }
                }
            }
            _ => {}
        }
    }
    let frac = |a: u64, b: u64| {
        if b == 0 {
            Value::Null
        } else {
            json!(a as f64 / b as f64)
        }
    };
    Ok(json!({
        "file": path.file_name().map(|n| n.to_string_lossy().into_owned()),
        "task": info.task,
        "seed": info.seed,
        "shard": info.shard,
        "samples": samples,
        "blocks": blocks,
        "ground_truth": match (truth_blocks, live_blocks) {
            (_, 0) => json!(true),
            (0, _) => json!(false),
            _ => json!("partial"),
        },
        "episodes": episodes,
        "tools": tools.iter().map(|(k, (split, n))| json!({"name": k, "split": split, "samples": n})).collect::<Vec<_>>(),
        "policies": policies,
        "discarded": discarded,
        "episode_ends": ends,
        "drops_in_kept_samples": drops,
        "in_contact_fraction": frac(contact, labelled),
        "estimate_in_contact_fraction": frac(est_contact, samples),
        "estimate_failure_fraction": frac(est_fail, samples),
        "in_hand_angle_deg": percentiles(angles),
        "estimated_in_hand_angle_deg": percentiles(est_angles),
        "max_imprint_depth_mm": percentiles(depths),
        "perception": if perception.is_empty() { Value::Null } else { serde_json::to_value(perception.report())? },
        "wall_time_s": info.wall_time_s,
        "cpu_time_s": info.cpu_time_s,
        "threads": info.threads,
        "new_samples": info.new_samples,
        "resumed_from_samples": info.resumed_from_samples,
        "rate_samples_per_s": if info.wall_time_s > 0.0 { json!(info.new_samples as f64 / info.wall_time_s) } else { Value::Null },
    }))
}
