//! Physics checks of the simulator: calibration, balance, friction limits, equilibrium of
//! every reported state, validation of commands, contact of the hand with the surface.

use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::math::{Pose3, Vector3};
use membrane_core::{ActionBounds, DepthCamera, GripperAction, Robot, RobotLimits, WrenchSensor};
use membrane_scene::{GripperModel, ToolBuilder};
use membrane_sim::experiments::compare_sensors::{CompareConfig, run};
use membrane_sim::membrane::Membrane;
use membrane_sim::{ContactStats, InkedSurface, Oracle, SimConfig, World};
use std::f64::consts::{FRAC_PI_2, PI};

fn bubble_world(seed: u64) -> World {
    World::new(
        SimConfig::soft_bubble().unwrap(),
        GripperModel::load_default().unwrap(),
        seed,
    )
    .unwrap()
}

/// Commanded width that squeezes a tool of radius `r` by `squeeze` per bubble.
fn width_for_squeeze(r: f64, squeeze: f64) -> f64 {
    let g = GripperModel::load_default().unwrap();
    (2.0 * r - 2.0 * squeeze - g.apex_gap_at_zero_width_m) / g.apex_gap_per_width
}

/// The drawing task's action bounds, from `assets/config/tasks/drawing.toml`.
fn drawing_bounds() -> ActionBounds {
    #[derive(serde::Deserialize)]
    struct Task {
        action_bounds: ActionBounds,
    }
    let path = membrane_scene::assets_dir().join("config/tasks/drawing.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    toml::from_str::<Task>(&text).unwrap().action_bounds
}

fn fingertips_down(height: f64) -> Pose3 {
    Pose3::translation(0.0, 0.0, height) * Pose3::rotation(Vector3::x() * PI)
}

/// A membrane on a circular footprint of radius `r_m` (the shipped bubble's cap height and
/// parameters otherwise), on a grid of `spacing_m`, solved tightly.
fn circular_membrane(r_m: f64, spacing_m: f64, gas: bool) -> Membrane {
    let mut geometry = GripperModel::load_default().unwrap().bubble;
    geometry.semi_axis_long_m = r_m;
    geometry.semi_axis_short_m = r_m;
    let mut params = SimConfig::soft_bubble().unwrap().membrane;
    params.grid_spacing_m = spacing_m;
    params.max_sweeps = 40_000;
    params.tolerance_m = 1e-11;
    params.sor_omega = 1.95;
    if !gas {
        params.gas_volume_m3 = 0.0;
    }
    Membrane::new(&geometry, params)
}

/// Presses a flat circular punch of radius `a_m` into `m` to depth `depth_m` and solves.
fn punch(m: &mut Membrane, a_m: f64, depth_m: f64) -> ContactStats {
    for k in m.grid.interior.clone() {
        let (x, y) = m.grid.node_xy(k);
        if x.hypot(y) < a_m {
            m.obstacle_m[k] = depth_m;
        }
    }
    m.solve()
}

/// The closed form of a tensioned circular membrane (radius `r`, tension `t`, fixed rim) under
/// a flat punch (radius `a`, depth `d`) with a uniform gas pressure rise `dp` behind it:
/// outside the punch `T lap(w) = dp`, so `w = dp r^2 / 4T + A ln r + B` with `w(a) = d`,
/// `w(R) = 0`. Returns `(w(rho), punch force)`; the force is the membrane's pull at the
/// punch's edge plus the gas pressure over the punch.
fn punch_closed_form(r: f64, a: f64, d: f64, t: f64, dp: f64) -> (impl Fn(f64) -> f64, f64) {
    let q = dp / (4.0 * t);
    let big_a = (d - q * (a * a - r * r)) / (a / r).ln();
    let big_b = -q * r * r - big_a * r.ln();
    let w = move |rho: f64| q * rho * rho + big_a * rho.ln() + big_b;
    let slope_at_a = 2.0 * q * a + big_a / a;
    let force = -2.0 * PI * a * t * slope_at_a + dp * PI * a * a;
    (w, force)
}

/// The enclosed volume the punched membrane displaces, from the closed form, for a gas
/// pressure rise `dp` (trapezoidal quadrature over the annulus).
fn punch_volume(r: f64, a: f64, d: f64, t: f64, dp: f64) -> f64 {
    let (w, _) = punch_closed_form(r, a, d, t, dp);
    let n = 20_000;
    let h = (r - a) / n as f64;
    let annulus: f64 = (0..=n)
        .map(|i| {
            let rho = a + i as f64 * h;
            let weight = if i == 0 || i == n { 0.5 } else { 1.0 };
            weight * w(rho) * 2.0 * PI * rho * h
        })
        .sum();
    PI * a * a * d + annulus
}

/// Relative errors of the membrane solve against the flat punch's closed form on grids of 1,
/// 0.5 and 0.25 mm: punch force, gas pressure rise (0 without gas) and the deflection at 18 mm
/// from the centre (relative to the punch depth).
fn punch_errors(gas: bool) -> Vec<[f64; 3]> {
    let (r, a, d) = (0.03, 0.008, 0.003);
    [0.001, 0.0005, 0.00025]
        .into_iter()
        .map(|h| {
            let mut m = circular_membrane(r, h, gas);
            let p = *m.params();
            let s = punch(&mut m, a, d);
            let c = if gas {
                (p.atmospheric_pressure_pa + p.gauge_pressure_pa) / p.gas_volume_m3
            } else {
                0.0
            };
            let v0 = punch_volume(r, a, d, p.tension_n_per_m, 0.0);
            let v1 = punch_volume(r, a, d, p.tension_n_per_m, 1.0) - v0;
            let dp = c * v0 / (1.0 - c * v1);
            let (w, force) = punch_closed_form(r, a, d, p.tension_n_per_m, dp);
            let dp_error = if gas {
                ((s.gas_rise_pa - dp) / dp).abs()
            } else {
                assert_eq!(s.gas_rise_pa, 0.0);
                0.0
            };
            let w_error = (m.grid.interpolate(&m.deflection_m, 0.018, 0.0) - w(0.018)).abs() / d;
            [((s.grip_n - force) / force).abs(), dp_error, w_error]
        })
        .collect()
}

/// The errors shrink at first order with the grid (halving `h` at least 0.6 times smaller)
/// and are within 2.5 % on the finest.
fn assert_converges(errors: &[[f64; 3]], what: [&str; 3]) {
    for q in 0..3 {
        if what[q].is_empty() {
            continue;
        }
        for pair in errors.windows(2) {
            assert!(pair[1][q] < 0.6 * pair[0][q], "{}: {errors:?}", what[q]);
        }
        assert!(errors[2][q] < 0.025, "{}: {errors:?}", what[q]);
    }
}

#[test]
fn membrane_solve_converges_to_the_flat_punch_closed_form() {
    // No gas: a Laplace problem, F = 2 pi T d / ln(R / a).
    let (r, a, d, t) = (0.03, 0.008, 0.003, 77.0);
    let (_, force) = punch_closed_form(r, a, d, t, 0.0);
    assert!((force - 2.0 * PI * t * d / (r / a).ln()).abs() < 1e-9 * force);
    assert_converges(&punch_errors(false), ["force", "", "deflection"]);
}

#[test]
fn gas_pressure_rise_is_boyles_law_and_converges_to_the_closed_form() {
    let (r, a, d) = (0.03, 0.008, 0.003);
    let mut m = circular_membrane(r, 0.0005, true);
    let p = *m.params();
    let s = punch(&mut m, a, d);
    // Isothermal gas: p V = const, so dp = p_abs (V0 / (V0 - dV) - 1) = p_abs dV / V0 to
    // first order in dV / V0, with dV the volume the membrane displaces.
    let h2 = p.grid_spacing_m * p.grid_spacing_m;
    let dv: f64 = m
        .grid
        .interior
        .iter()
        .map(|&k| m.deflection_m[k] * h2)
        .sum();
    let p_abs = p.atmospheric_pressure_pa + p.gauge_pressure_pa;
    let boyle = p_abs * (p.gas_volume_m3 / (p.gas_volume_m3 - dv) - 1.0);
    assert!(dv > 0.0 && dv / p.gas_volume_m3 < 0.05, "{dv}");
    assert!(
        ((s.gas_rise_pa - boyle) / boyle).abs() < 1.5 * dv / p.gas_volume_m3,
        "{} Pa against Boyle's {boyle} Pa",
        s.gas_rise_pa
    );
    // The closed form with the gas: dp = c V(dp), c = p_abs / V0, V linear in dp.
    assert_converges(
        &punch_errors(true),
        ["force", "pressure rise", "deflection"],
    );
}

#[test]
fn calibration_targets_of_simulator_md() {
    // SIMULATOR.md: a firmly grasped marker imprints up to about 10-12 mm with the membrane
    // bulging out elsewhere by a few mm (the authors' data: +11.2 mm in, -5.9 mm out). A 14 mm
    // marker pressed in along the footprint's short axis.
    let mut last: Option<ContactStats> = None;
    for squeeze in [0.004, 0.008, 0.0112] {
        let mut world = bubble_world(1);
        let tool = ToolBuilder::cylinder("marker", 0.2, 0.007)
            .mass_kg(0.02)
            .build()
            .unwrap();
        let s = world.place_tool(
            tool,
            width_for_squeeze(0.007, squeeze),
            InHandPose::new(0.0, 0.0, FRAC_PI_2),
        )[0];
        assert!((s.max_inward_m - squeeze).abs() < 1e-4, "{s:?}");
        assert!(s.gas_rise_pa > 0.0 && s.grip_n > 0.0, "{s:?}");
        if let Some(prev) = last {
            // Firmer grasps press harder, over a wider patch, with more gas pressure.
            assert!(
                s.grip_n > prev.grip_n && s.patch_area_m2 > prev.patch_area_m2,
                "{s:?}"
            );
            assert!(s.gas_rise_pa > prev.gas_rise_pa && s.max_bulge_m < prev.max_bulge_m);
        }
        last = Some(s);
    }
    let firm = last.unwrap();
    assert!(
        (-0.008..=-0.0015).contains(&firm.max_bulge_m),
        "a few mm of bulge at 11.2 mm in: {firm:?}"
    );
    // "Tension carries load beyond the patch, the imprint is wider than the tool: the membrane
    // hugs it": the contact patch is wider than the 7 mm radius marker.
    assert!(firm.patch_radius_m > 0.007, "{firm:?}");
}

#[test]
fn no_penetration_and_imprint_matches_squeeze() {
    for squeeze in [0.004, 0.010] {
        let mut world = bubble_world(2);
        let tool = ToolBuilder::cylinder("marker", 0.14, 0.007)
            .mass_kg(0.02)
            .build()
            .unwrap();
        let stats = world.place_tool(
            tool,
            width_for_squeeze(0.007, squeeze),
            InHandPose::default(),
        );
        for s in stats {
            assert!(s.max_penetration_m < 1e-6, "{s:?}");
            assert!((s.max_inward_m - squeeze).abs() < 1e-4, "{s:?}");
        }
        // The rendered imprint (rest depth minus depth) peaks at the squeeze too.
        for side in Side::BOTH {
            let rest = world.renderer(side).rest_depth();
            let frame = world.render(side, false);
            let max = rest
                .iter()
                .zip(&frame.depth_m)
                .filter(|(a, b)| a.is_finite() && b.is_finite())
                .map(|(a, b)| f64::from(a - b))
                .fold(0.0, f64::max);
            assert!((max - squeeze).abs() < 5e-4, "{side:?} imprint {max}");
        }
    }
}

#[test]
fn undeformed_rendering_is_the_rest_shape() {
    let mut world = bubble_world(3);
    let g = world.gripper().bubble;
    for side in Side::BOTH {
        let frame = world.render(side, false);
        assert_eq!(frame.frame_id, side.camera_frame_id());
        let rest = world.renderer(side).rest_depth();
        for (a, b) in frame.depth_m.iter().zip(&rest) {
            assert!(a.is_nan() && b.is_nan() || (a - b).abs() < 1e-7);
        }
        // The principal point sees the apex.
        let c = frame.get(112, 85).unwrap();
        assert!(
            (f64::from(c) - (g.camera_depth_m + g.apex_height_m)).abs() < 2e-4,
            "{c}"
        );
        // Corners are outside the footprint: invalid.
        assert!(frame.get(0, 0).unwrap().is_nan());
        let valid = frame.valid_count();
        assert!(valid > 10_000 && valid < 224 * 171, "{valid}");
    }
}

#[test]
fn force_balance_at_equilibrium() {
    let mut world = bubble_world(4);
    let tool = ToolBuilder::capsule("probe", 0.14, 0.007)
        .mass_kg(0.05)
        .build()
        .unwrap();
    world.set_surface(Some(InkedSurface::load("table").unwrap()));
    world
        .grasp(
            tool,
            fingertips_down(0.0605),
            0.03,
            InHandPose::new(0.0, -0.01, 0.0),
        )
        .unwrap();
    // Press into the table and drag sideways.
    for a in [(0.0, 0.004), (0.003, 0.0), (0.003, 0.0)] {
        world
            .execute(GripperAction::new(0.03, a.0, a.1, 0.0))
            .unwrap();
    }
    let gt = world.ground_truth();
    assert!(gt.env_force_world_n.z > 0.5, "{gt:?}");
    // The load the tool passes to the hand (F/T minus the hand's weight) is the table's
    // reaction plus the tool's weight.
    let x_world_ft = gt.x_world_grasp * world.gripper().x_grasp_ft;
    let w = world.true_wrench();
    let hand = Vector3::new(0.0, 0.0, -world.config().ft.hand_mass_kg * 9.81);
    let load_w = x_world_ft.rotation * w.force_n - hand;
    let expected = gt.env_force_world_n + Vector3::new(0.0, 0.0, -0.05 * 9.81);
    assert!(
        (load_w - expected).norm() < 1e-4,
        "{:?} vs {:?}",
        load_w.as_slice(),
        expected.as_slice()
    );
    // The impedance carries that load: lag times stiffness.
    let lag = gt.x_world_grasp_command.inverse() * gt.x_world_grasp;
    let load_c = gt.x_world_grasp_command.rotation.inverse() * load_w;
    let k = world.config().robot;
    assert!((lag.translation.vector.z * k.stiffness_z_n_per_m - load_c.z).abs() < 1e-3);
    assert!((lag.translation.vector.y * k.stiffness_y_n_per_m - load_c.y).abs() < 1e-3);
    // The table is not penetrated beyond the penalty's compliance.
    let tool_w = gt.x_world_tool.unwrap();
    let tip = tool_w * membrane_core::math::Point3::new(0.0, 0.0, 0.07);
    assert!(
        tip.z > -gt.env_force_world_n.z / 1.0e5 * 2.0 - 1e-5,
        "{tip}"
    );
}

#[test]
fn press_onto_surface_reaches_the_force_from_just_above() {
    let mut world = bubble_world(6);
    let tool = ToolBuilder::capsule("probe", 0.14, 0.007)
        .mass_kg(0.05)
        .build()
        .unwrap();
    // Without a tool or a surface it refuses.
    assert!(world.press_onto_surface(3.0, 0.001, 0.001, 25).is_err());
    world
        .grasp(
            tool,
            fingertips_down(0.5),
            0.03,
            InHandPose::new(0.002, -0.004, 0.2),
        )
        .unwrap();
    assert!(world.press_onto_surface(3.0, 0.001, 0.001, 25).is_err());
    world.set_surface(Some(InkedSurface::load("table").unwrap()));
    let step = 0.0005;
    let force = world.press_onto_surface(3.0, 0.001, step, 50).unwrap();
    let gt = world.ground_truth();
    assert!(!gt.dropped);
    assert!((force - gt.env_force_world_n.z).abs() < 1e-9);
    // The robot's impedance is the softest element in series, so one step adds at most
    // k_z * step to the force: it lands within one step of the target.
    let k_z = world.config().robot.stiffness_z_n_per_m;
    assert!(force >= 3.0 && force < 3.0 + k_z * step, "{force} N");
    // Biased just above the table, the F/T reads the table's push (passed up to the wrist),
    // not the weight of hand and tool.
    let x_world_ft = gt.x_world_grasp * world.gripper().x_grasp_ft;
    let reading_w = x_world_ft.rotation * world.read_ft().wrench.force_n;
    assert!(
        (reading_w.z - force).abs() < 0.3,
        "{reading_w:?} vs {force} N"
    );
}

/// A tool held horizontally whose weight twists it about the grasp axis.
fn twist_world(mass_factor: f64) -> (World, f64, f64) {
    let mut cfg = SimConfig::soft_bubble().unwrap();
    // A stiff grasp keeps the elastic twist small (a few degrees), so the weight's torque
    // hardly changes as the tool turns.
    cfg.grasp.stiffness_scale = 20.0;
    let mut world = World::new(cfg, GripperModel::load_default().unwrap(), 5).unwrap();
    let lever = 0.05;
    // Grasp z horizontal (world -y), grasp y up.
    let x = Pose3::translation(0.0, 0.0, 0.5) * Pose3::rotation(Vector3::x() * FRAC_PI_2);
    let probe = ToolBuilder::cylinder("probe", 0.14, 0.007)
        .mass_kg(0.01)
        .build()
        .unwrap();
    let stats = world.place_tool(probe, 0.03, InHandPose::new(0.0, 0.0, 0.0));
    let grip: f64 = stats.iter().map(|s| s.grip_n).sum();
    let r_eff: f64 = stats
        .iter()
        .map(|s| s.torsion_radius_m * s.grip_n)
        .sum::<f64>()
        / grip;
    let capacity = 0.8 * grip * r_eff;
    let k_torsion: f64 = [Side::Left, Side::Right]
        .iter()
        .zip(&stats)
        .map(|(side, s)| world.membrane(*side).grasp_stiffness(s).1)
        .sum::<f64>()
        * world.config().grasp.stiffness_scale;
    let mass = mass_factor * capacity / (9.81 * lever);
    let mut tool = ToolBuilder::cylinder("probe", 0.14, 0.007)
        .mass_kg(mass)
        .build()
        .unwrap();
    tool.com_tool = membrane_core::math::Point3::new(0.0, 0.0, lever);
    world
        .grasp(tool, x, 0.03, InHandPose::new(0.0, 0.0, 0.0))
        .unwrap();
    (world, capacity, capacity / k_torsion)
}

#[test]
fn torsional_slip_exactly_above_the_patch_capacity() {
    // 3% below the capacity mu N r_eff (r_eff the pressure-weighted radius): the tool twists
    // elastically, by the torque over the membranes' torsional stiffness.
    let (mut below, cap, range) = twist_world(0.97);
    below
        .execute(GripperAction::new(0.03, 0.0, 0.0, 0.0))
        .unwrap();
    let gt = below.ground_truth();
    assert!(!gt.slip_rotation && !gt.dropped, "{gt:?}");
    let th = gt.in_hand.unwrap().theta_rad.abs();
    assert!(
        th < range && th > 0.8 * range,
        "elastic rotation {th} with capacity {cap}, elastic range {range}"
    );

    // 3% above: the patch slips and the tool pivots beyond the elastic range.
    let (mut above, _, range) = twist_world(1.03);
    above
        .execute(GripperAction::new(0.03, 0.0, 0.0, 0.0))
        .unwrap();
    let gt = above.ground_truth();
    let th = gt.in_hand.unwrap().theta_rad.abs();
    assert!(gt.slip_rotation || th > range, "{gt:?}");
    assert!(th > range, "theta {th}");
    assert!(!gt.slip_translation);
}

/// The tool of [`twist_world`] at `factor` of its torsional capacity with membrane friction
/// `mu`: its elastic in-hand rotation, radians.
fn elastic_twist(mu: f64, factor: f64) -> f64 {
    let (mut world, _, _) = twist_world(factor);
    let mut tool = world.tool().unwrap().clone();
    tool.friction_membrane = mu;
    let x = world.x_world_grasp();
    world.grasp(tool, x, 0.03, InHandPose::default()).unwrap();
    world
        .execute(GripperAction::new(0.03, 0.0, 0.0, 0.0))
        .unwrap();
    let gt = world.ground_truth();
    assert!(!gt.slip_rotation && !gt.dropped, "{gt:?}");
    gt.in_hand.unwrap().theta_rad.abs()
}

#[test]
fn friction_sets_where_sliding_starts_not_the_stiffness() {
    // The same torque (half the capacity at mu 0.8) twists the tool by the same angle whatever
    // the membrane friction, as long as it does not slide: stiffness comes from the membrane.
    let low = elastic_twist(0.6, 0.5);
    let high = elastic_twist(1.2, 0.5);
    assert!(low > 0.01, "{low}");
    assert!(
        (low - high).abs() < 0.02 * low,
        "mu 0.6: {low} rad, mu 1.2: {high} rad"
    );
}

#[test]
fn tightening_the_grasp_keeps_the_stored_twist() {
    // Twisted elastically by its weight, then squeezed harder: the new contact takes no load,
    // so the tool does not turn back.
    let (mut world, _, _) = twist_world(0.6);
    world
        .execute(GripperAction::new(0.03, 0.0, 0.0, 0.0))
        .unwrap();
    let before = world.ground_truth().in_hand.unwrap().theta_rad;
    let grip_before = world.ground_truth().grip_n[0];
    world
        .execute(GripperAction::new(0.036, 0.0, 0.0, 0.0))
        .unwrap();
    let gt = world.ground_truth();
    let after = gt.in_hand.unwrap().theta_rad;
    assert!(
        gt.grip_n[0] > 1.2 * grip_before,
        "{grip_before} -> {:?}",
        gt.grip_n
    );
    assert!(before.abs() > 0.01, "{before}");
    assert!(
        after.abs() > 0.97 * before.abs(),
        "twist {before} rad before squeezing, {after} rad after"
    );
}

#[test]
fn tool_drops_when_the_grip_is_lost() {
    let mut world = bubble_world(6);
    let tool = ToolBuilder::cylinder("marker", 0.14, 0.007)
        .mass_kg(0.02)
        .build()
        .unwrap();
    world
        .grasp(
            tool.clone(),
            fingertips_down(0.3),
            0.03,
            InHandPose::default(),
        )
        .unwrap();
    world
        .execute(GripperAction::new(0.03, 0.0, 0.0, 0.0))
        .unwrap();
    assert!(!world.dropped());
    // Opening the gripper releases it.
    world
        .execute(GripperAction::new(0.0, 0.0, 0.0, 0.0))
        .unwrap();
    assert!(world.dropped() && world.ground_truth().in_hand.is_none());
    assert_eq!(world.ground_truth().grip_n, [0.0, 0.0]);
    // A tool heavier than the friction capacity slides out.
    let mut heavy = tool;
    heavy.mass_kg = 5.0;
    world
        .grasp(heavy, fingertips_down(0.3), 0.02, InHandPose::default())
        .unwrap();
    world
        .execute(GripperAction::new(0.02, 0.0, 0.0, 0.0))
        .unwrap();
    assert!(world.dropped());
    // Too wide to touch the tool at all is an error, not a grasp.
    let err = world.grasp(
        ToolBuilder::cylinder("thin", 0.1, 0.002)
            .mass_kg(0.01)
            .build()
            .unwrap(),
        Pose3::identity(),
        0.0,
        InHandPose::default(),
    );
    assert!(err.is_err());
}

#[test]
fn same_seed_same_run_and_backend_handles() {
    let run_once = |seed: u64| {
        let mut world = bubble_world(seed);
        world.set_surface(Some(InkedSurface::load("whiteboard").unwrap()));
        let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01)
            .mass_kg(0.015)
            .build()
            .unwrap();
        world
            .grasp(
                marker,
                fingertips_down(0.066),
                0.025,
                InHandPose::new(0.0, 0.0, 0.0),
            )
            .unwrap();
        let oracle = Oracle::new(world);
        let backend = oracle.backend();
        let mut robot = backend.robot(RobotLimits::reach(2.0).unwrap());
        let bounds = drawing_bounds();
        let mut left = backend.camera(Side::Left).unwrap();
        let mut right = backend.camera(Side::Right).unwrap();
        let mut ft = backend.wrench_sensor();
        ft.bias().unwrap();
        let mut frames = Vec::new();
        let mut wrenches = Vec::new();
        for _ in 0..3 {
            robot
                .execute(bounds.clamp(GripperAction::new(0.025, 0.004, 0.002, 0.0)))
                .unwrap();
            frames.push(left.capture().unwrap());
            frames.push(right.capture().unwrap());
            wrenches.push(ft.read().unwrap());
        }
        assert_eq!(left.camera_info().frame_id, "pico_flexx_left_optical_frame");
        assert_eq!(frames[1].frame_id, "pico_flexx_right_optical_frame");
        assert_eq!(wrenches[0].frame_id, "ft_sensor");
        let ink = oracle.ink_mask().unwrap().unwrap().count();
        (frames, wrenches, ink)
    };
    let (fa, wa, ink_a) = run_once(11);
    let (fb, wb, ink_b) = run_once(11);
    let (fc, _, _) = run_once(12);
    let bits = |f: &[membrane_core::DepthFrame]| -> Vec<u32> {
        f.iter()
            .flat_map(|f| f.depth_m.iter().map(|d| d.to_bits()))
            .collect()
    };
    assert!(bits(&fa) == bits(&fb), "same seed, different frames");
    assert!(wa == wb, "same seed, different wrenches");
    assert_eq!(ink_a, ink_b);
    assert!(bits(&fa) != bits(&fc), "different seeds, same frames");
    // The marker pressed on the board and drew.
    assert!(ink_a > 5, "ink {ink_a}");
}

