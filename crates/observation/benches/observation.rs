//! Speed of the observation model: 200 estimates from 25x20 pooled maps (the controller's
//! K = 100, T = 2 step), the per-estimate breakdown, and the growth with imprint points.
//!
//! `cargo bench -p membrane-observation --bench observation`

// criterion_group! generates undocumented functions.
#![allow(missing_docs)]

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use membrane_core::DeformationMap;
use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, Vector3, planar_pose};
use membrane_core::processing::avg_pool;
use membrane_observation::contact::project_to_contact;
use membrane_observation::icp::register;
use membrane_observation::imprint::camera_poses;
use membrane_observation::synthetic::render_deformation;
use membrane_observation::*;
use membrane_scene::{GripperModel, ToolBuilder, ToolModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// A 140 mm marker of radius 7.5 mm with a 20 mm tip.
fn marker() -> ToolModel {
    ToolBuilder::marker("marker", 0.14, 0.0075, 0.02)
        .mass_kg(0.02)
        .build()
        .unwrap()
}

struct Fixture {
    tool: ToolModel,
    maps: Vec<[DeformationMap; 2]>,
    widths: Vec<f64>,
    /// Each state's warm start: its true pose off by 0.5 mm and 2 deg, as the controller's
    /// measured estimate is off from a predicted state.
    warm: Vec<Pose3>,
}

fn fixture(model: &ObservationModel, n: usize) -> Fixture {
    let tool = marker();
    let g = GripperModel::load_default().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut maps = Vec::new();
    let mut widths = Vec::new();
    let mut warm = Vec::new();
    for _ in 0..n {
        let w = rng.random_range(0.02..0.03);
        let truth = planar_pose(
            rng.random_range(-0.006..0.006),
            rng.random_range(-0.006..0.006),
            rng.random_range(-0.5..0.5),
        );
        let m = Side::BOTH.map(|s| {
            let full = render_deformation(
                &model.extractor().rest()[s.index()],
                &tool,
                &truth,
                &g.x_grasp_camera(s, w),
            );
            avg_pool(&full, 7).unwrap()
        });
        maps.push(m);
        widths.push(w);
        let q = membrane_core::math::planar_from_pose(&truth);
        warm.push(planar_pose(
            q.y_m + 0.0005,
            q.z_m - 0.0005,
            q.theta_rad + 2f64.to_radians(),
        ));
    }
    Fixture {
        tool,
        maps,
        widths,
        warm,
    }
}

/// The states without a warm start.
fn inputs(f: &Fixture) -> Vec<ObservationInput<'_>> {
    f.maps
        .iter()
        .zip(&f.widths)
        .map(|(m, &w)| ObservationInput::new(Deformation::Pooled([&m[0], &m[1]]), w))
        .collect()
}

/// The controller's path: the states warm-started near their truth.
fn warm_inputs(f: &Fixture) -> Vec<ObservationInput<'_>> {
    inputs(f)
        .into_iter()
        .zip(&f.warm)
        .map(|(mut x, w)| {
            x.warm_start = Some(*w);
            x
        })
        .collect()
}

