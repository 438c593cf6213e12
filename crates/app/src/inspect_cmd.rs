//! `membrane inspect FILE.mcap [--json]`: the channels, counts, time range and depth and wrench
//! statistics of a recording.
//!
//! With `--json` it prints one object, `{"channels": [{"topic", "schema", "encoding",
//! "messages", "decoded", "kind", ...}], "start_ns", "end_ns"}`. A truncated or corrupt file
//! prints what was read before the damage, then fails with the error (file and byte offset).

use anyhow::Context;
use membrane_sensors::record::inspect::{ChannelSummary, Inspection};
use std::fmt::Write as _;
use std::path::PathBuf;

/// Arguments of `membrane inspect`.
#[derive(clap::Args)]
pub struct InspectArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: &InspectArgs) -> anyhow::Result<()> {
    let inspection = membrane_sensors::record::inspect(&args.file)
        .with_context(|| format!("cannot inspect {}", args.file.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&inspection)?);
    } else {
        print!("{}", table(&args.file, &inspection));
    }
    match inspection.error {
        Some(e) => Err(anyhow::Error::new(e).context(
            "the file is damaged; the summary above covers the messages before the damage",
        )),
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
    let width = inspection
        .channels
        .iter()
        .map(|c| c.topic.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let _ = writeln!(
        out,
        "{:<width$}  {:<11}  {:<27}  {:<8}  {:>8}  {:>8}",
        "topic", "kind", "schema", "encoding", "messages", "decoded"
    );
    for c in &inspection.channels {
        let _ = writeln!(
            out,
            "{:<width$}  {:<11}  {:<27}  {:<8}  {:>8}  {:>8}",
            c.topic,
            c.kind.as_str(),
            c.schema,
            c.encoding,
            c.messages,
            c.decoded
        );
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
