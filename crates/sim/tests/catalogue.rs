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
        let mut world = World::new(SimConfig::soft_bubble(), gripper.clone(), 3).unwrap();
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

#[test]
fn scene_surfaces_convert_to_sim_surfaces() {
    for name in ["whiteboard", "table"] {
        let scene = membrane_scene::Surface::load(name).unwrap();
        let sim = membrane_sim::Surface::from_scene(&scene);
        assert_eq!(sim.name, scene.name);
        assert_eq!(sim.size_m, scene.extent_m);
        // The sim's plane is its frame's z = 0 with normal +z, the scene's likewise.
        let normal = sim.x_world_surface.rotation * Vector3::z();
        assert!((normal - scene.normal_world).norm() < 1e-12);
        let p = sim.x_world_surface.translation.vector.into();
        assert!(scene.height_m(&p).abs() < 1e-12);
    }
    let board = membrane_scene::Surface::load("whiteboard").unwrap();
    let mut extent = board.extent_m;
    extent.sort_by(f64::total_cmp);
    assert_eq!(extent, [0.56, 0.86]);
}