#[test]
fn depth_noise_is_one_percent_of_the_distance() {
    let mut world = bubble_world(13);
    let clean = world.render(Side::Left, false);
    let noisy = world.render(Side::Left, true);
    let (mut sum2, mut n) = (0.0, 0usize);
    for (c, d) in clean.depth_m.iter().zip(&noisy.depth_m) {
        if c.is_finite() && d.is_finite() {
            let rel = f64::from(d - c) / f64::from(*c);
            sum2 += rel * rel;
            n += 1;
        }
    }
    let sigma = (sum2 / n as f64).sqrt();
    // ~20000 valid pixels: the sample deviation is within 2% of the true 1%.
    assert!(n > 10_000, "{n}");
    assert!((sigma - 0.01).abs() < 0.0002, "relative noise {sigma}");
}

/// The `k`-th read of a sensor after a change of state draws the same noise however many
/// reads of other sensors, or extra reads of an unchanged world, came before: a reader at
/// another rate (the ROS 2 sim bridge) sees the frames a direct reader sees. Repeated reads of
/// an unchanged world still carry fresh noise (the references average them).
#[test]
fn sensor_noise_is_keyed_on_the_state_not_on_the_readers() {
    let bits = |f: &membrane_core::DepthFrame| -> Vec<u32> {
        f.depth_m.iter().map(|d| d.to_bits()).collect()
    };
    let step = GripperAction::new(0.025, 0.0, 0.0005, 0.0);
    let mut a = bubble_world(21);
    let mut b = bubble_world(21);
    // Reader b reads much more of the first state, in another order.
    let a0 = [a.render(Side::Left, true), a.render(Side::Left, true)];
    let fa = a.read_ft();
    for _ in 0..3 {
        b.read_ft();
        b.render(Side::Right, true);
    }
    let b0 = [b.render(Side::Left, true), b.render(Side::Left, true)];
    assert_eq!(bits(&a0[0]), bits(&b0[0]));
    assert_eq!(bits(&a0[1]), bits(&b0[1]));
    assert_ne!(
        bits(&a0[0]),
        bits(&a0[1]),
        "a repeated read must carry fresh noise"
    );
    assert_ne!(
        fa.wrench,
        b.read_ft().wrench,
        "b's fourth read is not a's first"
    );
    // After an action both restart at the first read of the new state.
    a.execute(step).unwrap();
    b.execute(step).unwrap();
    let (ra, rb) = (a.render_both(), b.render_both());
    assert_eq!(bits(&ra[0]), bits(&rb[0]));
    assert_eq!(bits(&ra[1]), bits(&rb[1]));
    let wa = a.read_ft().wrench;
    assert_eq!(wa, b.read_ft().wrench);
    // render_both draws what two renders draw.
    let mut c = bubble_world(21);
    c.execute(step).unwrap();
    assert_eq!(bits(&c.render(Side::Left, true)), bits(&ra[0]));
    assert_eq!(bits(&c.render(Side::Right, true)), bits(&ra[1]));
    // A bias on the mean of ten reads leaves the next read at the noise of one sample.
    c.bias_ft_averaged(membrane_core::BIAS_SAMPLES);
    let after = c.read_ft().wrench;
    assert!(after.force_n.norm() < 0.5, "{after:?}");
}

