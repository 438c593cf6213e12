//! Runs the bench's transition and prints solver counters and timings.
use membrane_scene::GripperModel;
use membrane_sensors::GripperAction;
use membrane_sensors::math::{Pose3, Vector3};
use membrane_sim::{InHandPose, SimConfig, Surface, World, tools};

fn main() -> anyhow::Result<()> {
    let mut world = World::new(SimConfig::soft_bubble(), GripperModel::soft_bubble(), 1)?;
    world.set_surface(Some(Surface::whiteboard(0.0)));
    let marker = tools::marker("marker", 0.13, 0.007, 0.01);
    let x =
        Pose3::translation(0.0, 0.0, 0.066) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    world.grasp(marker, x, 0.025, InHandPose::default())?;
    world.execute(GripperAction::new(0.025, 0.0, 0.003, 0.0))?;
    println!(
        "{:?} {:?}",
        world.solver_counters(),
        world.ground_truth().env_force_world_n.as_slice()
    );
    for i in 0..4 {
        let t = std::time::Instant::now();
        let s = if i % 2 == 0 { 1.0 } else { -1.0 };
        world.execute(GripperAction::new(
            0.027 - 0.002 * (i % 2) as f64,
            s * 0.010,
            0.002 * s,
            s * 1.0f64.to_radians(),
        ))?;
        println!(
            "{:?} {:?} {:?} {:?}",
            t.elapsed(),
            world.solver_counters(),
            world.ground_truth().env_force_world_n.as_slice(),
            world.ground_truth().in_hand
        );
    }
    Ok(())
}
