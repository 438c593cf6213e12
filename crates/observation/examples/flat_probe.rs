//! What the estimate does with a warm start that is off, state by state along a press-and-turn
//! sequence on the table (issue 25: flat handles).
//!
//! ```text
//! cargo run --release -p membrane-observation --example flat_probe -- [--tool spatula_wood]
//!     [--offset-deg 10]
//! ```
//!
//! `--tool` is a catalogue name or a tool URDF file. The tool is grasped at 20 deg in the hand,
//! brought 3 mm above the table and the wrist zeroed there (as the tasks do), then ten actions
//! press, turn and lift it. At every state it renders both ToF frames, reads the biased wrist,
//! and estimates the pose four ways: warm-started from the truth and from the truth turned by
//! `--offset-deg`, each with and without the wrist reading; and, as the tasks run it, along the
//! chain (each state warm-started from the previous estimate, the first from none). Each line
//! prints the true angle, the table's force on the tool and on the hand, and per estimate its
//! angle error (deg) and whether it claims contact. A section that shows its angle in the
//! membranes pulls the turned start back; a flat face wider than the patch keeps it, unless the
//! wrist's torque says otherwise.

use anyhow::Context;
use clap::Parser;
use membrane_core::math::{Point3, Pose3, Vector3, wrap_angle};
use membrane_core::processing::{CropWindow, Reference, crop, deformation};
use membrane_core::{GripperAction, InHandPose, Side};
use membrane_observation::{
    BiasReference, Deformation, Estimate, ObservationConfig, ObservationInput, ObservationModel,
    Plane, RestSurface, WristReading,
};
use membrane_output::outln;
use membrane_scene::{Catalogue, GripperModel, ToolModel};
use membrane_sim::{InkedSurface, SimConfig, World};
use std::f64::consts::PI;
use std::path::Path;

#[derive(Parser)]
struct Args {
    /// A catalogue tool name or a tool URDF file.
    #[arg(long, default_value = "spatula_wood")]
    tool: String,
    /// The turn of the second warm start from the truth, degrees.
    #[arg(long, default_value_t = 10.0)]
    offset_deg: f64,
}

