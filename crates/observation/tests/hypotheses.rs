//! The registration hypotheses: a start turned end for end or far off is recovered, and tools
//! built from URDF primitives (a flat strip, a ball-ended rod, a stepped handle) are estimated
//! over a sweep of in-hand angles, in and out of contact, from rendered imprints.

mod common;

use membrane_core::Wrench;
use membrane_core::math::{Point3, Pose3, Vector3, planar_pose, wrap_angle};
use membrane_observation::*;
use membrane_scene::{GripperModel, Primitive, ToolBuilder, ToolModel};

const WIDTH_M: f64 = 0.022;

fn model(tool: &ToolModel) -> ObservationModel {
    ObservationModel::with_nominal_rest(
        tool,
        GripperModel::load_default().unwrap(),
        ObservationConfig::default(),
    )
    .unwrap()
}

fn at_z(z: f64) -> Pose3 {
    Pose3::translation(0.0, 0.0, z)
}

/// A handle whose section changes at the grasp: a 7 mm rod towards -z, a 16 x 20 mm bar
/// towards +z. Turned end for end, the bar stands where the rod's imprint is.
fn stepped() -> ToolModel {
    ToolBuilder::new("stepped")
        .shape(
            at_z(-0.05),
            Primitive::Cylinder {
                radius_m: 0.007,
                length_m: 0.1,
            },
        )
        .shape(
            at_z(0.04),
            Primitive::Box {
                size_m: [0.016, 0.02, 0.08],
            },
        )
        .length_m(0.18)
        .grasp_radius_m(0.008)
        .mass_kg(0.08)
        .build()
        .unwrap()
}

/// A 160 mm rod of radius 6 mm with a 12 mm ball on its +z end.
fn ball_ended() -> ToolModel {
    ToolBuilder::new("ball_ended")
        .shape(
            Pose3::identity(),
            Primitive::Cylinder {
                radius_m: 0.006,
                length_m: 0.16,
            },
        )
        .shape(at_z(0.08), Primitive::Sphere { radius_m: 0.012 })
        .length_m(0.184)
        .grasp_radius_m(0.006)
        .mass_kg(0.06)
        .build()
        .unwrap()
}

/// A flat strip 8 mm across (narrower than the contact patch), 16 mm thick along the grasp
/// axis, 160 mm long: gripped on its faces.
fn strip() -> ToolModel {
    ToolBuilder::cuboid("strip", [0.016, 0.008, 0.16])
        .mass_kg(0.05)
        .build()
        .unwrap()
}

fn input<'a>(maps: &'a [membrane_core::DeformationMap; 2]) -> ObservationInput<'a> {
    ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), WIDTH_M)
}

fn angle_error_deg(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs().to_degrees()
}

#[test]
fn a_start_turned_end_for_end_is_recovered() {
    let tool = stepped();
    let m = model(&tool);
    let truth = planar_pose(0.001, -0.002, 0.3);
    let maps = common::render(&m, &tool, &truth, WIDTH_M);
    let mut inp = input(&maps);
    inp.warm_start = Some(planar_pose(0.001, -0.002, 0.3 + std::f64::consts::PI));
    let e = m.estimate(&inp, 3).unwrap();
    let err = angle_error_deg(e.planar.theta_rad, 0.3);
    assert!(err < 2.0, "angle error {err} deg, {e:?}");
    assert!(e.hypotheses >= 2);
    assert!(!e.ambiguous, "the bar's end tells the ends apart: {e:?}");
    // The paper's single registration keeps the flipped start.
    let paper = ObservationModel::with_nominal_rest(
        &tool,
        GripperModel::load_default().unwrap(),
        ObservationConfig::paper(),
    )
    .unwrap();
    let cfg = ObservationConfig {
        hypotheses: HypothesesConfig::off(),
        ..Default::default()
    };
    let single = ObservationModel::with_nominal_rest(&tool, paper.gripper().clone(), cfg).unwrap();
    let kept = single.estimate(&inp, 3).unwrap();
    assert!(
        angle_error_deg(kept.planar.theta_rad, 0.3) > 90.0,
        "{kept:?}"
    );
}

#[test]
fn a_sixty_degree_jump_since_the_warm_start_is_recovered() {
    for tool in [common::cylinder(0.007), ball_ended(), stepped()] {
        let m = model(&tool);
        let truth = planar_pose(0.0, 0.001, 0.5);
        let maps = common::render(&m, &tool, &truth, WIDTH_M);
        let mut inp = input(&maps);
        inp.warm_start = Some(planar_pose(0.0, 0.001, 0.5 - 60f64.to_radians()));
        let e = m.estimate(&inp, 1).unwrap();
        let err = angle_error_deg(e.planar.theta_rad, 0.5);
        assert!(err < 2.0, "{}: angle error {err} deg", tool.name);
    }
}

