//! Issue 26: is the in-hand mechanics' state beyond the pose hidden from the sensors? The grasp
//! holds the tool by elasto-plastic anchors (`membrane_sim::mechanics::GraspAnchor`), but the
//! return mapping keeps them where the membranes' loads are their elastic forces, and the wrist
//! reads those loads. So the anchors follow from the pose, the grasp's stiffness and the wrist
//! load: two states that agree on those hold the same anchors, and (the world being
//! deterministic and smooth, `examples/action_smoothness.rs`) give the same next state.
//! The second test checks that last claim directly: two histories to the same command whose
//! states read the same give the same next state.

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

/// `name` from the catalogue fed at 30 deg at the width that squeezes each membrane 8 mm into
/// it, the hand facing down, pressed onto the table (world seed `seed`).
fn pressed_on_table(catalogue: &Catalogue, gripper: &GripperModel, name: &str, seed: u64) -> World {
    let tool = catalogue.tool(name).unwrap().clone();
    let width = width_for_squeeze(gripper, tool.radius_m, 0.008).clamp(0.005, 0.040);
    let mut world = World::new(SimConfig::soft_bubble().unwrap(), gripper.clone(), seed).unwrap();
    world.set_surface(Some(InkedSurface::load("table").unwrap()));
    let down = Pose3::translation(0.0, 0.0, 0.4) * Pose3::rotation(Vector3::x() * PI);
    world
        .grasp(
            tool,
            down,
            width,
            InHandPose::new(0.0, 0.0, 30f64.to_radians()),
        )
        .unwrap();
    world.press_onto_surface(1.0, 0.003, 0.001, 12).unwrap();
    world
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
        let radius = catalogue.tool(name).unwrap().radius_m;
        let mut world = pressed_on_table(&catalogue, &gripper, name, 7);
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

/// What the sensors read in the world's state now: the true in-hand pose (what the imprint
/// shows: the membranes are solved at the pose and the width), the noise-free wrist wrench,
/// the hand's true pose (the arm's encoders; it lags the command under load) and the width;
/// and the commanded hand pose.
struct Readings {
    q: InHandPose,
    wrench: [f64; 6],
    hand: Pose3,
    command: Pose3,
    width_m: f64,
}

fn readings(world: &World) -> Readings {
    let gt = world.ground_truth();
    Readings {
        q: gt.in_hand.expect("a held tool"),
        wrench: world.true_wrench().to_vector6().into(),
        hand: gt.x_world_grasp,
        command: gt.x_world_grasp_command,
        width_m: world.width_m(),
    }
}

/// `a - b` wrapped into (-pi, pi], absolute, degrees.
fn angle_gap_deg(a: f64, b: f64) -> f64 {
    ((a - b + PI).rem_euclid(2.0 * PI) - PI).abs().to_degrees()
}

#[test]
fn two_states_that_read_the_same_give_the_same_next_state() {
    // Two histories to the same hand pose and width: one action, or the same displacement in
    // two actions with a detour (further along, then back). Where the histories leave every
    // reading within the sensors' resolution (F/T noise 0.05 N, 5 mN m; 0.2 mm and 0.2 deg of
    // in-hand and of hand pose, well under the estimate's error), a common next action must give next
    // states within the world's response to a nudge no sensor could see: 1 mm and 1 deg of
    // action move the turn by at most 1.6 deg (`examples/action_smoothness.rs`, 146 states),
    // so 1.6 deg and 1 mm. Histories that leave the readings apart (the tool slid in the hand
    // or on the table during the detour) are counted, not judged: the sensors tell them apart.
    let catalogue = Catalogue::load_default().unwrap();
    let gripper = GripperModel::load_default().unwrap();
    let tools = [
        "brush",
        "rod_aluminium",
        "spatula_metal",
        "spatula_wood",
        "wrench",
        "screwdriver",
    ];
    // (squeeze, dy, dz, dphi) of the shared action; the detour adds and then takes back
    // (ddy, ddz, ddphi); then the common next action.
    let cases = [
        (
            (0.007, 0.010, 0.004, 0.15),
            (0.010, 0.004, 0.10),
            (0.007, -0.015, 0.004, 0.20),
        ),
        (
            (0.008, -0.015, 0.006, -0.20),
            (-0.010, 0.003, -0.10),
            (0.008, 0.010, -0.003, 0.25),
        ),
        (
            (0.006, 0.005, -0.004, 0.10),
            (0.008, -0.004, 0.15),
            (0.006, 0.020, 0.005, -0.20),
        ),
        (
            (0.009, 0.000, 0.008, 0.00),
            (0.005, 0.000, 0.05),
            (0.009, -0.010, 0.004, 0.15),
        ),
        (
            (0.007, 0.012, 0.000, -0.10),
            (0.000, 0.005, 0.00),
            (0.007, 0.000, 0.006, 0.10),
        ),
        (
            (0.010, -0.008, -0.002, 0.05),
            (0.004, 0.002, -0.05),
            (0.010, 0.015, 0.002, -0.10),
        ),
    ];
    let (mut same, mut apart) = (0, 0);
    let (mut worst_turn_deg, mut worst_slide_m) = (0.0f64, 0.0f64);
    for name in tools {
        let radius = catalogue.tool(name).unwrap().radius_m;
        let width = |squeeze: f64| width_for_squeeze(&gripper, radius, squeeze).clamp(0.005, 0.040);
        let start = pressed_on_table(&catalogue, &gripper, name, 11);
        for ((s, dy, dz, dphi), (ddy, ddz, ddphi), (s2, ny, nz, nphi)) in cases {
            let w = width(s);
            let mut a = start.clone();
            let direct = a.execute(GripperAction::new(w, dy, dz, dphi)).unwrap();
            let mut b = start.clone();
            let out = b
                .execute(GripperAction::new(w, dy + ddy, dz + ddz, dphi + ddphi))
                .unwrap();
            let back = b
                .execute(GripperAction::new(w, -ddy, -ddz, -ddphi))
                .unwrap();
            if direct.failed || out.failed || back.failed || a.dropped() || b.dropped() {
                continue;
            }
            let (ra, rb) = (readings(&a), readings(&b));
            // The same hand pose and width by construction (the action frame does not turn
            // with the wrist's turn about the grasp axis).
            let command_gap =
                (ra.command.translation.vector - rb.command.translation.vector).norm();
            assert!(
                command_gap < 1e-9 && ra.command.rotation.angle_to(&rb.command.rotation) < 1e-9,
                "{name}: the two histories end at other commands ({command_gap} m)"
            );
            let hand_gap_m = (ra.hand.translation.vector - rb.hand.translation.vector).norm();
            let hand_turn_gap = ra.hand.rotation.angle_to(&rb.hand.rotation).to_degrees();
            assert!((ra.width_m - rb.width_m).abs() < 1e-12);
            let force_gap = (0..3)
                .map(|i| (ra.wrench[i] - rb.wrench[i]).abs())
                .fold(0.0, f64::max);
            let torque_gap = (3..6)
                .map(|i| (ra.wrench[i] - rb.wrench[i]).abs())
                .fold(0.0, f64::max);
            let pose_gap_m = (ra.q.y_m - rb.q.y_m).hypot(ra.q.z_m - rb.q.z_m);
            let angle_gap = angle_gap_deg(ra.q.theta_rad, rb.q.theta_rad);
            let reads_same = force_gap < 0.05
                && torque_gap < 0.005
                && pose_gap_m < 2e-4
                && angle_gap < 0.2
                && hand_gap_m < 2e-4
                && hand_turn_gap < 0.2;
            eprintln!(
                "{name}: readings apart by force {force_gap:.3} N, torque {torque_gap:.4} N m, \
                 in-hand {:.3} mm / {angle_gap:.3} deg, hand {:.3} mm / {hand_turn_gap:.3} deg",
                1e3 * pose_gap_m,
                1e3 * hand_gap_m
            );
            if !reads_same {
                apart += 1;
                continue;
            }
            let next = GripperAction::new(width(s2), ny, nz, nphi);
            let (na, nb) = (a.execute(next).unwrap(), b.execute(next).unwrap());
            if na.failed || nb.failed || a.dropped() || b.dropped() {
                continue;
            }
            let (qa, qb) = (readings(&a).q, readings(&b).q);
            let turn_gap = angle_gap_deg(qa.theta_rad, qb.theta_rad);
            let slide_gap_m = (qa.y_m - qb.y_m).hypot(qa.z_m - qb.z_m);
            assert!(
                turn_gap <= 1.6 && slide_gap_m <= 1e-3,
                "{name}: the same readings (force {force_gap:.3} N, torque {torque_gap:.4} N m, \
                 pose {:.2} mm / {angle_gap:.3} deg apart) gave next states {turn_gap:.2} deg and \
                 {:.2} mm apart",
                1e3 * pose_gap_m,
                1e3 * slide_gap_m
            );
            worst_turn_deg = worst_turn_deg.max(turn_gap);
            worst_slide_m = worst_slide_m.max(slide_gap_m);
            same += 1;
        }
    }
    eprintln!(
        "{same} pairs read the same and were compared (next states at most {worst_turn_deg:.4} \
         deg and {:.4} mm apart), {apart} read apart",
        1e3 * worst_slide_m
    );
    // Most histories leave the readings within resolution: the comparison is not vacuous.
    assert!(same >= 9, "{same} pairs compared ({apart} read apart)");
}