#[test]
fn sensor_comparison_observations_hold() {
    let report = run(&CompareConfig::reduced()).unwrap();
    for (claim, ok) in report.observations() {
        assert!(ok, "{claim}");
    }
    let json = serde_json::to_value(report.summary()).unwrap();
    for key in ["soft-bubble", "gelslim"] {
        for field in [
            "max_deformation_m",
            "tool_rotation_deg",
            "slip_onset_m",
            "force_slope_n_per_m",
        ] {
            assert!(json[key][field].is_number(), "{key}.{field}");
        }
    }
}

/// A marker under a loose grasp, pressed on the board and dragged in `step_m` steps: the case
/// where the marker tips over in the hand.
fn loose_drag(step_m: f64, steps: usize) -> (World, Vec<membrane_sim::world::ActionReport>) {
    let mut world = bubble_world(21);
    world.set_surface(Some(InkedSurface::load("whiteboard").unwrap()));
    let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01)
        .build()
        .unwrap();
    world
        .grasp(marker, fingertips_down(0.066), 0.025, InHandPose::default())
        .unwrap();
    world
        .execute(GripperAction::new(0.025, 0.0, 0.003, 0.0))
        .unwrap();
    let mut reports = Vec::new();
    for _ in 0..steps {
        reports.push(
            world
                .execute(GripperAction::new(0.025, step_m, 0.0, 0.0))
                .unwrap(),
        );
    }
    (world, reports)
}

