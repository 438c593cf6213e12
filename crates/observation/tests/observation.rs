//! Behaviour of the observation model on rendered and crafted inputs.

mod common;

use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, UnitQuat, Vector3, planar_pose, wrap_angle};
use membrane_core::processing::{avg_pool, upsample_bilinear};
use membrane_core::{DeformationMap, Wrench};
use membrane_observation::contact::{clearance, project_to_contact, project_to_contact_along};
use membrane_observation::icp::register;
use membrane_observation::*;
use membrane_scene::GripperModel;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn model(tool: &membrane_scene::ToolModel, config: ObservationConfig) -> ObservationModel {
    ObservationModel::with_nominal_rest(tool, GripperModel::load_default().unwrap(), config)
        .unwrap()
}

/// An irregular point set (no symmetry) for registration tests.
fn irregular_cloud(n: usize, seed: u64) -> Vec<Point3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            Point3::new(
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.02..0.03),
                rng.random_range(-0.04..0.05),
            )
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn planar_icp_recovers_a_known_transform(
        dy in -0.003..0.003f64, dz in -0.003..0.003f64, th in -0.15..0.15f64, seed in 0..1000u64,
    ) {
        let target_pts = irregular_cloud(400, seed);
        let target = PointCloudSurface::new(&target_pts).unwrap();
        let truth = planar_pose(dy, dz, th);
        // Source: a subset of the target seen through the unknown transform.
        let source: Vec<Point3> = target_pts.iter().step_by(3).map(|p| truth.inverse() * p).collect();
        let mut cfg = IcpConfig { iterations: 60, ..IcpConfig::default() };
        cfg.tolerance_translation_m = 1e-12;
        let r = register(&source, &target, Pose3::identity(), &cfg).unwrap();
        let err = r.x_target_source.inverse() * truth;
        prop_assert!(err.translation.vector.norm() < 1e-6, "{:?}", err);
        prop_assert!(err.rotation.angle() < 1e-5);
        prop_assert!(r.rmse_m < 1e-6);
    }

    #[test]
    fn se3_icp_recovers_a_known_transform(
        t in prop::array::uniform3(-0.002..0.002f64), r in prop::array::uniform3(-0.08..0.08f64),
        seed in 0..1000u64,
    ) {
        let target_pts = irregular_cloud(400, seed);
        let target = PointCloudSurface::new(&target_pts).unwrap();
        let truth = Pose3::new(Vector3::from(t), Vector3::from(r));
        let source: Vec<Point3> = target_pts.iter().step_by(3).map(|p| truth.inverse() * p).collect();
        let cfg = IcpConfig { variant: IcpVariant::Se3, iterations: 60, ..IcpConfig::default() };
        let r = register(&source, &target, Pose3::identity(), &cfg).unwrap();
        let err = r.x_target_source.inverse() * truth;
        prop_assert!(err.translation.vector.norm() < 1e-6, "{:?}", err);
        prop_assert!(err.rotation.angle() < 1e-5);
    }
}

#[test]
fn rendered_imprints_give_the_pose_across_the_axis() {
    let tool = common::cylinder(0.007);
    let m = model(&tool, ObservationConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut theta_err = Vec::new();
    let mut perp_err = Vec::new();
    for i in 0..12 {
        let (y, z, th) = (
            rng.random_range(-0.006..0.006),
            rng.random_range(-0.006..0.006),
            rng.random_range(-0.5..0.5),
        );
        let truth = planar_pose(y, z, th);
        let maps = common::render(&m, &tool, &truth, 0.025);
        let e = m
            .estimate(
                &ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), 0.025),
                i,
            )
            .unwrap();
        let (ey, ez, eth) = (e.planar.y_m, e.planar.z_m, e.planar.theta_rad);
        theta_err.push(wrap_angle(eth - th).abs());
        // The position along a cylinder's axis is not observable; across it is.
        let axis = (-th.sin(), th.cos());
        perp_err.push(((ey - y) * axis.1 - (ez - z) * axis.0).abs());
        assert!(e.rmse_m < 5e-4);
    }
    theta_err.sort_by(f64::total_cmp);
    perp_err.sort_by(f64::total_cmp);
    assert!(theta_err[6] < 1f64.to_radians(), "{theta_err:?}");
    assert!(perp_err[6] < 0.5e-3, "{perp_err:?}");
}

