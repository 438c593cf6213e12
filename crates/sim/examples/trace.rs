//! Runs the bench's transitions once and prints solver counters and timings.
use membrane_core::GripperAction;
use membrane_core::InHandPose;
use membrane_core::math::{Pose3, Vector3};
use membrane_output::outln;
use membrane_scene::{GripperModel, ToolBuilder};
use membrane_sim::{InkedSurface, SimConfig, World};

fn run() -> anyhow::Result<()> {
    for (w0, w1) in [(0.032, 0.034), (0.025, 0.027)] {
        let mut world = World::new(SimConfig::soft_bubble()?, GripperModel::load_default()?, 1)?;
        world.set_surface(Some(InkedSurface::load("whiteboard")?));
        let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01)
            .mass_kg(0.015)
            .build()?;
        let x = Pose3::translation(0.0, 0.0, 0.066)
            * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
        world.grasp(marker, x, w0, InHandPose::default())?;
        world.execute(GripperAction::new(w0, 0.0, 0.003, 0.0))?;
        let t = std::time::Instant::now();
        world.execute(GripperAction::new(w1, 0.010, 0.002, 1.0f64.to_radians()))?;
        let gt = world.ground_truth();
        outln!(
            "width {w0}: {:?} {:?} env {:?} theta {:?}",
            t.elapsed(),
            world.solver_counters(),
            gt.env_force_world_n.as_slice(),
            gt.in_hand.map(|q| q.theta_rad)
        );
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
