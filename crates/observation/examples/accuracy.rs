//! Accuracy of the observation model over the tool catalogue and random in-hand poses.
//!
//! ```text
//! cargo run --release -p membrane-observation --example accuracy -- [--poses 30] [--seed 0]
//!     [--pooled] [--free] [--synthetic] [--max-points N] [--axis-points N] [--along-normal]
//!     [--config observation.toml] [--json out.json]
//! ```
//!
//! For every tool of `assets/urdf/tools/` it draws in-hand poses `q = (y, z, theta)`, grasp
//! widths and contact forces, grasps the tool in the simulator (`membrane-sim`) with the
//! fingertips down and presses its end onto the table until the table pushes back with the
//! drawn force (`World::press_onto_surface`; the tool turns and slides in the hand on the way,
//! and the truth is where it ends), as in the drawing and pivoting tasks. It then renders both
//! ToF frames with noise, runs the processing chain (crop, reference from the untouched
//! membranes, deformation), reads the biased F/T sensor, estimates the pose with each tool's
//! settings (`assets/config/observation.toml` or `--config`; contact projection included), and prints per tool the
//! median and 90th percentile of the orientation error, of the position error across the tool
//! axis and of the full position error, plus the failed grasps (the width cannot hold the tool,
//! or it dropped while pressed), the states without an imprint (the estimate failed) and those
//! whose wrench did not show the contact (a tool that slid up a loose grasp). Each tool's poses
//! are seeded by the catalogue's per-tool seed (`tool_seed(seed, name)`).
//!
//! `--free` holds the tool in free air instead (`World::place_tool`: membranes solved, no
//! mechanics, no contact): there the position along the axis of a tool whose section is
//! constant inside the membrane is not observable. `--pooled` runs the controller's path:
//! maps average-pooled to 25x20 and upsampled back. `--synthetic` renders with the
//! rigid-imprint model of [`membrane_observation::synthetic`] instead of the simulator.