fn benches(c: &mut Criterion) {
    let g = GripperModel::load_default().unwrap();
    let config = ObservationConfig::default();
    let model = ObservationModel::with_nominal_rest(&marker(), g.clone(), config).unwrap();
    let f = fixture(&model, 200);
    let ins = inputs(&f);
    let ok = ins
        .iter()
        .enumerate()
        .filter(|(i, x)| model.estimate(x, *i as u64).is_ok())
        .count();
    eprintln!(
        "fixture: {ok} of {} states give an imprint; rayon threads {}",
        ins.len(),
        rayon::current_num_threads()
    );

    let mut out = Vec::with_capacity(ins.len());
    // The controller's path: 200 predicted (pooled) states a step, warm-started from the
    // measured estimate, one registration each (`hypotheses.pooled = false`).
    let warm_ins = warm_inputs(&f);
    c.bench_function("batch_200_pooled_estimates", |b| {
        b.iter(|| {
            model.estimate_batch(black_box(&warm_ins), 1, &mut out);
            black_box(&out);
        })
    });
    // Without a warm start every state gets the registration hypotheses and their
    // membrane-consistency scores (a state the controller never estimates this way).
    c.bench_function("batch_200_pooled_cold_hypotheses", |b| {
        b.iter(|| {
            model.estimate_batch(black_box(&ins), 1, &mut out);
            black_box(&out);
        })
    });

    // Per-estimate breakdown on one thread, cycling through the states.
    let mut grp = c.benchmark_group("per_estimate");
    let up = model.extractor().upsampler();
    let thr = config.imprint.min_deformation_m as f32;
    let mut i = 0usize;
    grp.bench_function("upsample_naive_2maps", |b| {
        let mut buf = vec![0f32; 175 * 140];
        b.iter(|| {
            i = (i + 1) % ins.len();
            for m in &f.maps[i] {
                up.for_each_at_least(&m.data_m, f32::NEG_INFINITY, |k, v| buf[k] = v);
            }
            black_box(&buf);
        })
    });
    grp.bench_function("upsample_lazy_2maps", |b| {
        b.iter(|| {
            i = (i + 1) % ins.len();
            let mut n = 0usize;
            for m in &f.maps[i] {
                up.for_each_at_least(&m.data_m, thr, |_, _| n += 1);
            }
            black_box(n)
        })
    });
    let mut scratch = model.scratch();
    grp.bench_function("imprint_with_upsample", |b| {
        b.iter(|| {
            i = (i + 1) % ins.len();
            let cams = camera_poses(&g, f.widths[i]);
            black_box(
                model
                    .extractor()
                    .extract(ins[i].deformation, &cams, &mut scratch.imprint)
                    .ok(),
            )
        })
    });
    // ICP on precomputed imprints.
    let imprints: Vec<(Vec<Point3>, Pose3)> = ins
        .iter()
        .enumerate()
        .filter_map(|(k, x)| {
            let cams = camera_poses(&g, x.grasp_width_m);
            model
                .extractor()
                .extract(x.deformation, &cams, &mut scratch.imprint)
                .ok()?;
            let p = scratch.imprint.points().to_vec();
            let x0 = model.initial_pose(&p, &[], None, k as u64);
            Some((p, x0))
        })
        .collect();
    grp.bench_function("icp", |b| {
        b.iter(|| {
            i = (i + 1) % imprints.len();
            let (p, x0) = &imprints[i];
            black_box(register(p, model.surface(), x0.inverse(), &config.icp).ok())
        })
    });
    let plane = Plane::new(Point3::new(0.0, 0.0, 0.08), -Vector3::z()).unwrap();
    grp.bench_function("contact_projection", |b| {
        b.iter(|| {
            i = (i + 1) % imprints.len();
            black_box(project_to_contact(model.surface(), &imprints[i].1, &plane))
        })
    });
    grp.bench_function("estimate_single_thread", |b| {
        b.iter(|| {
            i = (i + 1) % ins.len();
            black_box(model.estimate_with(&ins[i], i as u64, &mut scratch).ok())
        })
    });
    grp.finish();

    // Growth with the number of imprint points handed to ICP.
    let mut grp = c.benchmark_group("estimate_vs_max_points");
    for max_points in [24usize, 48, 96, 192, 384, 0] {
        let mut cfg = config;
        cfg.imprint.max_points = max_points;
        let m = ObservationModel::with_nominal_rest(&f.tool, g.clone(), cfg).unwrap();
        let mut s = m.scratch();
        let pts: usize = ins
            .iter()
            .filter_map(|x| m.estimate_with(x, 0, &mut s).ok())
            .map(|e| e.imprint.points)
            .sum::<usize>()
            / ok.max(1);
        eprintln!("max_points {max_points}: mean imprint points {pts}");
        grp.bench_with_input(
            BenchmarkId::from_parameter(max_points),
            &max_points,
            |b, _| {
                b.iter(|| {
                    i = (i + 1) % ins.len();
                    black_box(m.estimate_with(&ins[i], i as u64, &mut s).ok())
                })
            },
        );
    }
    grp.finish();
}

criterion_group! {
    name = observation;
    config = Criterion::default().sample_size(20).warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = benches
}
criterion_main!(observation);