#[test]
fn imprint_selection_follows_the_rules() {
    let tool = common::cylinder(0.007);
    let mut cfg = ObservationConfig::default();
    cfg.imprint.max_points_full = 0;
    cfg.imprint.top_fraction = 0.10;
    let m = model(&tool, cfg);
    let (w, h) = (175, 140);
    let mut left = DeformationMap::zeros(w, h);
    let mut right = DeformationMap::zeros(w, h);
    // A graded blob around the centre of the left map: distinct values 2..7 mm.
    let mut k = 0;
    for v in 60..80 {
        for u in 70..100 {
            left.data_m[v * w + u] = 0.002 + 0.005 * (k as f32) / 600.0;
            k += 1;
        }
    }
    // The right map: a weaker blob, one NaN pixel, and one far, deep noise pixel.
    for v in 65..75 {
        for u in 80..90 {
            right.data_m[v * w + u] = 0.0031 + 0.00001 * ((v * w + u) % 97) as f32;
        }
    }
    right.data_m[70 * w + 85] = f32::NAN;
    let spike = (20usize, 40usize);
    right.data_m[spike.1 * w + spike.0] = 0.009;

    // The rule by hand: candidates >= 3 mm with a valid rest depth, the top 10 %.
    let rest = m.extractor().rest();
    let mut cands: Vec<(f32, usize, usize, usize)> = Vec::new();
    for (s, map) in [&left, &right].iter().enumerate() {
        for v in 0..h {
            for u in 0..w {
                let d = map.data_m[v * w + u];
                if d.is_finite() && d >= 0.003 && rest[s].rest_depth_m(u, v).is_some() {
                    cands.push((d, s, u, v));
                }
            }
        }
    }
    assert!(
        rest[1].rest_depth_m(spike.0, spike.1).is_some(),
        "spike must be on the membrane"
    );
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    let keep = (cands.len() as f64 * 0.1).ceil() as usize;
    let mut want: Vec<(usize, usize, usize)> =
        cands[..keep].iter().map(|c| (c.1, c.2, c.3)).collect();
    assert!(want.contains(&(1, spike.0, spike.1)));
    // ... minus the spike, farther than 15 mm from the cluster.
    want.retain(|p| *p != (1, spike.0, spike.1));
    want.sort();

    let cams = membrane_observation::imprint::camera_poses(m.gripper(), 0.02);
    let mut scratch = m.extractor().scratch();
    let stats = m
        .extractor()
        .extract(Deformation::Full([&left, &right]), &cams, &mut scratch)
        .unwrap();
    assert_eq!(stats.candidates, cands.len());
    assert_eq!(stats.top, keep);
    let mut got: Vec<(usize, usize, usize)> = scratch
        .pixels(w)
        .map(|(s, u, v, _)| (s.index(), u, v))
        .collect();
    got.sort();
    assert_eq!(got, want);
    // Points are the deprojected pixels, in the grasp frame.
    let (s, u, v, d) = scratch.pixels(w).next().unwrap();
    let p = scratch.points()[0];
    let p_cam = rest[s.index()].deproject(v * w + u, d);
    assert!((cams[s.index()] * p_cam - p).norm() < 1e-12);

    // Subsampling bounds the count and keeps the cluster.
    let mut cfg = ObservationConfig::default();
    cfg.imprint.max_points_full = 96;
    let m2 = model(&tool, cfg);
    let mut scratch = m2.extractor().scratch();
    let stats = m2
        .extractor()
        .extract(Deformation::Full([&left, &right]), &cams, &mut scratch)
        .unwrap();
    assert!(stats.points <= 96);
}