fn load_tool(spec: &str) -> anyhow::Result<ToolModel> {
    if spec.ends_with(".urdf") {
        return Catalogue::load_file(Path::new(spec))
            .with_context(|| format!("loading tool URDF {spec}"));
    }
    Ok(Catalogue::load_default()?.tool(spec)?.clone())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let tool = load_tool(&args.tool)?;
    let gripper = GripperModel::load_default()?;
    let mut world = World::new(SimConfig::soft_bubble()?, gripper.clone(), 7)?;
    let window = CropWindow::default();
    let mut references = Vec::new();
    let mut rest = Vec::new();
    for side in Side::BOTH {
        let frames = (0..5)
            .map(|_| crop(&world.render(side, true), &window))
            .collect::<Result<Vec<_>, _>>()?;
        let reference = Reference::capture(&frames)?;
        let camera = window.camera_info(&world.renderer(side).info)?;
        rest.push(RestSurface::from_reference(&camera, &reference)?);
        references.push(reference);
    }
    let rest: [RestSurface; 2] = [rest[0].clone(), rest[1].clone()];
    world.set_surface(Some(InkedSurface::load("table")?));
    let model = ObservationModel::new(&tool, gripper.clone(), rest, ObservationConfig::default())?;
    let width = 0.030;
    let tilt = Pose3::rotation(Vector3::x() * (PI + 0.6));
    world.grasp(
        tool.clone(),
        Pose3::translation(0.0, 0.0, 0.4) * tilt,
        width,
        InHandPose::new(0.0, 0.0, 20f64.to_radians()),
    )?;
    world.execute(GripperAction::new(width, 0.0, 0.0, 0.0))?;
    let x_world_tool = world
        .ground_truth()
        .x_world_tool
        .context("the tool dropped at the grasp")?;
    let lowest = tool
        .points_tool
        .iter()
        .map(|p| (x_world_tool * p).z)
        .fold(f64::INFINITY, f64::min);
    let mut x = world.x_world_grasp_command();
    x.translation.vector.z -= lowest - 0.003;
    world.teleport(x);
    world.execute(GripperAction::new(width, 0.0, 0.0, 0.0))?;
    world.bias_ft();
    let gt = world.ground_truth();
    let bias = BiasReference {
        x_world_grasp: gt.x_world_grasp,
        x_grasp_tool: gt.in_hand.context("the tool dropped")?.to_pose(),
    };
    let payload = gripper.payload();
    let hand_at_bias = payload.gravity_wrench_ft(&gt.x_world_grasp);
    let table = Plane::new(Point3::origin(), Vector3::z())?;
    let offset = args.offset_deg.to_radians();
    let mut chain: Option<Pose3> = None;
    outln!(
        "{}: angle error deg (contact claimed) warm-started from the truth / the truth + {} deg, with and without the wrist; the chain",
        tool.name,
        args.offset_deg
    );
    let actions = [
        (0.0, 0.0, 0.0),
        (0.0, 0.005, 0.0),
        (0.0, 0.004, 0.0),
        (0.01, 0.004, 0.2),
        (-0.01, 0.004, -0.3),
        (0.0, 0.006, 0.1),
        (0.01, 0.0, 0.4),
        (0.0, -0.01, 0.0),
        (0.0, 0.012, -0.2),
        (0.005, 0.004, 0.3),
    ];
    for (i, (dy, dz, dphi)) in actions.into_iter().enumerate() {
        if world
            .execute(GripperAction::new(width, dy, dz, dphi))
            .is_err()
        {
            outln!("step {i}: the world stopped the action; done");
            break;
        }
        let gt = world.ground_truth();
        let Some(truth) = gt.in_hand else {
            outln!("step {i}: the tool dropped; done");
            break;
        };
        let mut maps = Vec::new();
        for side in Side::BOTH {
            let frame = crop(&world.render(side, true), &window)?;
            maps.push(deformation(&references[side.index()], &frame)?);
        }
        let wrench =
            world.read_ft().wrench - (payload.gravity_wrench_ft(&gt.x_world_grasp) - hand_at_bias);
        let plane_grasp = table.transformed(&gt.x_world_grasp.inverse());
        let estimate = |warm: Option<Pose3>, wrist: bool| -> anyhow::Result<Estimate> {
            let input = ObservationInput {
                wrench_ft: wrench,
                plane_grasp: Some(plane_grasp),
                warm_start: warm,
                wrist: wrist.then_some(WristReading {
                    x_world_grasp: gt.x_world_grasp,
                    bias,
                }),
                ..ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), width)
            };
            Ok(model.estimate(&input, i as u64)?)
        };
        let show = |e: &Estimate| {
            format!(
                "{:+6.1}{}",
                wrap_angle(e.planar.theta_rad - truth.theta_rad).to_degrees(),
                if e.in_contact { "c" } else { " " }
            )
        };
        let from_truth = Some(truth.to_pose());
        let turned =
            Some(InHandPose::new(truth.y_m, truth.z_m, truth.theta_rad + offset).to_pose());
        let along = estimate(chain, true)?;
        outln!(
            "step {i}: true {:6.1} deg, table on tool {:5.2} N, on hand {:5.2} N | truth {} {} | turned {} {} | chain {}",
            truth.theta_rad.to_degrees(),
            gt.env_force_world_n.norm(),
            gt.hand_env_force_world_n.norm(),
            show(&estimate(from_truth, true)?),
            show(&estimate(from_truth, false)?),
            show(&estimate(turned, true)?),
            show(&estimate(turned, false)?),
            show(&along),
        );
        chain = Some(along.x_grasp_tool);
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
