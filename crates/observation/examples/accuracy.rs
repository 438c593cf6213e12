//! Accuracy of the observation model over the tool catalogue and random in-hand poses.
//!
//! ```text
//! cargo run --release -p membrane-observation --example accuracy -- [--poses 30] [--seed 0]
//!     [--pooled] [--json out.json]
//! ```
//!
//! For every tool of `assets/urdf/tools/` it draws in-hand poses `q = (y, z, theta)` and grasp
//! widths, places the tool in the simulator (`membrane-sim`, `World::place_tool`: membranes
//! solved, no mechanics), renders both ToF frames with noise, runs the processing chain (crop,
//! reference from the untouched membranes, deformation), estimates the pose with the planar
//! variant and the default parameters, and prints per tool the median and 90th
//! percentile of the orientation error, the position error across the tool axis (observable)
//! and the full position error (its along-axis part is not observable for a tool of constant
//! section inside the membrane), plus the states without an imprint. `--pooled` runs the
//! controller's path instead: maps average-pooled to 25x20 and upsampled back. `--synthetic`
//! renders with the rigid-imprint model of [`membrane_observation::synthetic`] instead of the
//! simulator.

use anyhow::Context;
use clap::Parser;
use membrane_observation::synthetic::render_deformation;
use membrane_observation::{
    Deformation, ObservationConfig, ObservationInput, ObservationModel, RestSurface,
};
use membrane_scene::{Catalogue, GripperModel, Side};
use membrane_sensors::math::{planar_pose, wrap_angle};
use membrane_sensors::processing::avg_pool;
use membrane_sensors::processing::{CropWindow, Reference, crop, deformation};
use membrane_sim::{InHandPose, SimConfig, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Parser)]
struct Args {
    /// Poses per tool.
    #[arg(long, default_value_t = 30)]
    poses: usize,
    /// Seed of the poses.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Estimate from pooled 25x20 maps.
    #[arg(long)]
    pooled: bool,
    /// Override `imprint.max_points` and `imprint.max_points_full` (0: all selected pixels).
    #[arg(long)]
    max_points: Option<usize>,
    /// Use the rigid-imprint model instead of the simulator.
    #[arg(long)]
    synthetic: bool,
    /// Write the per-tool figures as JSON here.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let catalogue = Catalogue::load_default().context("loading the tool catalogue")?;
    let gripper = GripperModel::soft_bubble();
    let mut config = ObservationConfig::default();
    if let Some(m) = args.max_points {
        config.imprint.max_points = m;
        config.imprint.max_points_full = m;
    }
    let mut rows = Vec::new();
    let (mut all_th, mut all_perp, mut all_pos) = (Vec::new(), Vec::new(), Vec::new());
    println!(
        "| tool | n | no imprint | theta med [deg] | theta p90 | across-axis med [mm] | across p90 | position med [mm] | position p90 |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut world = World::new(SimConfig::soft_bubble(), gripper.clone(), args.seed)?;
    let window = CropWindow::default();
    // The reference: the untouched membranes, ten noisy frames averaged, as on the robot.
    let mut rest = Vec::new();
    for side in Side::BOTH {
        let frames: Vec<_> = (0..10)
            .map(|_| crop(&world.render(side, true), &window))
            .collect::<Result<_, _>>()?;
        let reference = Reference::capture(&frames)?;
        let camera = window.camera_info(&world.renderer(side).info)?;
        rest.push((
            reference,
            RestSurface::from_reference(&camera, &Reference::capture(&frames)?)?,
        ));
    }
    let gripper = world.gripper().clone();
    for tool in catalogue.tools() {
        let model = if args.synthetic {
            ObservationModel::with_nominal_rest(tool, gripper.clone(), config)?
        } else {
            ObservationModel::new(
                tool,
                gripper.clone(),
                [rest[0].1.clone(), rest[1].1.clone()],
                config,
            )?
        };
        let mut rng = ChaCha8Rng::seed_from_u64(args.seed ^ tool.name.len() as u64);
        let (mut th, mut perp, mut pos) = (Vec::new(), Vec::new(), Vec::new());
        let mut missing = 0;
        for i in 0..args.poses {
            let (y, z, theta) = (
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.5..0.5),
            );
            let width = rng.random_range(0.02..0.035);
            let truth = planar_pose(y, z, theta);
            let maps = if args.synthetic {
                Side::BOTH.map(|s| {
                    render_deformation(
                        &model.extractor().rest()[s.index()],
                        tool,
                        &truth,
                        &gripper.x_grasp_camera(s, width),
                    )
                })
            } else {
                world.place_tool(tool.clone(), width, InHandPose::new(y, z, theta));
                let mut m = Vec::new();
                for side in Side::BOTH {
                    let frame = crop(&world.render(side, true), &window)?;
                    m.push(deformation(&rest[side.index()].0, &frame)?);
                }
                world.release();
                let [l, r]: [_; 2] = m.try_into().map_err(|_| anyhow::anyhow!("two maps"))?;
                [l, r]
            };
            let pooled = if args.pooled {
                Some([avg_pool(&maps[0], 7)?, avg_pool(&maps[1], 7)?])
            } else {
                None
            };
            let deformation = match &pooled {
                Some(p) => Deformation::Pooled([&p[0], &p[1]]),
                None => Deformation::Full([&maps[0], &maps[1]]),
            };
            let input = ObservationInput::new(deformation, width);
            match model.estimate(&input, i as u64) {
                Ok(e) => {
                    let (ey, ez, eth) = e.planar;
                    th.push(wrap_angle(eth - theta).abs().to_degrees());
                    let (ay, az) = (-theta.sin(), theta.cos());
                    let (dy, dz) = (ey - y, ez - z);
                    perp.push((dy * az - dz * ay).abs() * 1e3);
                    pos.push((dy * dy + dz * dz).sqrt() * 1e3);
                }
                Err(_) => missing += 1,
            }
        }
        all_th.extend_from_slice(&th);
        all_perp.extend_from_slice(&perp);
        all_pos.extend_from_slice(&pos);
        let r = [
            quantile(&mut th, 0.5),
            quantile(&mut th, 0.9),
            quantile(&mut perp, 0.5),
            quantile(&mut perp, 0.9),
            quantile(&mut pos, 0.5),
            quantile(&mut pos, 0.9),
        ];
        println!(
            "| {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            tool.name, args.poses, missing, r[0], r[1], r[2], r[3], r[4], r[5]
        );
        rows.push(serde_json::json!({
            "tool": tool.name, "poses": args.poses, "no_imprint": missing,
            "theta_deg": {"median": r[0], "p90": r[1]},
            "across_axis_mm": {"median": r[2], "p90": r[3]},
            "position_mm": {"median": r[4], "p90": r[5]},
        }));
    }
    let all = [
        quantile(&mut all_th, 0.5),
        quantile(&mut all_perp, 0.5),
        quantile(&mut all_pos, 0.5),
    ];
    println!(
        "\nall tools: median theta {:.2} deg, across-axis {:.2} mm, position {:.2} mm ({} estimates)",
        all[0],
        all[1],
        all[2],
        all_th.len()
    );
    if let Some(path) = &args.json {
        let out = serde_json::json!({
            "pooled": args.pooled, "synthetic": args.synthetic, "seed": args.seed, "tools": rows,
            "median": {"theta_deg": all[0], "across_axis_mm": all[1], "position_mm": all[2]},
        });
        std::fs::write(path, serde_json::to_string_pretty(&out)?)?;
    }
    Ok(())
}