#[test]
fn every_reported_state_is_an_equilibrium() {
    let tol = membrane_sim::mechanics::SOLVER_TOLERANCE_N;
    for step in [0.001, 0.00025] {
        let (world, reports) = loose_drag(step, (0.012 / step) as usize);
        let counters = world.solver_counters();
        let failed = reports.iter().filter(|r| r.failed).count() as u64;
        assert_eq!(counters.failed_actions, failed);
        for r in &reports {
            assert!(r.worst_residual_n < tol, "{r:?}");
            assert!(r.failed || r.completed_fraction == 1.0, "{r:?}");
        }
        let gt = world.ground_truth();
        assert_eq!(gt.converged, !gt.last_action.failed);
    }
}

#[test]
fn a_dragged_marker_trails_its_tip() {
    // Dragging along +y of the grasp frame (the board's friction pushes the tip back), the
    // tip trails: the marker tilts so that its tip is behind the grasp, never ahead of it, and
    // the tilt grows smoothly (no step turns it by more than a step's worth of rotation).
    let step = 0.00025;
    let (world, _) = loose_drag(step, 0);
    let mut world = world;
    let mut last_theta = world.ground_truth().in_hand.unwrap().theta_rad;
    for _ in 0..48 {
        world
            .execute(GripperAction::new(0.025, step, 0.0, 0.0))
            .unwrap();
        let gt = world.ground_truth();
        let q = gt.in_hand.unwrap();
        let tip_w = gt.x_world_tool.unwrap() * membrane_core::math::Point3::new(0.0, 0.0, 0.065);
        let tip_g = gt.x_world_grasp.inverse() * tip_w;
        assert!(tip_g.y <= 1e-4, "tip {tip_g} ahead of the grasp, {q:?}");
        // A rigid rotation about the grasp centre that keeps the tip in place turns the
        // marker by step / 65 mm; allow twice that per step.
        assert!(
            (q.theta_rad - last_theta).abs() < 2.0 * step / 0.065,
            "jump from {last_theta} to {}",
            q.theta_rad
        );
        last_theta = q.theta_rad;
    }
}

