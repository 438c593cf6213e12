//! Wall and CPU time of 200 batched estimates from pooled maps (the controller's step).
//!
//! ```text
//! cargo run --release -p membrane-observation --example speed -- [--batches 50] [--tool NAME] \
//!     [--warm-start] [--dump FILE] [--compare FILE]
//! ```
//!
//! `--warm-start` hands every state a warm start near its pose, as the controller hands its
//! predictions the measured estimate. `--dump` writes every estimate (pose, RMSE, iterations,
//! counts) as JSON lines; `--compare` reads such a file and prints the largest differences, so
//! a change to the observation model can be checked against the estimates it made before.
//!
//! The criterion bench (`benches/observation.rs`) measures wall time, which on a machine shared
//! with other jobs includes their time slices. This tool also reads the process's CPU time
//! (Linux `/proc/self/stat`, 10 ms ticks) over many batches: CPU time per batch divided by the
//! worker count is what the batch takes on otherwise idle cores.

use anyhow::Context;
use clap::Parser;
use membrane_core::Side;
use membrane_core::math::planar_pose;
use membrane_core::processing::avg_pool;
use membrane_observation::synthetic::render_deformation;
use membrane_observation::{Deformation, ObservationInput, ObservationModel, ObservationSettings};
use membrane_output::outln;
use membrane_scene::{Catalogue, GripperModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Batches of 200 to time.
    #[arg(long, default_value_t = 50)]
    batches: usize,
    /// Tool of the catalogue.
    #[arg(long, default_value = "bullet_marker")]
    tool: String,
    /// Warm-start every estimate near its state's pose (the controller's case).
    #[arg(long)]
    warm_start: bool,
    /// Estimate from the full-resolution maps (the measured state's case) instead of pooled ones.
    #[arg(long)]
    full: bool,
    /// Write the estimates of the first batch as JSON lines.
    #[arg(long)]
    dump: Option<std::path::PathBuf>,
    /// Compare the estimates of the first batch with a file written by `--dump`.
    #[arg(long)]
    compare: Option<std::path::PathBuf>,
}

/// One estimate as a JSON line (`error` for an error); the floats as strings, which read back
/// to the bit (serde_json's own float parsing may not).
fn line(r: &membrane_observation::Result<membrane_observation::Estimate>) -> serde_json::Value {
    match r {
        Ok(e) => serde_json::json!({
            "y_m": e.planar.y_m.to_string(),
            "z_m": e.planar.z_m.to_string(),
            "theta_rad": e.planar.theta_rad.to_string(),
            "rmse_m": e.rmse_m.to_string(),
            "iterations": e.iterations,
            "candidates": e.imprint.candidates,
            "top": e.imprint.top,
            "points": e.imprint.points,
        }),
        Err(e) => serde_json::json!({ "error": e.to_string() }),
    }
}

/// Prints the largest differences between `got` and the lines of `path`.
fn compare(path: &std::path::Path, got: &[serde_json::Value]) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let want: Vec<serde_json::Value> = text
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()
        .with_context(|| format!("parsing {}", path.display()))?;
    if want.len() != got.len() {
        anyhow::bail!(
            "{} holds {} estimates, this run made {}",
            path.display(),
            want.len(),
            got.len()
        );
    }
    let mut worst = std::collections::BTreeMap::<&str, f64>::new();
    let mut differ = 0usize;
    for (w, g) in want.iter().zip(got) {
        let mut same = true;
        for key in [
            "y_m",
            "z_m",
            "theta_rad",
            "rmse_m",
            "iterations",
            "candidates",
            "top",
            "points",
        ] {
            let (a, b) = (
                w.get(key).and_then(|v| v.as_f64()),
                g.get(key).and_then(|v| v.as_f64()),
            );
            let d = match (a, b) {
                (Some(a), Some(b)) => (a - b).abs(),
                (None, None) => 0.0,
                _ => f64::INFINITY,
            };
            same &= d == 0.0;
            let e = worst.entry(key).or_insert(0.0);
            *e = e.max(d);
        }
        differ += usize::from(!same || w.get("error") != g.get("error"));
    }
    outln!(
        "against {}: {differ} of {} estimates differ; largest differences:",
        path.display(),
        got.len()
    );
    for (k, v) in worst {
        outln!("  {k}: {v:e}");
    }
    Ok(())
}