#[test]
fn pooled_maps_match_upsampling_everything() {
    let tool = common::marker();
    // The same point bounds on both paths, so only the upsampling differs (one registration:
    // the hypotheses' scores read the maps pooled, which upsampling then pooling changes).
    let mut cfg = ObservationConfig {
        hypotheses: HypothesesConfig::off(),
        ..Default::default()
    };
    cfg.imprint.max_points_full = cfg.imprint.max_points;
    cfg.imprint.axis_points_full = cfg.imprint.axis_points;
    let m = model(&tool, cfg);
    let truth = planar_pose(0.002, 0.001, -0.2);
    let maps = common::render(&m, &tool, &truth, 0.025);
    let pooled = [
        avg_pool(&maps[0], 7).unwrap(),
        avg_pool(&maps[1], 7).unwrap(),
    ];
    assert_eq!((pooled[0].width, pooled[0].height), (25, 20));
    let full = pooled.each_ref().map(|p| upsample_bilinear(p, 175, 140));
    let a = m
        .estimate(
            &ObservationInput::new(Deformation::Pooled([&pooled[0], &pooled[1]]), 0.025),
            5,
        )
        .unwrap();
    let b = m
        .estimate(
            &ObservationInput::new(Deformation::Full([&full[0], &full[1]]), 0.025),
            5,
        )
        .unwrap();
    assert_eq!(a, b);
}

#[test]
fn contact_projection_removes_penetration() {
    let tool = common::marker();
    // The paper's rule: contact from the wrench alone.
    let mut cfg = ObservationConfig::default();
    cfg.contact.reach_margin_m = 0.0;
    cfg.contact.max_gap_m = 0.0;
    let m = model(&tool, cfg);
    let truth = planar_pose(0.0, 0.0, 0.1);
    let maps = common::render(&m, &tool, &truth, 0.025);
    // A board below the fingertips, its normal towards the palm, 50 mm from the grasp origin:
    // the marker's tip (70 mm along its axis) would be 20 mm inside it.
    let plane = Plane::new(Point3::new(0.0, 0.0, 0.05), -Vector3::z()).unwrap();
    assert!(clearance(m.surface(), &truth, &plane) < -0.01);
    let mut input = ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), 0.025);
    input.plane_grasp = Some(plane);
    // Below the threshold: no contact, no change.
    input.wrench_ft = Wrench::new(Vector3::new(0.0, 0.0, 1.0), Vector3::zeros());
    let free = m.estimate(&input, 1).unwrap();
    assert!(!free.in_contact && free.contact_shift_m == 0.0);
    assert!(
        wrap_angle(free.planar.theta_rad - 0.1).abs() < 1f64.to_radians(),
        "{:?}",
        free.planar
    );
    // Above it (the F/T frame is parallel to the grasp frame): touching, not penetrating.
    input.wrench_ft = Wrench::new(Vector3::new(0.0, 0.0, 2.0), Vector3::zeros());
    let touch = m.estimate(&input, 1).unwrap();
    assert!(touch.in_contact);
    assert!(clearance(m.surface(), &touch.x_grasp_tool, &plane).abs() < 1e-9);
    assert_eq!(touch.x_grasp_tool.rotation, free.x_grasp_tool.rotation);
    // By default it slides along its own axis, where the fit does not change.
    let moved = touch.x_grasp_tool.translation.vector - free.x_grasp_tool.translation.vector;
    let axis = free.x_grasp_tool.rotation * Vector3::z();
    assert!(
        moved.cross(&axis).norm() < 1e-12,
        "moved along the tool axis only"
    );
    assert!((moved.norm() - touch.contact_shift_m.abs()).abs() < 1e-12);
    // Configured to, it moves along the normal instead.
    let mut config = ObservationConfig::default();
    config.contact.along_tool_axis = false;
    let normal_model = model(&tool, config);
    let along_normal = normal_model.estimate(&input, 1).unwrap();
    assert!(clearance(m.surface(), &along_normal.x_grasp_tool, &plane).abs() < 1e-9);
    let moved = along_normal.x_grasp_tool.translation.vector - free.x_grasp_tool.translation.vector;
    assert!(
        moved.cross(&plane.normal).norm() < 1e-12,
        "moved along the normal only"
    );
    // An axis nearly parallel to the surface falls back to the normal.
    let flat = planar_pose(0.0, 0.0, 1.5);
    let (p, _) = project_to_contact_along(
        m.surface(),
        &flat,
        &plane,
        &(flat.rotation * Vector3::z()),
        15f64.to_radians(),
    );
    let moved = p.translation.vector - flat.translation.vector;
    assert!(moved.cross(&plane.normal).norm() < 1e-12);
    assert!(clearance(m.surface(), &p, &plane).abs() < 1e-9);
    // A hovering estimate is brought down onto the surface as well.
    let high = Pose3::from_parts(Vector3::new(0.0, 0.0, -0.05).into(), UnitQuat::identity());
    let (p, shift) = project_to_contact(m.surface(), &high, &plane);
    assert!(shift < 0.0 && clearance(m.surface(), &p, &plane).abs() < 1e-12);
}

