//! `Mppi::command` timings for issue 5's three figures.
//!
//! `CARGO_TARGET_DIR=/work/targets/release cargo bench -p membrane-mppi --bench mppi`

use std::f64::consts::PI;
use std::hint::black_box;

use criterion::{Criterion, criterion_main};
use membrane_mppi::classic::{Pendulum, PendulumCost};
use membrane_mppi::{
    Batch, BatchMut, Bounds, Covariance, Dynamics, Mppi, MppiConfig, Result, RunningCost,
};

/// The trivial batched dynamics `x' = x + u`.
struct Integrator;

impl Dynamics for Integrator {
    fn step(
        &mut self,
        x: Batch<'_>,
        u: Batch<'_>,
        _t: usize,
        mut next: BatchMut<'_>,
    ) -> Result<()> {
        let next = next.as_mut_slice();
        for ((n, x), u) in next.iter_mut().zip(x.as_slice()).zip(u.as_slice()) {
            *n = x + u;
        }
        Ok(())
    }
}

/// `|x|^2` to the origin.
struct Quadratic;

impl RunningCost for Quadratic {
    fn cost(&mut self, x: Batch<'_>, _u: Batch<'_>, _t: usize, c: &mut [f64]) -> Result<()> {
        for (c, x) in c.iter_mut().zip(x.rows()) {
            *c = x.iter().map(|v| v * v).sum();
        }
        Ok(())
    }
}

fn trivial(c: &mut Criterion) {
    let config = MppiConfig {
        num_samples: 100,
        horizon: 2,
        u_bounds: Some(Bounds::symmetric(&[1.0]).expect("valid bounds")),
        ..MppiConfig::new(1, Covariance::diagonal(&[0.5]).expect("valid covariance"))
    };
    let mut mppi = Mppi::new(config, Integrator, Quadratic).expect("valid config");
    let state = [0.3];
    c.bench_function("command trivial K=100 T=2", |b| {
        b.iter(|| black_box(mppi.command(black_box(&state)).expect("command").get(0, 0)))
    });
}

fn pendulum(c: &mut Criterion, samples: usize) {
    let config = MppiConfig {
        num_samples: samples,
        horizon: 15,
        u_bounds: Some(Bounds::symmetric(&[2.0]).expect("valid bounds")),
        ..MppiConfig::new(2, Covariance::diagonal(&[10.0]).expect("valid covariance"))
    };
    let mut mppi = Mppi::new(config, Pendulum::default(), PendulumCost).expect("valid config");
    let state = [PI, 1.0];
    c.bench_function(&format!("command pendulum K={samples} T=15"), |b| {
        b.iter(|| black_box(mppi.command(black_box(&state)).expect("command").get(0, 0)))
    });
}

fn benches(c: &mut Criterion) {
    trivial(c);
    pendulum(c, 100);
    pendulum(c, 1000);
}

/// A private module, so that the `pub fn` that `criterion_group!` writes needs no docs.
mod group {
    criterion::criterion_group!(mppi_benches, super::benches);
}
criterion_main!(group::mppi_benches);
