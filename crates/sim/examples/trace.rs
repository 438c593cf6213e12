//! Debug trace of the force balance.
use membrane_scene::GripperModel;
use membrane_sensors::GripperAction;
use membrane_sensors::math::{Pose3, Vector3};
use membrane_sim::{InHandPose, SimConfig, Surface, World, tools};

fn main() -> anyhow::Result<()> {
    let mut world = World::new(SimConfig::soft_bubble(), GripperModel::soft_bubble(), 4)?;
    let tool = tools::capsule_tool("probe", 0.14, 0.007, 0.05);
    world.set_surface(Some(Surface::table(0.0)));
    let x =
        Pose3::translation(0.0, 0.0, 0.0605) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    world.grasp(tool, x, 0.03, InHandPose::new(0.0, -0.01, 0.0))?;
    for a in [(0.0, 0.0), (0.0, 0.004), (0.003, 0.0), (0.003, 0.0)] {
        world.execute(GripperAction::new(0.03, a.0, a.1, 0.0))?;
        let gt = world.ground_truth();
        let w = world.true_wrench();
        let x_world_ft = gt.x_world_grasp * world.gripper().x_grasp_ft;
        println!(
            "env {:?} load {:?}",
            gt.env_force_world_n.as_slice(),
            (x_world_ft.rotation * w.force_n).as_slice()
        );
    }
    Ok(())
}