fn random_inputs(
    m: &ObservationModel,
    tool: &membrane_scene::ToolModel,
    n: usize,
) -> Vec<[DeformationMap; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    (0..n)
        .map(|_| {
            let truth = planar_pose(
                rng.random_range(-0.005..0.005),
                rng.random_range(-0.005..0.005),
                rng.random_range(-0.4..0.4),
            );
            let maps = common::render(m, tool, &truth, 0.025);
            [
                avg_pool(&maps[0], 7).unwrap(),
                avg_pool(&maps[1], 7).unwrap(),
            ]
        })
        .collect()
}

#[test]
fn batch_equals_one_by_one_and_repeats() {
    let tool = common::cylinder(0.008);
    let mut cfg = ObservationConfig::default();
    cfg.icp.init_jitter_rad = 20f64.to_radians();
    let m = model(&tool, cfg);
    let maps = random_inputs(&m, &tool, 16);
    let zero = DeformationMap::zeros(25, 20);
    let mut inputs: Vec<ObservationInput<'_>> = maps
        .iter()
        .map(|p| ObservationInput::new(Deformation::Pooled([&p[0], &p[1]]), 0.025))
        .collect();
    // A degenerate state in the middle of the batch.
    inputs.insert(
        5,
        ObservationInput::new(Deformation::Pooled([&zero, &zero]), 0.025),
    );
    let mut a = Vec::new();
    m.estimate_batch(&inputs, 42, &mut a);
    let one: Vec<_> = inputs
        .iter()
        .enumerate()
        .map(|(i, x)| m.estimate(x, item_seed(42, i)))
        .collect();
    assert_eq!(a, one);
    assert!(matches!(a[5], Err(Error::NoImprint { .. })));
    assert!(a.iter().filter(|r| r.is_ok()).count() >= 14);
    let mut b = Vec::new();
    m.estimate_batch(&inputs, 42, &mut b);
    assert_eq!(a, b);
    // Another seed changes the jittered starts.
    m.estimate_batch(&inputs, 43, &mut b);
    assert_ne!(a, b);
}

