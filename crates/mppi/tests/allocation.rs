//! `Mppi::command` allocates nothing: a counting global allocator checks it.
// A global allocator needs `unsafe impl GlobalAlloc`; it only forwards to `System`.
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::f64::consts::PI;

use common::{ArriveAtRest, DoubleIntegrator, PositionCost};
use membrane_mppi::classic::{Pendulum, PendulumCost};
use membrane_mppi::{Bounds, Covariance, Mppi, MppiConfig, Smoothing};

thread_local! {
    // Const-initialised and without a destructor, so reading it never allocates.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: every call forwards to `System` with the caller's arguments unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: forwarded contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded contract.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: forwarded contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: forwarded contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by this thread while `f` runs.
fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

#[test]
fn command_does_not_allocate() {
    // Plain, with bounds, null action, several commands per call.
    let config = MppiConfig {
        num_samples: 100,
        horizon: 15,
        u_bounds: Some(Bounds::symmetric(&[2.0]).unwrap()),
        sample_null_action: true,
        u_per_command: 2,
        ..MppiConfig::new(2, Covariance::diagonal(&[10.0]).unwrap())
    };
    let mut mppi = Mppi::new(config, Pendulum::default(), PendulumCost).unwrap();
    let n = allocations_in(|| {
        for _ in 0..5 {
            mppi.command(&[PI, 1.0]).unwrap();
            mppi.refine(&[PI, 1.0]).unwrap();
        }
    });
    assert_eq!(n, 0, "plain");

    // Smooth, full covariance, M = 3 rollouts with variance cost, terminal cost.
    let config = MppiConfig {
        num_samples: 50,
        horizon: 10,
        rollout_samples: 3,
        rollout_var_cost: 1.0,
        noise_abs_cost: true,
        smooth: Some(Smoothing {
            action_bounds: Some(Bounds::symmetric(&[1.0]).unwrap()),
            ..Smoothing::default()
        }),
        ..MppiConfig::new(2, Covariance::full(1, &[0.5]).unwrap())
    };
    let cost = PositionCost {
        target_m: 1.0,
        w_v: 0.1,
    };
    let terminal = ArriveAtRest {
        target_m: 1.0,
        w: 1.0,
    };
    let mut mppi = Mppi::new(config, DoubleIntegrator { dt_s: 0.1 }, cost)
        .unwrap()
        .with_terminal_cost(terminal);
    let n = allocations_in(|| {
        for _ in 0..5 {
            mppi.command(&[0.0, 0.0]).unwrap();
        }
    });
    assert_eq!(n, 0, "smooth with rollouts");

    // The counter does count.
    assert!(allocations_in(|| drop(mppi.nominal_rollouts(&[0.0, 0.0], 2).unwrap())) > 0);
}