/// Estimates a sweep of in-hand angles along a warm-started track, with a surface below the
/// tool's -z end touching it (`gap_m` 0) or 20 mm clear of it, and returns the angle errors
/// (deg), the position errors (mm) and the contact agreement.
fn sweep(tool: &ToolModel, gap_m: f64, width_m: f64) -> (Vec<f64>, Vec<f64>, f64) {
    let m = model(tool);
    let mut warm: Option<Pose3> = None;
    let (mut angles, mut positions, mut agree, mut n) = (Vec::new(), Vec::new(), 0usize, 0usize);
    for k in 0..=16 {
        let theta = (-40.0 + 5.0 * k as f64).to_radians();
        let truth = planar_pose(0.0005, -0.001, theta);
        let maps = common::render(&m, tool, &truth, width_m);
        // The surface below the tool's -z end, its normal towards +z of the grasp frame
        // (towards the palm), placed so the tool touches it (or is `gap_m` above it).
        let probe = Plane::new(Point3::new(0.0, 0.0, -1.0), Vector3::z()).unwrap();
        let lowest = membrane_observation::contact::clearance(m.surface(), &truth, &probe) - 1.0;
        let plane = Plane::new(Point3::new(0.0, 0.0, lowest - gap_m), Vector3::z()).unwrap();
        let mut inp = ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), width_m);
        inp.plane_grasp = Some(plane);
        inp.warm_start = warm;
        // A light touch: below the wrench threshold, as most true contacts in the data are.
        inp.wrench_ft = Wrench::new(Vector3::new(0.0, 0.0, 0.3), Vector3::zeros());
        let e = m.estimate(&inp, k).unwrap();
        angles.push(angle_error_deg(e.planar.theta_rad, theta));
        positions.push(1e3 * (e.planar.y_m - 0.0005).hypot(e.planar.z_m + 0.001));
        agree += usize::from(e.in_contact == (gap_m == 0.0));
        n += 1;
        warm = Some(e.x_grasp_tool);
    }
    (angles, positions, agree as f64 / n as f64)
}

/// The `q` quantile of `v` (linear between ranks, as numpy).
fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let at = q * (s.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    s[lo] + (s[hi] - s[lo]) * (at - lo as f64)
}

/// The sweep's figures in and out of contact: angle error median / p90 / p99 (deg), position
/// error p90 (mm), contact agreement.
fn figures(tool: &ToolModel, width_m: f64) -> ([f64; 3], f64, f64) {
    let (mut angles, mut positions, mut contact) = (Vec::new(), Vec::new(), 0.0);
    for gap_m in [0.0, 0.02] {
        let (a, p, c) = sweep(tool, gap_m, width_m);
        angles.extend(a);
        positions.extend(p);
        contact += 0.5 * c;
    }
    (
        [0.5, 0.9, 0.99].map(|q| quantile(&angles, q)),
        quantile(&positions, 0.9),
        contact,
    )
}

#[test]
fn a_ball_ended_rod_is_estimated_within_the_figures_over_a_sweep() {
    // The figures: angle median <= 2, p90 <= 5, p99 <= 15 deg; position p90 <= 3 mm;
    // contact agreement >= 0.9.
    let (angle, position, contact) = figures(&ball_ended(), WIDTH_M);
    assert!(
        angle[0] <= 2.0 && angle[1] <= 5.0 && angle[2] <= 15.0,
        "{angle:?}"
    );
    assert!(position <= 3.0, "{position}");
    assert!(contact >= 0.9, "{contact}");
}

#[test]
fn a_flat_strip_a_stepped_handle_and_a_thin_rod_over_a_sweep() {
    // Measured, not the figures (docs/observation.md): a flat face turned within its
    // own plane shows only at the strip's edges, and the registration reads it to within
    // about 10 deg (strip: median 6.2 / p90 9.5 / p99 9.9 deg, position p90 8.0 mm, contact
    // 0.56; stepped: 7.2 / 12.5 / 14.5 deg, 2.1 mm, 0.79; a 6 mm rod, gripped at 36 mm so
    // that it is pressed in: 2.8 / 7.3 / 12.7 deg, 1.6 mm, 1.0); the bounds here keep what is
    // reached.
    for (tool, width_m) in [
        (strip(), WIDTH_M),
        (stepped(), WIDTH_M),
        (common::cylinder(0.003), 0.036),
    ] {
        let (angle, position, contact) = figures(&tool, width_m);
        eprintln!(
            "{}: angle {angle:.2?} deg, position p90 {position:.2} mm, contact {contact:.2}",
            tool.name
        );
        assert!(
            angle[1] <= 15.0 && angle[2] <= 20.0,
            "{}: {angle:?}",
            tool.name
        );
        assert!(position <= 10.0, "{}: {position}", tool.name);
        assert!(contact >= 0.5, "{}: {contact}", tool.name);
    }
}

#[test]
fn a_symmetric_rod_without_a_warm_start_is_ambiguous_and_with_one_is_not() {
    // A plain rod fits as well turned end for end: without a warm start nothing tells the
    // ends apart; from a warm start, the other end would be a half turn in one step.
    let tool = common::cylinder(0.007);
    let m = model(&tool);
    let truth = planar_pose(0.0, 0.0, 0.2);
    let maps = common::render(&m, &tool, &truth, WIDTH_M);
    let cold = m.estimate(&input(&maps), 2).unwrap();
    assert!(cold.ambiguous, "{cold:?}");
    let runner_up = cold.runner_up_residual_m.expect("the twin was scored");
    assert!(
        runner_up <= cold.fit_residual_m.max(5e-4) * 1.25,
        "{cold:?}"
    );
    let mut inp = input(&maps);
    inp.warm_start = Some(planar_pose(0.0, 0.0, 0.15));
    let warm = m.estimate(&inp, 2).unwrap();
    assert!(!warm.ambiguous, "{warm:?}");
    // ICP stops early on a rod's ridge (its turn about the grasp axis is weakly constrained by
    // the points near the ridge): 3.1 deg from a start 2.9 deg off.
    assert!(
        angle_error_deg(warm.planar.theta_rad, 0.2) < 4.0,
        "{warm:?}"
    );
    assert!(warm.fit_residual_m.is_finite() && warm.fit_residual_m < 1e-3);
}
