//! `cargo xtask compare-sensors [--out DIR]`: runs `membrane_sim::experiments::compare_sensors`
//! and writes `DIR/compare-sensors.json` plus one PNG per motion.

use anyhow::{Context, Result, bail};
use membrane_sim::experiments::compare_sensors::{self, CompareConfig, Sample, SensorRun};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

pub fn run(out: PathBuf) -> Result<()> {
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let report = compare_sensors::run(&CompareConfig::default())?;
    let json = serde_json::to_string_pretty(&report.summary())?;
    let json_path = out.join("compare-sensors.json");
    std::fs::write(&json_path, json + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    // The font ships under the assets directory (`MEMBRANE_ASSETS` moves it); plotters keeps
    // a registered font for the rest of the process.
    let font_path = membrane_scene::assets_dir().join("fonts/DejaVuSans.ttf");
    let font = std::fs::read(&font_path)
        .with_context(|| format!("reading the plot font {}", font_path.display()))?;
    let font: &'static [u8] = Box::leak(font.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, font)
        .map_err(|_| anyhow::anyhow!("{}: the font does not parse", font_path.display()))?;
    let runs = [&report.soft_bubble, &report.gelslim];
    plot(&out.join("pressing.png"), "top-down pressing", &runs, |r| {
        &r.pressing
    })?;
    plot(
        &out.join("tangential.png"),
        "tangential motion",
        &runs,
        |r| &r.tangential,
    )?;
    println!(
        "wrote {} and plots to {}",
        json_path.display(),
        out.display()
    );
    let mut failed = false;
    for (claim, ok) in report.observations() {
        println!("{} {claim}", if ok { "holds:" } else { "FAILS:" });
        failed |= !ok;
    }
    if failed {
        bail!("some of the paper's observations do not hold");
    }
    Ok(())
}

type Panel = (&'static str, fn(&Sample) -> f64);

fn plot(
    path: &Path,
    title: &str,
    runs: &[&SensorRun; 2],
    samples: impl Fn(&SensorRun) -> &Vec<Sample>,
) -> Result<()> {
    let root = BitMapBackend::new(path, (1500, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 24))?;
    let panels: [Panel; 3] = [
        ("force [N]", |s| s.force_n),
        ("deformation [mm]", |s| s.deformation_m * 1e3),
        ("tool angle [deg]", |s| s.tool_angle_deg),
    ];
    let colours = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];
    for (area, (label, value)) in root.split_evenly((1, 3)).iter().zip(panels) {
        let all: Vec<(f64, f64)> = runs
            .iter()
            .flat_map(|r| {
                samples(r)
                    .iter()
                    .map(|s| (s.displacement_m * 1e3, value(s)))
            })
            .collect();
        let x_max = all.iter().map(|p| p.0).fold(1.0, f64::max);
        let y_min = all.iter().map(|p| p.1).fold(0.0, f64::min);
        let y_max = all.iter().map(|p| p.1).fold(1e-3, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_max, y_min..y_max)?;
        chart
            .configure_mesh()
            .x_desc("displacement [mm]")
            .y_desc(label)
            .label_style(("sans-serif", 15))
            .draw()?;
        for (run, colour) in runs.iter().zip(colours) {
            let pts: Vec<(f64, f64)> = samples(run)
                .iter()
                .map(|s| (s.displacement_m * 1e3, value(s)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))?
                .label(run.preset.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
            chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, colour.filled())))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
    }
    root.present()?;
    Ok(())
}
