//! Debug trace of a tangential motion.
use membrane_scene::GripperModel;
use membrane_sensors::GripperAction;
use membrane_sensors::math::{Pose3, Vector3};
use membrane_sim::{InHandPose, SimConfig, Surface, World, tools};

fn main() -> anyhow::Result<()> {
    let mut world = World::new(SimConfig::soft_bubble(), GripperModel::soft_bubble(), 0)?;
    let mut tool = tools::capsule_tool("probe", 0.14, 0.007, 0.03);
    tool.friction_environment = 0.5;
    let lever = 0.06;
    let x = Pose3::translation(0.0, 0.0, lever - 0.003)
        * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    world.set_surface(Some(Surface::table(0.0)));
    world.grasp(tool, x, 0.035, InHandPose::new(0.0, lever - 0.07, 0.0))?;
    for i in 0..12 {
        let a = if i < 2 {
            GripperAction::new(0.035, 0.0, 0.0, 0.0)
        } else {
            GripperAction::new(0.035, 0.001, 0.0, 0.0)
        };
        world.execute(a)?;
        let gt = world.ground_truth();
        println!(
            "{i}: q {:?} F {:?} slipT {} slipR {} slide {} grasp {:?}",
            gt.in_hand,
            gt.env_force_world_n,
            gt.slip_translation,
            gt.slip_rotation,
            gt.env_sliding,
            gt.x_world_grasp.translation.vector
        );
    }
    Ok(())
}
