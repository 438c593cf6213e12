//! One full transition of the simulated world: an action executed in substeps, then two ToF
//! frames and one F/T sample; plus its parts (membrane solves, mechanics, rendering).
//!
//! `random/drawing` and `random/pivoting` run seeded random actions drawn uniformly from the
//! tasks' action spaces (`assets/config/tasks/*.toml`) on the tasks' start states
//! (`membrane_sim::experiments::random_actions`). Each iteration is one episode of
//! [`EPISODE`] transitions (fewer if the tool drops): divide the time by it.

// criterion_group! generates an undocumented public function.
#![allow(missing_docs)]

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use membrane_core::GripperAction;
use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::math::{Pose3, Vector3};
use membrane_scene::{GripperModel, ToolBuilder};
use membrane_sim::experiments::random_actions::{StartState, random_actions, run_transitions};
use membrane_sim::{InkedSurface, SimConfig, World};
use membrane_tasks::TaskName;
use std::hint::black_box;

/// A marker grasped fingertips-down with `width_m`, pressed on the whiteboard.
fn drawing_world(width_m: f64) -> World {
    let mut world = World::new(
        SimConfig::soft_bubble().unwrap(),
        GripperModel::load_default().unwrap(),
        1,
    )
    .unwrap();
    world.set_surface(Some(InkedSurface::load("whiteboard").unwrap()));
    let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01)
        .mass_kg(0.015)
        .build()
        .unwrap();
    let x =
        Pose3::translation(0.0, 0.0, 0.066) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    world
        .grasp(marker, x, width_m, InHandPose::default())
        .unwrap();
    world
        .execute(GripperAction::new(width_m, 0.0, 0.003, 0.0))
        .unwrap();
    world
}

/// Transitions per benchmarked episode (the paper's pivoting collection runs five).
const EPISODE: usize = 5;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("random");
    for (task, start) in [
        (TaskName::Drawing, StartState::MarkerOnBoard),
        (TaskName::Pivoting, StartState::ProbeOnTable),
    ] {
        let bounds = task.action_bounds().unwrap();
        let starts = [start.world(0).unwrap(), start.world(1).unwrap()];
        let mut seed = 0u64;
        group.bench_function(task.as_str(), |b| {
            b.iter_batched(
                || {
                    seed += 1;
                    let start = &starts[(seed % 2) as usize];
                    (start.clone(), random_actions(&bounds, EPISODE, seed))
                },
                |(mut w, actions)| black_box(run_transitions(&mut w, &actions).unwrap()),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
    // A drawing-sized action: 10 mm along the board, 2 mm down, 1 deg, width change 2 mm.
    let base = drawing_world(0.032);
    let action = GripperAction::new(0.034, 0.010, 0.002, 1.0f64.to_radians());
    c.bench_function("transition", |b| {
        b.iter_batched(
            || base.clone(),
            |mut w| {
                w.execute(action).unwrap();
                let frames = w.render_both();
                let ft = w.read_ft();
                black_box((frames, ft))
            },
            BatchSize::SmallInput,
        )
    });
    // The hard case: a loose grasp (25 mm) where the pressed marker buckles over in the hand,
    // so the equilibrium solves fail and substeps are split.
    let loose = drawing_world(0.025);
    let loose_action = GripperAction::new(0.027, 0.010, 0.002, 1.0f64.to_radians());
    c.bench_function("transition_buckling", |b| {
        b.iter_batched(
            || loose.clone(),
            |mut w| {
                w.execute(loose_action).unwrap();
                let frames = w.render_both();
                let ft = w.read_ft();
                black_box((frames, ft))
            },
            BatchSize::SmallInput,
        )
    });
    c.bench_function("part/action_substeps", |b| {
        b.iter_batched(
            || base.clone(),
            |mut w| {
                w.execute(action).unwrap();
                black_box(w.ground_truth())
            },
            BatchSize::SmallInput,
        )
    });
    c.bench_function("part/membrane_solves_one_substep", |b| {
        b.iter_batched(
            || base.clone(),
            |mut w| {
                let tool = w.tool().unwrap().clone();
                let q = w.ground_truth().in_hand.unwrap();
                black_box(w.place_tool(tool, 0.026, q))
            },
            BatchSize::SmallInput,
        )
    });
    c.bench_function("part/render_two_frames", |b| {
        let mut w = base.clone();
        b.iter(|| black_box(w.render_both()))
    });
    c.bench_function("part/render_one_frame", |b| {
        let mut w = base.clone();
        b.iter(|| black_box(w.render(Side::Left, true)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