use anyhow::Context;
use clap::Parser;
use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::Wrench;
use membrane_core::math::{Point3, Pose3, Vector3, planar_pose, wrap_angle};
use membrane_core::processing::avg_pool;
use membrane_core::processing::{CropWindow, Reference, crop, deformation};
use membrane_observation::Plane;
use membrane_observation::synthetic::render_deformation;
use membrane_observation::{
    Deformation, ObservationConfig, ObservationInput, ObservationModel, ObservationSettings,
    RestSurface,
};
use membrane_output::outln;
use membrane_scene::catalogue::tool_seed;
use membrane_scene::{Catalogue, GripperModel};
use membrane_sim::{InkedSurface, SimConfig, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Grasp frame pointing down (grasp z = world -z), as in the drawing and pivoting tasks.
fn fingertips_down(height_m: f64) -> Pose3 {
    Pose3::translation(0.0, 0.0, height_m) * Pose3::rotation(Vector3::x() * std::f64::consts::PI)
}

/// What one trial hands the observation model, with the truth to score it against.
struct Trial {
    truth: InHandPose,
    width_m: f64,
    wrench_ft: Wrench,
    plane_grasp: Option<Plane>,
}

/// Grasps `tool` above the table at in-hand pose `q` and presses it onto the table until the
/// table pushes back with `force_n` (`World::press_onto_surface`: 1 mm above, F/T biased, 1 mm
/// steps, at most 25). The tool turns and slides in the hand on the way; the truth is where it
/// ends. `None` if the width cannot hold the tool or it drops.
fn press_onto_table(
    world: &mut World,
    tool: &membrane_scene::ToolModel,
    width_m: f64,
    q: InHandPose,
    force_n: f64,
) -> anyhow::Result<Option<Trial>> {
    if world
        .grasp(tool.clone(), fingertips_down(0.5), width_m, q)
        .is_err()
    {
        return Ok(None);
    }
    if world.press_onto_surface(force_n, 0.001, 0.001, 25).is_err() && world.dropped() {
        return Ok(None);
    }
    let gt = world.ground_truth();
    let Some(truth) = gt.in_hand.filter(|_| !gt.dropped) else {
        return Ok(None);
    };
    let table = Plane::new(Point3::origin(), Vector3::z())?;
    Ok(Some(Trial {
        truth,
        width_m,
        wrench_ft: world.read_ft().wrench,
        plane_grasp: Some(table.transformed(&gt.x_world_grasp.inverse())),
    }))
}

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
    /// Override `imprint.axis_points` and `imprint.axis_points_full` (0: the axis from the
    /// imprint, as in the paper).
    #[arg(long)]
    axis_points: Option<usize>,
    /// Observation settings file (default: `config/observation.toml` of the assets directory).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Project onto the contact along the surface normal instead of along the tool axis.
    #[arg(long)]
    along_normal: bool,
    /// Use the rigid-imprint model instead of the simulator (implies `--free`).
    #[arg(long)]
    synthetic: bool,
    /// Hold the tool in free air instead of pressing it onto the table.
    #[arg(long)]
    free: bool,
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

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.poses == 0 {
        anyhow::bail!("--poses must be at least 1");
    }
    if let Some(path) = &args.json {
        membrane_output::check_output_file("--json", path)?;
    }
    let catalogue = Catalogue::load_default().context("loading the tool catalogue")?;
    let gripper = GripperModel::load_default()?;
    let settings = match &args.config {
        Some(path) => ObservationSettings::load(path)?,
        None => ObservationSettings::load_default()?,
    };
    settings.check_tools(catalogue.tools().iter().map(|t| t.name.as_str()))?;
    // The command line's overrides, on top of each tool's settings.
    let configure = |mut config: ObservationConfig| {
        if args.along_normal {
            config.contact.along_tool_axis = false;
        }
        if let Some(a) = args.axis_points {
            config.imprint.axis_points = a;
            config.imprint.axis_points_full = a;
        }
        if let Some(m) = args.max_points {
            config.imprint.max_points = m;
            config.imprint.max_points_full = m;
        }
        config
    };
    let mut rows = Vec::new();
    let (mut all_th, mut all_perp, mut all_pos) = (Vec::new(), Vec::new(), Vec::new());
    outln!(
        "| tool | n | failed grasp | no imprint | not in contact | theta med [deg] | theta p90 | across-axis med [mm] | across p90 | position med [mm] | position p90 |"
    );
    outln!("|---|---|---|---|---|---|---|---|---|---|---|");
    let mut world = World::new(SimConfig::soft_bubble()?, gripper.clone(), args.seed)?;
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
    let table = InkedSurface::load("table")?;
    for tool in catalogue.tools() {
        let config = configure(settings.config_for(&tool.name));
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
        let mut rng = ChaCha8Rng::seed_from_u64(tool_seed(args.seed, &tool.name));
        let (mut th, mut perp, mut pos) = (Vec::new(), Vec::new(), Vec::new());
        let (mut failed_grasps, mut missing, mut free) = (0, 0, 0);
        for i in 0..args.poses {
            let (y, z, theta) = (
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.5..0.5),
            );
            let width = rng.random_range(0.02..0.035);
            let force_n = rng.random_range(2.5..6.0);
            let q = InHandPose::new(y, z, theta);
            let (trial, maps) = if args.synthetic {
                let truth = planar_pose(y, z, theta);
                let maps = Side::BOTH.map(|s| {
                    render_deformation(
                        &model.extractor().rest()[s.index()],
                        tool,
                        &truth,
                        &gripper.x_grasp_camera(s, width),
                    )
                });
                let trial = Trial {
                    truth: q,
                    width_m: width,
                    wrench_ft: Wrench::default(),
                    plane_grasp: None,
                };
                (trial, maps)
            } else {
                let trial = if args.free {
                    world.set_surface(None);
                    world.place_tool(tool.clone(), width, q);
                    Some(Trial {
                        truth: q,
                        width_m: width,
                        wrench_ft: Wrench::default(),
                        plane_grasp: None,
                    })
                } else {
                    world.set_surface(Some(table.clone()));
                    press_onto_table(&mut world, tool, width, q, force_n)?
                };
                let Some(trial) = trial else {
                    world.release();
                    failed_grasps += 1;
                    continue;
                };
                let mut m = Vec::new();
                for side in Side::BOTH {
                    let frame = crop(&world.render(side, true), &window)?;
                    m.push(deformation(&rest[side.index()].0, &frame)?);
                }
                world.release();
                let [l, r]: [_; 2] = m.try_into().map_err(|_| anyhow::anyhow!("two maps"))?;
                (trial, [l, r])
            };
            let (y, z, theta) = (trial.truth.y_m, trial.truth.z_m, trial.truth.theta_rad);
            let pooled = if args.pooled {
                Some([avg_pool(&maps[0], 7)?, avg_pool(&maps[1], 7)?])
            } else {
                None
            };
            let deformation = match &pooled {
                Some(p) => Deformation::Pooled([&p[0], &p[1]]),
                None => Deformation::Full([&maps[0], &maps[1]]),
            };
            let input = ObservationInput {
                wrench_ft: trial.wrench_ft,
                plane_grasp: trial.plane_grasp,
                ..ObservationInput::new(deformation, trial.width_m)
            };
            match model.estimate(&input, i as u64) {
                Ok(e) => {
                    free += usize::from(!e.in_contact);
                    let (ey, ez, eth) = (e.planar.y_m, e.planar.z_m, e.planar.theta_rad);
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
        outln!(
            "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            tool.name,
            args.poses,
            failed_grasps,
            missing,
            free,
            r[0],
            r[1],
            r[2],
            r[3],
            r[4],
            r[5]
        );
        rows.push(serde_json::json!({
            "tool": tool.name, "poses": args.poses, "failed_grasp": failed_grasps,
            "no_imprint": missing, "not_in_contact": free,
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
    outln!(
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
        std::fs::write(path, serde_json::to_string_pretty(&out)? + "\n")
            .with_context(|| format!("writing --json {}", path.display()))?;
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