#[test]
fn commands_are_validated_at_the_door() {
    let mut world = bubble_world(22);
    world.set_surface(Some(InkedSurface::load("table").unwrap()));
    let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01)
        .build()
        .unwrap();
    world
        .grasp(marker, fingertips_down(0.2), 0.03, InHandPose::default())
        .unwrap();
    let before = world.ground_truth();
    let max = world.config().robot;
    for bad in [
        GripperAction::new(0.03, f64::NAN, 0.0, 0.0),
        GripperAction::new(0.03, 0.0, f64::NAN, 0.0),
        GripperAction::new(f64::NAN, 0.0, 0.0, 0.0),
        GripperAction::new(0.03, f64::INFINITY, 0.0, 0.0),
        GripperAction::new(0.03, 0.0, 0.0, 1e9),
        GripperAction::new(0.03, 0.0, 0.0, 100.0),
        GripperAction::new(0.03, 0.0, 1.0, 0.0),
        GripperAction::new(1.0, 0.0, 0.0, 0.0),
        GripperAction::new(-0.01, 0.0, 0.0, 0.0),
        GripperAction::new(max.max_width_m + 1e-3, 0.0, 0.0, 0.0),
    ] {
        let err = world.execute(bad).unwrap_err();
        assert!(err.to_string().contains("action."), "{err}");
        assert_eq!(world.ground_truth(), before, "{bad:?} changed the world");
    }
    // A substep cap that a valid action exceeds is an error too.
    let mut cfg = SimConfig::soft_bubble().unwrap();
    cfg.robot.max_substeps = 5;
    let mut small = World::new(cfg, GripperModel::load_default().unwrap(), 1).unwrap();
    assert!(
        small
            .execute(GripperAction::new(0.0, 0.01, 0.0, 0.0))
            .is_err()
    );
    assert!(
        small
            .execute(GripperAction::new(0.0, 0.005, 0.0, 0.0))
            .is_ok()
    );
}

