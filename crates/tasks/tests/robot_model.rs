//! The robot action model against the simulator with a stiff impedance.

use membrane_core::math::{Pose3, Vector3};
use membrane_core::{GripperAction, InHandPose, Robot, RobotLimits};
use membrane_scene::{Catalogue, GripperModel};
use membrane_sim::{Oracle, SimConfig, World};
use membrane_tasks::robot_model::next_grasp_pose;

fn close(a: &Pose3, b: &Pose3) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

#[test]
fn action_model_matches_a_stiff_simulated_robot() {
    let mut config = SimConfig::soft_bubble().unwrap();
    config.robot.stiffness_y_n_per_m = 4.0e7;
    config.robot.stiffness_z_n_per_m = 2.0e7;
    config.robot.stiffness_phi_nm_per_rad = 2.0e6;
    let mut world = World::new(config, GripperModel::load_default().unwrap(), 3).unwrap();
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("hex_marker")
        .unwrap()
        .clone();
    let start = Pose3::new(Vector3::new(0.1, -0.05, 0.3), Vector3::new(0.3, -0.2, 0.1));
    world
        .grasp(tool, start, 0.03, InHandPose::default())
        .unwrap();
    let oracle = Oracle::new(world);
    let mut robot = oracle.backend().robot(RobotLimits::reach(1.0).unwrap());
    let actions = [
        GripperAction::new(0.03, 0.01, 0.0, 0.0),
        GripperAction::new(0.03, 0.0, -0.015, 0.1),
        GripperAction::new(0.032, -0.02, 0.005, -0.3),
        GripperAction::new(0.03, 0.004, 0.004, 0.05),
    ];
    for a in actions {
        let before = robot.grasp_pose().unwrap();
        robot
            .execute(membrane_core::ActionBounds::new(a, a).unwrap().clamp(a))
            .unwrap();
        let after = robot.grasp_pose().unwrap();
        let predicted = next_grasp_pose(&before, &a);
        let (dt, dr) = close(&predicted, &after);
        assert!(dt < 2e-6 && dr < 2e-5, "action {a:?}: {dt} m, {dr} rad off");
        assert!(!oracle.world().unwrap().dropped());
    }
    // An empty hand follows the model exactly whatever the impedance: nothing loads it.
    let mut world = World::new(
        SimConfig::soft_bubble().unwrap(),
        GripperModel::load_default().unwrap(),
        3,
    )
    .unwrap();
    world.teleport(start);
    let before = world.x_world_grasp();
    let a = GripperAction::new(0.02, 0.01, -0.01, 0.2);
    world.execute(a).unwrap();
    let (dt, dr) = close(&next_grasp_pose(&before, &a), &world.x_world_grasp());
    assert!(
        dt < 1e-12 && dr < 1e-12,
        "an empty hand follows exactly: {dt} {dr}"
    );
}

#[test]
fn the_soft_impedance_lags_under_the_tools_weight() {
    // The shipped (soft) impedance with a tool in the hand: the hand sags under the tool's
    // weight, so the action model (an idealisation) is off by far more than the stiff robot's
    // tolerance above, and the hand ends below where the model puts it.
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("hex_marker")
        .unwrap()
        .clone();
    let mut world = World::new(
        SimConfig::soft_bubble().unwrap(),
        GripperModel::load_default().unwrap(),
        3,
    )
    .unwrap();
    let start = Pose3::new(Vector3::new(0.1, -0.05, 0.3), Vector3::new(0.3, -0.2, 0.1));
    world
        .grasp(tool, start, 0.03, InHandPose::default())
        .unwrap();
    let before = world.x_world_grasp();
    let a = GripperAction::new(0.03, 0.01, -0.01, 0.2);
    world.execute(a).unwrap();
    assert!(!world.dropped());
    let predicted = next_grasp_pose(&before, &a);
    let after = world.x_world_grasp();
    let (dt, _) = close(&predicted, &after);
    assert!(dt > 1e-5, "the soft hand follows the model to {dt} m");
    assert!(
        after.translation.vector.z < predicted.translation.vector.z,
        "the hand is not below the model's pose: {} vs {} m",
        after.translation.vector.z,
        predicted.translation.vector.z
    );
}
