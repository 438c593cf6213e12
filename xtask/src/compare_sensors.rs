//! `cargo xtask compare-sensors [--out DIR]`: runs `membrane_sim::experiments::compare_sensors`
//! and writes `DIR/compare-sensors.json` plus one PNG per motion.

use crate::plot::{self, Axis, Figure, Panel};
use anyhow::{Context, Result, bail};
use membrane_output::outln;
use membrane_sim::experiments::compare_sensors::{self, CompareConfig, Sample, SensorRun};
use std::path::{Path, PathBuf};

pub fn run(out: PathBuf) -> Result<()> {
    std::fs::create_dir_all(&out)
        .with_context(|| format!("--out {}: cannot create", out.display()))?;
    let report = compare_sensors::run(&CompareConfig::default())?;
    let json = serde_json::to_string_pretty(&report.summary())?;
    let json_path = out.join("compare-sensors.json");
    std::fs::write(&json_path, json + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    let runs = [&report.soft_bubble, &report.gelslim];
    write_plot(&out.join("pressing.png"), Motion::Pressing, &runs)?;
    write_plot(&out.join("tangential.png"), Motion::Tangential, &runs)?;
    outln!(
        "wrote {} and plots to {}",
        json_path.display(),
        out.display()
    );
    let mut failed = false;
    for (claim, ok) in report.observations() {
        outln!("{} {claim}", if ok { "holds:" } else { "FAILS:" });
        failed |= !ok;
    }
    if failed {
        bail!("some of the paper's observations do not hold");
    }
    Ok(())
}

/// The two motions of the comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Top-down pressing along the tool axis.
    Pressing,
    /// Tangential motion at a held normal force.
    Tangential,
}

/// Largest `max - min` of `value` over each run's samples.
fn largest_change(curves: &[Vec<(f64, f64)>]) -> f64 {
    curves
        .iter()
        .map(|c| {
            let (lo, hi) = c
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p.1), b.max(p.1))
                });
            if hi >= lo { hi - lo } else { 0.0 }
        })
        .fold(0.0, f64::max)
}

fn largest_abs(curves: &[Vec<(f64, f64)>]) -> f64 {
    curves
        .iter()
        .flatten()
        .map(|p| p.1.abs())
        .fold(0.0, f64::max)
}

/// The figure of one motion: force, deformation and tool angle against displacement, one curve
/// per sensor, captions from the data.
pub fn figure(motion: Motion, runs: &[&SensorRun; 2]) -> Figure {
    let samples = |r: &SensorRun| -> Vec<Sample> {
        match motion {
            Motion::Pressing => r.pressing.clone(),
            Motion::Tangential => r.tangential.clone(),
        }
    };
    let curves = |value: fn(&Sample) -> f64| -> Vec<Vec<(f64, f64)>> {
        runs.iter()
            .map(|r| {
                samples(r)
                    .iter()
                    .map(|s| (s.displacement_m * 1e3, value(s)))
                    .collect()
            })
            .collect()
    };
    let (title, x_label, force_caption) = match motion {
        Motion::Pressing => (
            "top-down pressing",
            "pressing displacement [mm]",
            "table force along the tool axis",
        ),
        Motion::Tangential => (
            "tangential motion",
            "tangential displacement [mm]",
            "tangential table force (normal force held)",
        ),
    };
    let x = Axis::new(x_label, 5.0);
    let force = curves(|s| s.force_n);
    let deformation = curves(|s| s.deformation_m * 1e3);
    let angle = curves(|s| s.tool_angle_deg);
    let level = largest_abs(&deformation);
    let change = largest_change(&deformation);
    let deformation_caption = if change < 0.01 {
        "top-5 % deflection of both membranes: the grasp's squeeze, unchanged by the motion"
            .to_owned()
    } else if change < 0.2 * level {
        format!("top-5 % deflection of both membranes: the grasp's squeeze, {change:.2} mm change")
    } else {
        format!("top-5 % deflection of both membranes; changes by up to {change:.2} mm")
    };
    // Where each grasp starts slipping, which is where the force stops rising.
    let slips: Vec<String> = runs
        .iter()
        .filter_map(|r| {
            samples(r)
                .iter()
                .find(|s| s.slipping)
                .map(|s| format!("{} {:.0} mm", r.preset, s.displacement_m * 1e3))
        })
        .collect();
    let force_caption = if slips.is_empty() {
        format!("{force_caption}; no slip")
    } else {
        format!("{force_caption}; slips from {}", slips.join(", "))
    };
    let turn = largest_abs(&angle);
    let angle_caption = if turn < 0.05 {
        "in-hand tool angle since the start: no rotation (below 0.05 deg)".to_owned()
    } else {
        format!("in-hand tool angle since the start of the motion (up to {turn:.1} deg)")
    };
    Figure {
        title: title.into(),
        legend: runs.iter().map(|r| r.preset.clone()).collect(),
        panels: vec![
            Panel {
                x: x.clone(),
                y: Axis::new("force [N]", 1.0),
                series: force,
                caption: force_caption,
            },
            Panel {
                x: x.clone(),
                y: Axis::new("deformation [mm]", 0.5),
                series: deformation,
                caption: deformation_caption,
            },
            Panel {
                x,
                y: Axis::new("tool angle [deg]", 2.0),
                series: angle,
                caption: angle_caption,
            },
        ],
    }
}

fn write_plot(path: &Path, motion: Motion, runs: &[&SensorRun; 2]) -> Result<()> {
    plot::write_png(path, &figure(motion, runs))
}
