#![allow(missing_docs)] // criterion_group! defines undocumented functions
//! `cargo bench -p membrane-tasks --bench cost`: the cost stage of the control step, the task
//! cost `J(x)` of K x T = 200 predicted states (the controller's batch at the paper's K = 100,
//! T = 2), one goal per step, for a tool of 400 model points (the loss is closed-form in the
//! points' moments, so the point count does not enter the per-state time).

use criterion::{Criterion, criterion_group, criterion_main};
use membrane_core::math::{Point3, Pose3, Vector3, planar_pose};
use membrane_tasks::config::CostWeights;
use membrane_tasks::cost::{Goal, PoseFrame, TaskCost};

fn bench(c: &mut Criterion) {
    let points: Vec<Point3> = (0..400)
        .map(|i| {
            let a = i as f64 * 0.37;
            Point3::new(0.008 * a.cos(), 0.008 * a.sin(), 0.12 * i as f64 / 400.0)
        })
        .collect();
    let weights = CostWeights {
        pose_weight: 1.0,
        wrench_weight: 1e-4,
    };
    let cost = TaskCost::new(weights, &points, &Pose3::translation(0.0, 0.0, 0.1)).expect("cost");
    let goals: Vec<_> = (0..2)
        .map(|t| {
            cost.prepare(&Goal {
                frame: PoseFrame::World,
                x_frame_tool: Pose3::translation(0.6, 0.01 * t as f64, 0.02),
                force_world_n: Vector3::new(0.0, 0.0, -2.0),
            })
        })
        .collect();
    let n = 200;
    let grasp: Vec<Pose3> = (0..n)
        .map(|k| Pose3::translation(0.6, 0.0001 * k as f64, 0.15))
        .collect();
    let tool: Vec<Pose3> = (0..n)
        .map(|k| planar_pose(0.001, -0.08, 0.002 * k as f64))
        .collect();
    let wrench: Vec<[f64; 6]> = (0..n)
        .map(|k| [0.1, 0.2, -1.0 - 0.01 * k as f64, 0.0, 0.01, 0.0])
        .collect();
    let mut out = vec![0.0; n];
    c.bench_function("task_cost_200_states", |b| {
        b.iter(|| {
            cost.cost_batch(&goals, &grasp, &tool, &wrench, &mut out)
                .expect("batch");
            std::hint::black_box(&out);
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
