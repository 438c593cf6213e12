//! `membrane record-sim OUT.mcap [--steps 8] [--tool bullet_marker] [--seed 0]`: a recording of
//! the simulated sensors, the sample file to try `membrane inspect` (and the Python readers) on.
//!
//! The soft-bubble simulator grasps a tool of the catalogue fingertips-down, brings its end onto
//! the table (`World::press_onto_surface`, the F/T sensor biased just above it), then presses it
//! down in `--steps` actions of 1 mm along the grasp z axis. Before the first action and after
//! each one it records both bubbles' noisy depth frames, the wrist wrench, the grasp pose and
//! the action, on the dataset topics of `docs/formats.md` (camera models and the camera
//! extrinsics once, first).

use anyhow::{Context, bail};
use membrane_core::math::{Pose3, Vector3};
use membrane_core::{GripperAction, InHandPose, Side};
use membrane_output::outln;
use membrane_scene::{Catalogue, GripperModel};
use membrane_sensors::record::{Recorder, RecorderOptions, topics};
use membrane_sim::{InkedSurface, SimConfig, World};
use std::path::PathBuf;

/// Arguments of `membrane record-sim`.
#[derive(Debug, clap::Args)]
pub struct RecordSimArgs {
    /// The MCAP file to write.
    pub out: PathBuf,
    /// Pressing actions of 1 mm to record after first contact.
    #[arg(long, default_value_t = 8)]
    pub steps: usize,
    /// Tool of the catalogue (`assets/urdf/tools/`).
    #[arg(long, default_value = "bullet_marker")]
    pub tool: String,
    /// Seed of the simulator's sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Runs the command.
pub fn run(args: &RecordSimArgs) -> anyhow::Result<()> {
    if args.steps == 0 {
        bail!("--steps must be at least 1");
    }
    membrane_output::check_output_file("OUT", &args.out)?;
    let catalogue = Catalogue::load_default().context("loading the tool catalogue")?;
    let tool = catalogue
        .tool(&args.tool)
        .with_context(|| format!("--tool {}", args.tool))?
        .clone();
    let mut world = World::new(
        SimConfig::soft_bubble()?,
        GripperModel::load_default()?,
        args.seed,
    )?;
    world.set_surface(Some(InkedSurface::load("table")?));
    let width_m = 0.028;
    let fingertips_down =
        Pose3::translation(0.0, 0.0, 0.5) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    world
        .grasp(tool, fingertips_down, width_m, InHandPose::default())
        .with_context(|| format!("grasping {} at width {width_m} m", args.tool))?;
    // Onto the table: teleported 1 mm above it, F/T biased there, down until it pushes back.
    world
        .press_onto_surface(0.3, 0.001, 0.0005, 10)
        .context("bringing the tool onto the table")?;

    let mut rec = Recorder::create(&args.out, RecorderOptions::default())?;
    let t0 = world.time_ns();
    let gripper = world.gripper().clone();
    for side in Side::BOTH {
        rec.camera_info(
            &topics::bubble_camera_info(side),
            t0,
            &world.renderer(side).info,
        )?;
        rec.transform(
            topics::TF,
            t0,
            "grasp",
            side.camera_frame_id(),
            &gripper.x_grasp_camera(side, width_m),
        )?;
    }
    for step in 0..=args.steps {
        if step > 0 {
            let action = GripperAction::new(width_m, 0.0, 0.001, 0.0);
            rec.action(topics::ACTION, world.time_ns(), &action)?;
            world
                .execute(action)
                .with_context(|| format!("pressing, action {step}"))?;
        }
        for side in Side::BOTH {
            let frame = world.render(side, true);
            rec.depth_frame(&topics::bubble_depth(side), &frame)?;
        }
        let wrench = world.read_ft();
        rec.wrench(topics::WRIST_WRENCH, &wrench)?;
        rec.transform(
            topics::TF,
            world.time_ns(),
            "world",
            "grasp",
            &world.x_world_grasp(),
        )?;
    }
    let messages = rec.message_count();
    rec.finish()?;
    outln!(
        "wrote {} ({messages} messages: {} pressing steps of {})",
        args.out.display(),
        args.steps,
        args.tool
    );
    Ok(())
}