#[test]
fn degenerate_inputs_give_typed_errors() {
    let tool = common::cylinder(0.007);
    let m = model(&tool, ObservationConfig::default());
    let zero = DeformationMap::zeros(175, 140);
    let nan = DeformationMap::new(175, 140, vec![f32::NAN; 175 * 140]).unwrap();
    let r = m.estimate(
        &ObservationInput::new(Deformation::Full([&zero, &zero]), 0.02),
        0,
    );
    assert!(matches!(
        r,
        Err(Error::NoImprint { max_deformation_m: Some(d), .. }) if d == 0.0
    ));
    let r = m.estimate(
        &ObservationInput::new(Deformation::Full([&nan, &nan]), 0.02),
        0,
    );
    assert!(matches!(
        r,
        Err(Error::NoImprint {
            max_deformation_m: None,
            ..
        })
    ));
    let pn = DeformationMap::new(25, 20, vec![f32::NAN; 500]).unwrap();
    let r = m.estimate(
        &ObservationInput::new(Deformation::Pooled([&pn, &pn]), 0.02),
        0,
    );
    assert!(matches!(
        r,
        Err(Error::NoImprint {
            max_deformation_m: None,
            ..
        })
    ));
    let small = DeformationMap::zeros(10, 10);
    let r = m.estimate(
        &ObservationInput::new(Deformation::Full([&small, &zero]), 0.02),
        0,
    );
    assert!(matches!(r, Err(Error::ShapeMismatch { got_width: 10, .. })));
    let r = m.estimate(
        &ObservationInput::new(Deformation::Pooled([&zero, &zero]), 0.02),
        0,
    );
    assert!(matches!(
        r,
        Err(Error::ShapeMismatch {
            expected_width: 25,
            ..
        })
    ));
    let r = m.estimate(
        &ObservationInput::new(Deformation::Full([&zero, &zero]), f64::NAN),
        0,
    );
    assert!(matches!(
        r,
        Err(Error::InvalidInput {
            field: "grasp_width_m",
            ..
        })
    ));
    // Two deformed pixels: an imprint of one point (the top 10 %), too small to register.
    let mut two = DeformationMap::zeros(175, 140);
    two.data_m[70 * 175 + 87] = 0.005;
    two.data_m[70 * 175 + 88] = 0.005;
    let r = m.estimate(
        &ObservationInput::new(Deformation::Full([&two, &zero]), 0.02),
        0,
    );
    assert!(matches!(r, Err(Error::TooFewPoints { got: 1, .. })));
    // NaN pixels inside a real imprint are skipped: the estimate still finds the rod (its
    // angle and its line across the axis; the position along a rod's axis is unobservable).
    let truth = planar_pose(0.0, 0.0, 0.2);
    let mut maps = common::render(&m, &tool, &truth, 0.025);
    for i in (0..maps[0].data_m.len()).step_by(5) {
        maps[0].data_m[i] = f32::NAN;
    }
    let e = m
        .estimate(
            &ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), 0.025),
            0,
        )
        .unwrap();
    let (ey, ez, eth) = (e.planar.y_m, e.planar.z_m, e.planar.theta_rad);
    assert!(
        wrap_angle(eth - 0.2).abs() < 1f64.to_radians(),
        "theta {eth}"
    );
    let across_m = ey * 0.2f64.cos() + ez * 0.2f64.sin();
    assert!(across_m.abs() < 0.5e-3, "across the axis {across_m} m");
    assert!(e.rmse_m < 5e-4, "{}", e.rmse_m);
    // NaN wrench with an environment: typed, not a NaN pose.
    let mut input = ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), 0.025);
    input.plane_grasp = Some(Plane::new(Point3::new(0.0, 0.0, 0.1), -Vector3::z()).unwrap());
    input.wrench_ft = Wrench::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
    assert!(matches!(
        m.estimate(&input, 0),
        Err(Error::InvalidInput {
            field: "wrench_ft",
            ..
        })
    ));
    assert!(Plane::new(Point3::origin(), Vector3::zeros()).is_err());
    let _ = Side::Left;
}

#[test]
fn warm_start_is_used() {
    let tool = common::cylinder(0.007);
    let cfg = ObservationConfig {
        hypotheses: HypothesesConfig::off(),
        ..Default::default()
    };
    let m = model(&tool, cfg);
    let truth = planar_pose(0.003, 0.004, 0.3);
    let maps = common::render(&m, &tool, &truth, 0.025);
    let mut input = ObservationInput::new(Deformation::Full([&maps[0], &maps[1]]), 0.025);
    input.warm_start = Some(truth);
    let e = m.estimate(&input, 0).unwrap();
    // Started at the truth, ICP stays there: even the unobservable along-axis offset is kept.
    let d = e.x_grasp_tool.inverse() * truth;
    assert!(d.translation.vector.norm() < 2e-4, "{d:?}");
    assert!(d.rotation.angle() < 0.2f64.to_radians());
}
