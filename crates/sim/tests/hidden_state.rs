//! Issue 26: is the in-hand mechanics' state beyond the pose hidden from the sensors? The grasp
//! holds the tool by elasto-plastic anchors (`membrane_sim::mechanics::GraspAnchor`), but the
//! return mapping keeps them where the membranes' loads are their elastic forces, and the wrist
//! reads those loads. So the anchors follow from the pose, the grasp's stiffness and the wrist
//! load: two states that agree on those hold the same anchors, and (the world being
//! deterministic and smooth, `examples/action_smoothness.rs`) give the same next state.

use membrane_core::GRAVITY_M_PER_S2;
use membrane_core::GripperAction;
use membrane_core::InHandPose;
use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_scene::{Catalogue, GripperModel};
use membrane_sim::mechanics::rot2;
use membrane_sim::{InkedSurface, SimConfig, World};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// The commanded width that presses each membrane `squeeze_m` into a tool of grasp radius `r_m`.
fn width_for_squeeze(gripper: &GripperModel, r_m: f64, squeeze_m: f64) -> f64 {
    (2.0 * r_m - 2.0 * squeeze_m - gripper.apex_gap_at_zero_width_m) / gripper.apex_gap_per_width
}

/// The anchors against the loads, and the wrist against the loads, in the world's state now.
/// Returns whether the tool touched the table.
fn check_state(world: &World, what: &str) -> bool {
    let gt = world.ground_truth();
    let (Some(q), Some(h)) = (gt.in_hand, gt.hidden) else {
        panic!("{what}: no tool held");
    };
    let [k_s, k_r] = h.grasp_stiffness.expect("a solved grasp has a stiffness");
    let [f_y, f_z, tau] = h.membrane_force_g;
    // Where the anchor point sits in the grasp frame: the membranes' shear is -k_s times it.
    let m = rot2(q.theta_rad, Vector2::from(h.anchor_tool_m));
    let e = [q.y_m + m[0], q.z_m + m[1]];
    let scale = 1.0 + f_y.hypot(f_z);
    assert!(
        (f_y + k_s * e[0]).abs() < 1e-9 * scale && (f_z + k_s * e[1]).abs() < 1e-9 * scale,
        "{what}: shear ({f_y}, {f_z}) N against -k_s e = ({}, {})",
        -k_s * e[0],
        -k_s * e[1]
    );
    assert!(
        (tau + k_r * (q.theta_rad - h.anchor_theta_rad)).abs() < 1e-9 * (1.0 + tau.abs()),
        "{what}: torque {tau} N m against -k_r (theta - theta_a)"
    );
    // The wrist: its noise-free load less the hand's weight is the membranes' reaction, a force
    // -f at the anchor point and a torque -tau, plus any push of the table on the fingers.
    let x_world_grasp = gt.x_world_grasp;
    let x_world_ft = x_world_grasp * world.gripper().x_grasp_ft;
    let w = world.true_wrench();
    let hand_w = Vector3::new(0.0, 0.0, -world.config().ft.hand_mass_kg * GRAVITY_M_PER_S2);
    let hand_com_w = x_world_grasp * Point3::from(world.gripper().hand_com_grasp_m);
    let origin_w = x_world_grasp.translation.vector;
    let f_w = x_world_ft.rotation * w.force_n - hand_w - gt.hand_env_force_world_n;
    let t_w = x_world_ft.rotation * w.torque_nm
        + (x_world_ft.translation.vector - origin_w).cross(&(x_world_ft.rotation * w.force_n))
        - (hand_com_w.coords - origin_w).cross(&hand_w);
    let f_g = x_world_grasp.rotation.inverse() * f_w;
    let t_g = x_world_grasp.rotation.inverse() * t_w;
    let reaction_torque = -(tau + e[0] * f_z - e[1] * f_y);
    let no_hand_contact = gt.hand_env_force_world_n.norm() == 0.0;
    assert!(
        (f_g.y + f_y).abs() < 1e-6 && (f_g.z + f_z).abs() < 1e-6 && f_g.x.abs() < 1e-6,
        "{what}: wrist force in the grasp frame {f_g:?} against the shear ({f_y}, {f_z})"
    );
    if no_hand_contact {
        assert!(
            (t_g.x - reaction_torque).abs() < 1e-7,
            "{what}: wrist torque about the grasp axis {} against {reaction_torque}",
            t_g.x
        );
    }
    gt.env_contact_world.is_some()
}

#[test]
fn the_grasp_anchors_are_the_loads_the_wrist_reads_for_every_pivoting_tool() {
    // The shipped pivoting tools (train and test), fed at 30 deg, pressed onto the table, then
    // five actions at widths that grip each (2-8 mm of squeeze), pushing, dragging and turning.
    let catalogue = Catalogue::load_default().unwrap();
    let gripper = GripperModel::load_default().unwrap();
    let tools = [
        "brush",
        "rod_aluminium",
        "spatula_metal",
        "spatula_wood",
        "wrench",
        "rod_hex_wood",
        "screwdriver",
        "spatula_silicone",
    ];
    let actions = [
        (0.006, 0.010, 0.006, 0.15),
        (0.003, -0.020, 0.004, -0.20),
        (0.008, 0.030, -0.002, 0.30),
        (0.004, -0.010, 0.010, 0.10),
        (0.002, 0.015, -0.012, -0.25),
    ];
    let (mut states, mut in_contact) = (0, 0);
    for name in tools {
        let tool = catalogue.tool(name).unwrap().clone();
        let mut world = World::new(SimConfig::soft_bubble().unwrap(), gripper.clone(), 7).unwrap();
        world.set_surface(Some(InkedSurface::load("table").unwrap()));
        let down = Pose3::translation(0.0, 0.0, 0.4) * Pose3::rotation(Vector3::x() * PI);
        let radius = tool.radius_m;
        world
            .grasp(
                tool,
                down,
                width_for_squeeze(&gripper, radius, 0.008).clamp(0.005, 0.040),
                InHandPose::new(0.0, 0.0, 30f64.to_radians()),
            )
            .unwrap();
        world.press_onto_surface(1.0, 0.003, 0.001, 12).unwrap();
        check_state(&world, &format!("{name} pressed"));
        for (k, (squeeze, dy, dz, dphi)) in actions.into_iter().enumerate() {
            // Within the paper's 5-40 mm.
            let width = width_for_squeeze(&gripper, radius, squeeze).clamp(0.005, 0.040);
            world
                .execute(GripperAction::new(width, dy, dz, dphi))
                .unwrap();
            if world.dropped() {
                break;
            }
            states += 1;
            in_contact += usize::from(check_state(&world, &format!("{name} action {k}")));
        }
    }
    // The sequences reach the table and leave it: both kinds of state were checked.
    assert!(states >= 30, "{states} states checked");
    assert!(
        in_contact >= 15 && in_contact < states,
        "{in_contact} of {states} in contact"
    );
}