#[test]
fn the_membrane_stops_at_the_plate() {
    // A width far beyond the squeeze a 14 mm marker allows: the fingers stall where the tool
    // meets the plates; no node deflects past its rest height and the tool is not pushed
    // through the plate.
    let mut cfg = SimConfig::soft_bubble().unwrap();
    cfg.robot.max_width_m = 0.2;
    let mut world = World::new(cfg, GripperModel::load_default().unwrap(), 23).unwrap();
    let marker = ToolBuilder::cylinder("marker", 0.14, 0.007)
        .mass_kg(0.02)
        .build()
        .unwrap();
    world
        .grasp(marker, fingertips_down(0.3), 0.03, InHandPose::default())
        .unwrap();
    let report = world
        .execute(GripperAction::new(0.1, 0.0, 0.0, 0.0))
        .unwrap();
    assert!(report.width_stopped, "{report:?}");
    let g = world.gripper().bubble;
    // The stop: apex gap / 2 + apex height = the tool's radius.
    let gripper = world.gripper().clone();
    let offset = 0.5 * gripper.apex_gap_m(world.width_m()) + g.apex_height_m;
    assert!((offset - 0.007).abs() < 1e-9, "plate at {offset}");
    for side in Side::BOTH {
        let m = world.membrane(side);
        for &k in &m.grid.interior {
            assert!(m.deflection_m[k] <= m.grid.rest_height_m[k] + 1e-12);
        }
        let s = m.stats();
        assert!(s.max_penetration_m < 1e-6, "{s:?}");
        assert!(s.max_inward_m <= g.apex_height_m + 1e-12, "{s:?}");
    }
}

