//! Steady-state batches allocate nothing: counted with a global allocator.

mod common;

use membrane_core::DeformationMap;
use membrane_core::math::planar_pose;
use membrane_core::processing::avg_pool;
use membrane_observation::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_estimates_do_not_allocate() {
    let tool = common::marker();
    let m = ObservationModel::with_nominal_rest(
        &tool,
        membrane_scene::GripperModel::load_default().unwrap(),
        ObservationConfig::default(),
    )
    .unwrap();
    let maps: Vec<[DeformationMap; 2]> = (0..24)
        .map(|i| {
            let truth = planar_pose(0.0005 * i as f64 - 0.006, 0.002, 0.04 * i as f64 - 0.5);
            let full = common::render(&m, &tool, &truth, 0.025);
            [
                avg_pool(&full[0], 7).unwrap(),
                avg_pool(&full[1], 7).unwrap(),
            ]
        })
        .collect();
    let zero = DeformationMap::zeros(25, 20);
    let mut inputs: Vec<ObservationInput<'_>> = maps
        .iter()
        .map(|p| ObservationInput::new(Deformation::Pooled([&p[0], &p[1]]), 0.025))
        .collect();
    inputs.push(ObservationInput::new(
        Deformation::Pooled([&zero, &zero]),
        0.025,
    ));

    // One thread's path: no allocation at all.
    let mut scratch = m.scratch();
    for (i, x) in inputs.iter().enumerate() {
        let _ = m.estimate_with(x, i as u64, &mut scratch);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for (i, x) in inputs.iter().enumerate() {
        let _ = m.estimate_with(x, i as u64, &mut scratch);
    }
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed) - before, 0);

    // The batch: warm the pool's buffers, then count. rayon's scheduler may allocate a few
    // job-queue blocks of its own; the estimates themselves add nothing per state.
    let mut out = Vec::with_capacity(inputs.len());
    for _ in 0..3 {
        m.estimate_batch(&inputs, 1, &mut out);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..10 {
        m.estimate_batch(&inputs, 1, &mut out);
    }
    let per_batch = (ALLOCATIONS.load(Ordering::Relaxed) - before) as f64 / 10.0;
    assert!(per_batch < 2.0, "{per_batch} allocations per batch");
    assert!(out.iter().filter(|r| r.is_ok()).count() >= 20);
}
