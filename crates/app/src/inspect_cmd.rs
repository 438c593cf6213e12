//! `membrane inspect FILE.mcap [--json]`: the channels, counts, time range and depth and wrench
//! statistics of a recording.
//!
//! With `--json` it prints one object, `{"channels": [{"topic", "schema", "encoding",
//! "messages", "decoded", "kind", ...}], "start_ns", "end_ns"}`. A truncated or corrupt file
//! prints what was read before the damage, with (in JSON) `"error": {"message", "byte_offset",
//! "messages_recovered"}`, then fails with the error (file and byte offset). A file that does not
//! start with the MCAP magic is refused as not an MCAP file before anything is printed.

use anyhow::{Context, bail};
use membrane_output::{out, outln};
use membrane_sensors::Error as SensorError;
use membrane_sensors::record::inspect::{ChannelSummary, Inspection};
use membrane_sensors::record::read::MAGIC;
use std::fmt::Write as _;
use std::io::Read as _;
use std::path::{Path, PathBuf};

/// Arguments of `membrane inspect`.
#[derive(clap::Args)]
pub struct InspectArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Refuses a file that is not an MCAP file (does not start with the magic, or a prefix of it
/// when shorter), before the reader reports it as damage.
fn check_magic(path: &Path) -> anyhow::Result<()> {
    let mut head = Vec::with_capacity(MAGIC.len());
    std::fs::File::open(path)
        .and_then(|f| f.take(MAGIC.len() as u64).read_to_end(&mut head))
        .with_context(|| format!("cannot read {}", path.display()))?;
    if head.is_empty() {
        bail!("{} is empty, not an MCAP file", path.display());
    }
    if !MAGIC.starts_with(&head) {
        bail!(
            "{} is not an MCAP file (it does not start with the MCAP magic bytes)",
            path.display()
        );
    }
    Ok(())
}

/// The `--json` object: the inspection, plus `"error"` when the file is damaged.
fn json(inspection: &Inspection) -> anyhow::Result<serde_json::Value> {
    let mut value = serde_json::to_value(inspection)?;
    if let (Some(e), Some(object)) = (&inspection.error, value.as_object_mut()) {
        let byte_offset = match e {
            SensorError::Recording { offset, .. } => Some(*offset),
            _ => None,
        };
        object.insert(
            "error".into(),
            serde_json::json!({
                "message": e.to_string(),
                "byte_offset": byte_offset,
                "messages_recovered": messages(inspection),
            }),
        );
    }
    Ok(value)
}

fn messages(inspection: &Inspection) -> u64 {
    inspection.channels.iter().map(|c| c.messages).sum()
}

/// Runs the command.
pub fn run(args: &InspectArgs) -> anyhow::Result<()> {
    check_magic(&args.file)?;
    // The reader's errors name the file.
    let inspection = membrane_sensors::record::inspect(&args.file)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&json(&inspection)?)?);
    } else {
        out!("{}", table(&args.file, &inspection));
    }
    let n = messages(&inspection);
    match inspection.error {
        Some(e) => Err(anyhow::Error::new(e).context(format!(
            "the recording is damaged; the summary covers the {n} messages before the damage"
        ))),
        None => Ok(()),
    }
}

fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

fn table(path: &std::path::Path, inspection: &Inspection) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "file:     {}", path.display());
    match (inspection.start_ns, inspection.end_ns) {
        (Some(a), Some(b)) => {
            let _ = writeln!(
                out,
                "time:     {} .. {} s ({:.3} s)",
                seconds(a),
                seconds(b),
                (b - a) as f64 * 1e-9
            );
        }
        _ => {
            let _ = writeln!(out, "time:     no messages");
        }
    }
    let total: u64 = inspection.channels.iter().map(|c| c.messages).sum();
    let _ = writeln!(
        out,
        "messages: {total} on {} channels\n",
        inspection.channels.len()
    );
    let header = ["topic", "kind", "schema", "encoding", "messages", "decoded"];
    let rows: Vec<[String; 6]> = inspection
        .channels
        .iter()
        .map(|c| {
            [
                c.topic.clone(),
                c.kind.as_str().to_owned(),
                c.schema.clone(),
                c.encoding.clone(),
                c.messages.to_string(),
                c.decoded.to_string(),
            ]
        })
        .collect();
    let widths: [usize; 6] = std::array::from_fn(|i| {
        rows.iter()
            .map(|r| r[i].chars().count())
            .chain([header[i].len()])
            .max()
            .unwrap_or(0)
    });
    let line = |cells: [&str; 6]| {
        let mut l = String::new();
        for (i, (cell, w)) in cells.iter().zip(widths).enumerate() {
            let sep = if i == 0 { "" } else { "  " };
            // Text columns left-aligned, counts right-aligned.
            let _ = if i < 4 {
                write!(l, "{sep}{cell:<w$}")
            } else {
                write!(l, "{sep}{cell:>w$}")
            };
        }
        l.trim_end().to_owned()
    };
    let _ = writeln!(out, "{}", line(header));
    for (row, c) in rows.iter().zip(&inspection.channels) {
        let _ = writeln!(out, "{}", line(std::array::from_fn(|i| row[i].as_str())));
        details(&mut out, c);
    }
    out
}

fn details(out: &mut String, c: &ChannelSummary) {
    if let Some(d) = &c.depth {
        let _ = writeln!(
            out,
            "    depth {}x{}: valid {:.1} %, {:.4} .. {:.4} m, mean {:.4} m",
            d.width,
            d.height,
            100.0 * d.valid_fraction_mean,
            d.depth_min_m,
            d.depth_max_m,
            d.depth_mean_m
        );
    }
    if let Some(w) = &c.wrench {
        let _ = writeln!(
            out,
            "    force mean [{:.3}, {:.3}, {:.3}] N, |F| mean {:.3} max {:.3} N; |T| mean {:.4} max {:.4} N m",
            w.force_mean_n[0],
            w.force_mean_n[1],
            w.force_mean_n[2],
            w.force_norm_mean_n,
            w.force_norm_max_n,
            w.torque_norm_mean_nm,
            w.torque_norm_max_nm
        );
    }
    if let Some(e) = &c.first_error {
        let _ = writeln!(out, "    first decoding error: {e}");
    }
}
