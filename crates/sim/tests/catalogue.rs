//! The simulator with the scene's URDF catalogue and gripper.

use membrane_core::GripperAction;
use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::math::{Pose3, Vector3};
use membrane_scene::{Catalogue, GripperModel, ToolKind};
use membrane_sim::{SimConfig, World};

#[test]
fn every_catalogue_tool_can_be_grasped_held_and_rendered() {
    let catalogue = Catalogue::load_default().unwrap();
    let gripper = GripperModel::load_default().unwrap();
    assert!(catalogue.tools().len() >= 16);
    let down =
        Pose3::translation(0.0, 0.0, 0.5) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    for tool in catalogue.tools() {
        let mut world = World::new(SimConfig::soft_bubble().unwrap(), gripper.clone(), 3).unwrap();
        let width = 0.035;
        world
            .grasp(tool.clone(), down, width, InHandPose::default())
            .unwrap_or_else(|e| panic!("{}: {e}", tool.name));
        world
            .execute(GripperAction::new(width, 0.0, 0.0, 0.0))
            .unwrap();
        let gt = world.ground_truth();
        assert!(!gt.dropped, "{} dropped", tool.name);
        assert!(gt.grip_n[0] > 0.5, "{}: {:?}", tool.name, gt.grip_n);
        let frame = world.render(Side::Left, false);
        let rest = world.renderer(Side::Left).rest_depth();
        let imprint = rest
            .iter()
            .zip(&frame.depth_m)
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(a, b)| a - b)
            .fold(0.0f32, f32::max);
        assert!(imprint > 1e-3, "{}: imprint {imprint}", tool.name);
        if tool.kind == ToolKind::Marker {
            assert!(tool.marker.is_some(), "{}", tool.name);
        }
    }
}
