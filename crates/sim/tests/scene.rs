//! The simulator's scene comes from `membrane-scene`: its surfaces are the URDF surfaces, and
//! tools built by the scene's builder behave as their geometry says.

use membrane_core::InHandPose;
use membrane_core::math::{Pose3, Vector3};
use membrane_scene::{GripperModel, ToolBuilder};
use membrane_sim::{InkedSurface, SimConfig, World};

#[test]
fn sim_surfaces_are_the_urdf_surfaces() {
    let marker = ToolBuilder::marker("m", 0.13, 0.007, 0.01)
        .friction_environment(0.4)
        .build()
        .unwrap();
    for (name, link, friction) in [
        ("whiteboard", "whiteboard", 0.30),
        ("table", "table_top", 0.50),
    ] {
        // The URDF read by urdf-rs, independently of membrane-scene.
        let path = membrane_scene::assets_dir().join(format!("urdf/surfaces/{name}.urdf"));
        let robot = urdf_rs::read_file(&path).unwrap();
        let link = robot.links.iter().find(|l| l.name == link).unwrap();
        let urdf_rs::Geometry::Box { size } = &link.collision[0].geometry else {
            panic!("{name}: not a box");
        };
        let top_z = robot.joints[0].origin.xyz.0[2] + size.0[2] / 2.0;

        let sim = InkedSurface::load(name).unwrap();
        assert_eq!(sim.scene.name, name);
        // The extents in the URDF's order: x along the surface frame's x.
        assert_eq!(sim.scene.extent_m, [size.0[0], size.0[1]], "{name}");
        assert_eq!(
            (sim.ink.width_px, sim.ink.height_px),
            (
                (size.0[0] * 1000.0).round() as usize,
                (size.0[1] * 1000.0).round() as usize
            )
        );
        let x = sim.x_world_surface();
        assert!((x.translation.vector - Vector3::new(0.0, 0.0, top_z)).norm() < 1e-12);
        assert!(x.rotation.angle() < 1e-12);
        // Friction: the surface's own, combined with the tool's by the geometric mean.
        assert_eq!(sim.scene.friction, friction);
        let mu = sim.friction_with(&marker);
        assert!(
            (mu - (friction * 0.4f64).sqrt()).abs() < 1e-15,
            "{name}: {mu}"
        );
        assert_eq!(
            sim,
            InkedSurface::from_scene(membrane_scene::Surface::load(name).unwrap())
        );
    }
}

#[test]
fn a_scene_built_marker_pressed_with_1_n_reaches_about_1_n_at_its_tip() {
    let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01)
        .mass_kg(0.015)
        .build()
        .unwrap();
    let tip_tool = marker.marker.unwrap().tip_tool;
    let gripper = GripperModel::load_default().unwrap();
    let mut world = World::new(SimConfig::soft_bubble().unwrap(), gripper, 1).unwrap();
    world.set_surface(Some(InkedSurface::load("whiteboard").unwrap()));
    let down =
        Pose3::translation(0.0, 0.0, 0.3) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    world
        .grasp(marker, down, 0.025, InHandPose::default())
        .unwrap();
    let force = world.press_onto_surface(1.0, 0.001, 0.0002, 40).unwrap();
    let gt = world.ground_truth();
    assert!(!gt.dropped);
    assert!((1.0..1.3).contains(&force), "{force} N");
    // The board touches the marker at its tip.
    let tip_world = gt.x_world_tool.unwrap() * tip_tool;
    let contact = gt.env_contact_world.unwrap();
    assert!(tip_world.z.abs() < 1e-3, "tip at {tip_world}");
    assert!(
        (contact - tip_world).norm() < 2e-3,
        "contact {contact} tip {tip_world}"
    );
}
