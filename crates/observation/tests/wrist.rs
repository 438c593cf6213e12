//! The wrist's torque model (`membrane_observation::wrist`) against the simulator: with the
//! sensor zeroed above the table, the true in-hand pose explains the torque about the grasp
//! axis in free air and pressed onto the table, and the pose turned end for end does not where
//! the tool's mass lies off the grasp.

use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_core::{GripperAction, InHandPose};
use membrane_observation::{
    BiasReference, ObservationConfig, Plane, ToolSurface, WristModel, WristReading,
};
use membrane_scene::{Catalogue, GripperModel};
use membrane_sim::{InkedSurface, SimConfig, World};
use std::f64::consts::PI;

/// Torque residuals (truth, turned end for end) over a press-and-turn sequence of `name`, with
/// the noise-free wrist load, compensated for the hand's weight as the rig does; states where
/// the fingers touch the table (which the model leaves out) are skipped.
fn residuals(name: &str) -> Vec<(f64, f64, bool)> {
    let tool = Catalogue::load_default()
        .unwrap()
        .tool(name)
        .unwrap()
        .clone();
    let gripper = GripperModel::load_default().unwrap();
    let surface = ToolSurface::from_tool(&tool, &ObservationConfig::default().surface).unwrap();
    let mut world = World::new(SimConfig::soft_bubble().unwrap(), gripper.clone(), 7).unwrap();
    world.set_surface(Some(InkedSurface::load("table").unwrap()));
    let width = 0.030;
    let tilt = Pose3::rotation(Vector3::x() * (PI + 0.6));
    world
        .grasp(
            tool.clone(),
            Pose3::translation(0.0, 0.0, 0.4) * tilt,
            width,
            InHandPose::new(0.0, 0.0, 20f64.to_radians()),
        )
        .unwrap();
    world
        .execute(GripperAction::new(width, 0.0, 0.0, 0.0))
        .unwrap();
    // Just above the table, as the tasks' start does, and zeroed there.
    let x_world_tool = world.ground_truth().x_world_tool.unwrap();
    let lowest = tool
        .points_tool
        .iter()
        .map(|p| (x_world_tool * p).z)
        .fold(f64::INFINITY, f64::min);
    let mut x = world.x_world_grasp_command();
    x.translation.vector.z -= lowest - 0.003;
    world.teleport(x);
    world
        .execute(GripperAction::new(width, 0.0, 0.0, 0.0))
        .unwrap();
    world.bias_ft();
    let at_bias = world.true_wrench();
    let gt = world.ground_truth();
    let bias = BiasReference {
        x_world_grasp: gt.x_world_grasp,
        x_grasp_tool: gt.in_hand.unwrap().to_pose(),
    };
    let payload = gripper.payload();
    let hand_at_bias = payload.gravity_wrench_ft(&gt.x_world_grasp);
    let table = Plane::new(Point3::origin(), Vector3::z()).unwrap();
    let mut out = Vec::new();
    for (dy, dz, dphi) in [
        (0.0, 0.0, 0.0),
        (0.0, 0.005, 0.0),
        (0.0, 0.004, 0.0),
        (0.01, 0.004, 0.2),
        (-0.01, 0.004, -0.3),
        (0.0, -0.02, 0.0),
        (0.01, 0.0, 0.4),
    ] {
        world
            .execute(GripperAction::new(width, dy, dz, dphi))
            .unwrap();
        let gt = world.ground_truth();
        if gt.hand_env_force_world_n.norm() > 0.0 {
            continue;
        }
        let wrench = world.true_wrench()
            - at_bias
            - (payload.gravity_wrench_ft(&gt.x_world_grasp) - hand_at_bias);
        let reading = WristReading {
            x_world_grasp: gt.x_world_grasp,
            bias,
        };
        let model = WristModel::new(
            &reading,
            &wrench,
            &gripper.x_grasp_ft,
            tool.mass_kg,
            tool.com_tool,
        )
        .unwrap();
        let plane = table.transformed(&gt.x_world_grasp.inverse());
        let error = |x: &Pose3| {
            let predicted = model.predicted_torque_nm(&surface, x, Some(&plane), 0.01, 0.26);
            (model.measured_torque_nm() - predicted).abs()
        };
        let truth = gt.in_hand.unwrap().to_pose();
        let turned = Pose3::rotation(Vector3::x() * PI) * truth;
        out.push((
            error(&truth),
            error(&turned),
            gt.env_contact_world.is_some(),
        ));
    }
    out
}

#[test]
fn the_true_pose_explains_the_wrist_torque_and_the_pose_turned_end_for_end_does_not() {
    for name in ["spatula_metal", "wrench", "spatula_wood", "brush"] {
        let r = residuals(name);
        assert!(
            r.len() >= 5,
            "{name}: {} states without the fingers on the table",
            r.len()
        );
        assert!(
            r.iter().any(|s| s.2) && r.iter().any(|s| !s.2),
            "{name}: states in and out of contact"
        );
        for (truth, _, contact) in &r {
            // The model is the simulator's mechanics, exact but for two things: the penalty
            // contact's compliance (the tool sinks a fraction of a millimetre into the table)
            // and a free tool within reach of the table, which the model slides onto it (by
            // at most 10 mm: its weight times that, 3 mm of the spatula's).
            assert!(
                *truth < 5e-3,
                "{name}: the truth misses the torque by {truth} N m (contact {contact})"
            );
        }
        if matches!(name, "spatula_metal" | "wrench") {
            // Their centre of mass lies 18-21 mm along the axis from the grasp: turned end
            // for end, the weight's moment changes side.
            let apart = r.iter().filter(|s| s.1 > 0.01).count();
            assert!(
                apart * 4 >= r.len() * 3,
                "{name}: the turned pose misses by over 0.01 N m in only {apart} of {} states: {r:?}",
                r.len()
            );
        }
    }
}