/// User plus system CPU time of this process, seconds.
fn cpu_s() -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").context("reading /proc/self/stat")?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let rest = stat
        .rsplit_once(')')
        .context("malformed /proc/self/stat")?
        .1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11).context("no utime")?.parse()?;
    let stime: f64 = f.get(12).context("no stime")?.parse()?;
    Ok((utime + stime) / 100.0)
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.batches == 0 {
        anyhow::bail!("--batches must be at least 1");
    }
    let catalogue = Catalogue::load_default()?;
    let tool = catalogue.tool(&args.tool)?;
    let gripper = GripperModel::load_default()?;
    let model = ObservationModel::with_nominal_rest(
        tool,
        gripper.clone(),
        ObservationSettings::load_default()?.config_for(&tool.name),
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut maps = Vec::new();
    let mut warm = Vec::new();
    for _ in 0..200 {
        let w = rng.random_range(0.02..0.03);
        let truth = planar_pose(
            rng.random_range(-0.006..0.006),
            rng.random_range(-0.006..0.006),
            rng.random_range(-0.5..0.5),
        );
        let m = Side::BOTH.map(|s| {
            render_deformation(
                &model.extractor().rest()[s.index()],
                tool,
                &truth,
                &gripper.x_grasp_camera(s, w),
            )
        });
        if args.full {
            maps.push((m, w));
        } else {
            maps.push(([avg_pool(&m[0], 7)?, avg_pool(&m[1], 7)?], w));
        }
        let q = membrane_core::math::planar_from_pose(&truth);
        warm.push(planar_pose(
            q.y_m + rng.random_range(-0.002..0.002),
            q.z_m + rng.random_range(-0.002..0.002),
            q.theta_rad + rng.random_range(-0.1..0.1),
        ));
    }
    let inputs: Vec<ObservationInput<'_>> = maps
        .iter()
        .zip(&warm)
        .map(|((m, w), x)| ObservationInput {
            warm_start: args.warm_start.then_some(*x),
            ..ObservationInput::new(
                if args.full {
                    Deformation::Full([&m[0], &m[1]])
                } else {
                    Deformation::Pooled([&m[0], &m[1]])
                },
                *w,
            )
        })
        .collect();
    let mut out = Vec::with_capacity(inputs.len());
    model.estimate_batch(&inputs, 0, &mut out);
    let lines: Vec<serde_json::Value> = out.iter().map(line).collect();
    if let Some(path) = &args.dump {
        let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.compare {
        compare(path, &lines)?;
    }
    for _ in 0..5 {
        model.estimate_batch(&inputs, 0, &mut out);
    }
    let ok: Vec<_> = out
        .iter()
        .filter_map(|r| r.as_ref().ok().copied())
        .collect();
    let iters = ok.iter().map(|e| e.iterations).sum::<usize>() as f64 / ok.len().max(1) as f64;
    let points = ok.iter().map(|e| e.imprint.points).sum::<usize>() as f64 / ok.len().max(1) as f64;
    let threads = rayon::current_num_threads();
    let (c0, t0) = (cpu_s()?, Instant::now());
    for b in 0..args.batches {
        model.estimate_batch(&inputs, b as u64, &mut out);
    }
    let wall = t0.elapsed().as_secs_f64() / args.batches as f64;
    let cpu = (cpu_s()? - c0) / args.batches as f64;
    outln!(
        "tool {}: {} of 200 estimates ok, {iters:.1} ICP iterations and {points:.0} points on average",
        tool.name,
        ok.len()
    );
    outln!(
        "200 estimates: wall {:.2} ms, cpu {:.2} ms, cpu / {threads} threads {:.2} ms, {:.1} us cpu per estimate",
        wall * 1e3,
        cpu * 1e3,
        cpu * 1e3 / threads as f64,
        cpu * 1e6 / 200.0
    );
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