#[test]
fn the_hand_stops_at_the_surface_and_the_wrist_feels_it() {
    // A tool held across the fingers (along grasp y) does not reach beyond the fingertips:
    // driving the hand down into the table stops the fingertips at the surface.
    let mut world = bubble_world(24);
    world.set_surface(Some(InkedSurface::load("table").unwrap()));
    let tool = ToolBuilder::cylinder("bar", 0.05, 0.007)
        .mass_kg(0.02)
        .build()
        .unwrap();
    let a = world.gripper().bubble.semi_axis_long_m;
    let height = a + 0.01;
    world
        .grasp(
            tool,
            fingertips_down(height),
            0.03,
            InHandPose::new(0.0, 0.0, FRAC_PI_2),
        )
        .unwrap();
    world
        .execute(GripperAction::new(0.03, 0.0, 0.0, 0.0))
        .unwrap();
    world.bias_ft();
    let report = world
        .execute(GripperAction::new(0.03, 0.0, 0.03, 0.0))
        .unwrap();
    assert!(!report.failed, "{report:?}");
    let gt = world.ground_truth();
    let tips = gt.x_world_grasp * membrane_core::math::Point3::new(0.0, 0.0, a);
    // Penalty contact: the fingertips sink only by force / stiffness.
    let f = gt.hand_env_force_world_n.z;
    let k = world.config().environment.normal_stiffness_n_per_m;
    assert!(tips.z > -f / k - 1e-4, "fingertips at {tips}");
    // The command went 20 mm past the surface: the impedance carries k_z * 20 mm.
    let k_z = world.config().robot.stiffness_z_n_per_m;
    assert!((f - k_z * 0.02).abs() < 0.05 * k_z * 0.02, "{f} N");
    // The wrist reads it.
    let x_world_ft = gt.x_world_grasp * world.gripper().x_grasp_ft;
    let reading = x_world_ft.rotation * world.true_wrench().force_n;
    let hand = -world.config().ft.hand_mass_kg * 9.81;
    let tool_w = -0.02 * 9.81;
    assert!(
        (reading.z - (f + hand + tool_w)).abs() < 1e-3,
        "{reading:?} vs {f}"
    );
}

