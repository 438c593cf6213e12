//! The observation model against the simulator's ground truth, in the tasks' regime: the
//! tool's end pressed onto the table (a reduced run of `examples/accuracy.rs`).

use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, Vector3, wrap_angle};
use membrane_core::processing::{CropWindow, Reference, crop, deformation};
use membrane_observation::{Deformation, ObservationConfig, ObservationInput, ObservationModel};
use membrane_observation::{Plane, RestSurface};
use membrane_scene::Catalogue;
use membrane_sim::{InkedSurface, SimConfig, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

#[test]
fn nominal_rest_surfaces_match_the_simulator() {
    let mut world = World::new(
        SimConfig::soft_bubble().unwrap(),
        membrane_scene::GripperModel::load_default().unwrap(),
        3,
    )
    .unwrap();
    let window = CropWindow::default();
    for side in Side::BOTH {
        let camera = window.camera_info(&world.renderer(side).info).unwrap();
        let nominal = RestSurface::nominal(world.gripper(), &camera).unwrap();
        let frame = world.render(side, false);
        let rendered = RestSurface::from_frame(
            &world.renderer(side).info,
            &frame,
            window.u0,
            window.v0,
            camera.width,
            camera.height,
        )
        .unwrap();
        let (mut both, mut nominal_only) = (0, 0);
        for v in 0..camera.height {
            for u in 0..camera.width {
                match (nominal.rest_depth_m(u, v), rendered.rest_depth_m(u, v)) {
                    (Some(a), Some(b)) => {
                        assert!((a - b).abs() < 1e-6, "({u}, {v}): {a} vs {b}");
                        both += 1;
                    }
                    (Some(_), None) => nominal_only += 1,
                    (None, Some(b)) => panic!("({u}, {v}): only the simulator sees {b}"),
                    (None, None) => {}
                }
            }
        }
        // The simulator also drops grazing rays near the rim.
        assert!(nominal_only * 20 < both, "{nominal_only} vs {both}");
    }
}

#[test]
fn in_contact_estimates_match_the_simulator_truth() {
    let catalogue = Catalogue::load_default().unwrap();
    let mut world = World::new(
        SimConfig::soft_bubble().unwrap(),
        membrane_scene::GripperModel::load_default().unwrap(),
        7,
    )
    .unwrap();
    let window = CropWindow::default();
    // References of the untouched membranes, as the robot takes them.
    let references = Side::BOTH.map(|side| {
        let frames: Vec<_> = (0..5)
            .map(|_| crop(&world.render(side, true), &window).unwrap())
            .collect();
        Reference::capture(&frames).unwrap()
    });
    let rest = Side::BOTH.map(|side| {
        let camera = window.camera_info(&world.renderer(side).info).unwrap();
        RestSurface::from_reference(&camera, &references[side.index()]).unwrap()
    });
    world.set_surface(Some(InkedSurface::load("table").unwrap()));
    let down = Pose3::translation(0.0, 0.0, 0.5) * Pose3::rotation(Vector3::x() * PI);
    let table = Plane::new(Point3::origin(), Vector3::z()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut theta_err_deg, mut position_err_mm) = (Vec::new(), Vec::new());
    let (mut dropped, mut slid) = (0, 0);
    for name in ["bullet_marker", "rod_aluminium", "screwdriver"] {
        let tool = catalogue.tool(name).unwrap();
        let model = ObservationModel::new(
            tool,
            world.gripper().clone(),
            rest.clone(),
            ObservationConfig::default(),
        )
        .unwrap();
        // Eight grasps per tool: with four, the median of ten errors sat at 2.31 deg on this
        // seed on the 2026-12-16 VM (passing on CI's machine before): too few to judge a
        // median against its 2 deg target. With eight, seeds 1-8 give 0.76-1.70 deg.
        for i in 0..8 {
            let q = InHandPose::new(
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.5..0.5),
            );
            let width = rng.random_range(0.02..0.035);
            world.grasp(tool.clone(), down, width, q).unwrap();
            let force = match world.press_onto_surface(4.0, 0.001, 0.001, 25) {
                Err(_) if world.dropped() => {
                    dropped += 1;
                    continue;
                }
                r => r.unwrap(),
            };
            // A tool that slides up in a loose grasp stops the force short of the target.
            if force <= 1.5 {
                slid += 1;
                world.release();
                continue;
            }
            let gt = world.ground_truth();
            let truth = gt.in_hand.unwrap();
            let maps = Side::BOTH.map(|side| {
                let frame = crop(&world.render(side, true), &window).unwrap();
                deformation(&references[side.index()], &frame).unwrap()
            });
            let input = ObservationInput {
                wrench_ft: world.read_ft().wrench,
                plane_grasp: Some(table.transformed(&gt.x_world_grasp.inverse())),
                ..ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), width)
            };
            let e = model.estimate(&input, i).unwrap();
            assert!(e.in_contact, "{name}: the table's push is seen");
            let (y, z, theta) = (e.planar.y_m, e.planar.z_m, e.planar.theta_rad);
            theta_err_deg.push(wrap_angle(theta - truth.theta_rad).abs().to_degrees());
            position_err_mm.push((y - truth.y_m).hypot(z - truth.z_m) * 1e3);
            world.release();
        }
    }
    assert!(dropped + slid <= 8, "{dropped} of 24 dropped, {slid} slid");
    theta_err_deg.sort_by(f64::total_cmp);
    position_err_mm.sort_by(f64::total_cmp);
    // The accuracy targets (median orientation <= 2 deg, position <= 2 mm) on round tools.
    let median = theta_err_deg.len() / 2;
    assert!(theta_err_deg[median] <= 2.0, "{theta_err_deg:?}");
    assert!(position_err_mm[median] <= 2.0, "{position_err_mm:?}");
}