#[test]
fn the_patch_area_converges_with_the_grid() {
    // The calibration's 14 mm cylinder across the footprint on the 2 mm and the 1 mm grid.
    let patch = |spacing_m: f64, squeeze: f64| {
        let mut cfg = SimConfig::soft_bubble().unwrap();
        cfg.membrane.grid_spacing_m = spacing_m;
        let mut world = World::new(cfg, GripperModel::load_default().unwrap(), 1).unwrap();
        let tool = ToolBuilder::cylinder("marker", 0.2, 0.007)
            .mass_kg(0.02)
            .build()
            .unwrap();
        world.place_tool(
            tool,
            width_for_squeeze(0.007, squeeze),
            InHandPose::new(0.0, 0.0, FRAC_PI_2),
        )[0]
        .patch_area_m2
    };
    for squeeze in [0.008, 0.012] {
        let (coarse, fine) = (patch(0.002, squeeze), patch(0.001, squeeze));
        assert!(
            ((coarse - fine) / fine).abs() < 0.05,
            "squeeze {squeeze}: {coarse} m^2 on 2 mm, {fine} m^2 on 1 mm"
        );
    }
}

#[test]
fn the_in_hand_angle_is_reported_within_a_turn_and_keeps_the_pose() {
    // A tool that has turned past pi in the grasp (a rod can spin over, its far end swinging
    // past the hand) is reported in (-pi, pi], at the same pose, with no twist added.
    let mut world = bubble_world(5);
    let rod = ToolBuilder::cylinder("rod", 0.12, 0.007)
        .mass_kg(0.02)
        .build()
        .unwrap();
    let theta = PI + 0.4;
    let width = width_for_squeeze(0.007, 0.004);
    world
        .grasp(
            rod,
            Pose3::identity(),
            width,
            InHandPose::new(0.0, 0.0, theta),
        )
        .unwrap();
    let before = world.ground_truth().x_world_tool.unwrap();
    world
        .execute(GripperAction::new(width, 0.0, 0.0, 0.0))
        .unwrap();
    let gt = world.ground_truth();
    let q = gt.in_hand.unwrap();
    assert!(q.theta_rad.abs() <= PI, "{}", q.theta_rad);
    assert!(
        (q.theta_rad - (theta - 2.0 * PI)).abs() < 0.02,
        "{}",
        q.theta_rad
    );
    let after = gt.x_world_tool.unwrap();
    assert!(after.rotation.angle_to(&before.rotation) < 0.02);
    // Settling again keeps it there (the torsion anchor moved with the angle).
    world
        .execute(GripperAction::new(width, 0.0, 0.0, 0.0))
        .unwrap();
    let q2 = world.ground_truth().in_hand.unwrap();
    assert!(
        (q2.theta_rad - q.theta_rad).abs() < 1e-3,
        "{} vs {}",
        q2.theta_rad,
        q.theta_rad
    );
}

/// A marker on the whiteboard, pressed at 1.5 N, then driven straight down 5 mm per action:
/// the robot's wrist force limit stops the press where the force reaches it.
#[test]
fn the_wrist_force_limit_stops_a_press_into_the_board() {
    let press = |limits: RobotLimits| {
        let mut world = bubble_world(4);
        world.set_surface(Some(InkedSurface::load("whiteboard").unwrap()));
        let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01)
            .mass_kg(0.015)
            .build()
            .unwrap();
        world
            .grasp(
                marker,
                fingertips_down(0.3),
                width_for_squeeze(0.007, 0.008),
                InHandPose::default(),
            )
            .unwrap();
        world.press_onto_surface(1.5, 0.003, 0.001, 12).unwrap();
        let width = world.width_m();
        let oracle = Oracle::new(world);
        let mut robot = oracle.backend().robot(limits);
        let force = || {
            let gt = oracle.ground_truth().unwrap();
            (gt.env_force_world_n + gt.hand_env_force_world_n).norm()
        };
        let mut reports = Vec::new();
        let mut forces = Vec::new();
        for _ in 0..6 {
            let before = robot.grasp_pose().unwrap();
            let r = robot
                .execute(drawing_bounds().clamp(GripperAction::new(width, 0.0, 0.005, 0.0)))
                .unwrap();
            let moved =
                (robot.grasp_pose().unwrap().translation.vector - before.translation.vector).norm();
            reports.push((r, moved));
            forces.push(force());
            assert!(
                (r.peak_force_n.unwrap() - forces.last().unwrap()).abs() < 1e-9
                    || r.peak_force_n.unwrap() >= *forces.last().unwrap(),
                "{r:?} {forces:?}"
            );
        }
        (reports, forces)
    };
    let limit = 8.0;
    let free = press(RobotLimits::reach(1.0).unwrap());
    // Without a force limit the press goes well past it (about 2.5 N per 5 mm action: the
    // robot's impedance in series with the bubbles, the marker sliding in the grasp).
    assert!(free.0.iter().all(|(r, _)| !r.force_limited));
    assert!(*free.1.last().unwrap() > limit + 4.0, "{:?}", free.1);
    let limited = press(
        RobotLimits::reach(1.0)
            .unwrap()
            .with_max_wrist_force_n(limit)
            .unwrap(),
    );
    let first = limited
        .0
        .iter()
        .position(|(r, _)| r.force_limited)
        .expect("a step stops at the force limit");
    // The steps before it ran their 5 mm as without the limit; that step stopped short.
    assert!(limited.0[..first].iter().all(|(r, _)| !r.force_limited));
    assert_eq!(&limited.1[..first], &free.1[..first]);
    assert!(limited.0[first].1 < 0.0049, "{:?}", limited.0);
    // The force stays at the limit (within the substeps' interpolation and friction), never
    // beyond it by more than a fraction of one substep's change.
    for f in &limited.1 {
        assert!(*f <= limit + 0.5, "{:?}", limited.1);
    }
    assert!(*limited.1.last().unwrap() > 0.8 * limit, "{:?}", limited.1);
}
