//! `Mppi::command` timings for the three figures of `docs/mppi.md` ("Figures").
//!
//! `cargo bench -p membrane-mppi --bench mppi`
//!
//! Each figure is measured twice: wall-clock time (criterion's default), and the time this
//! thread spent on a CPU (Linux's `/proc/thread-self/schedstat`), which stays meaningful on a
//! machine shared with other jobs. Where `/proc` is missing the second falls back to wall time.

use std::f64::consts::PI;
use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, criterion_main};
use membrane_mppi::classic::{Integrator, Pendulum, PendulumCost, ToTarget};
use membrane_mppi::{Bounds, Covariance, Dynamics, Mppi, MppiConfig, RunningCost};

/// This thread's time on a CPU so far, if the kernel tells.
fn thread_cpu_time() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns = stat.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

/// Benches `command` from `state`, by wall clock and by on-CPU time.
fn bench_command<D: Dynamics, C: RunningCost>(
    c: &mut Criterion,
    name: &str,
    mut mppi: Mppi<D, C>,
    state: &[f64],
) {
    c.bench_function(name, |b| {
        b.iter(|| black_box(mppi.command(black_box(state)).expect("command").get(0, 0)))
    });
    // The kernel's count moves in scheduler ticks (a few ms): long, equal samples.
    let mut group = c.benchmark_group("on-CPU time");
    group
        .sampling_mode(SamplingMode::Flat)
        .sample_size(40)
        .measurement_time(Duration::from_secs(8));
    group.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let (cpu, wall) = (thread_cpu_time(), Instant::now());
            for _ in 0..iters {
                black_box(mppi.command(black_box(state)).expect("command").get(0, 0));
            }
            match (cpu, thread_cpu_time()) {
                (Some(start), Some(end)) => end.saturating_sub(start),
                _ => wall.elapsed(),
            }
        })
    });
    group.finish();
}

fn benches(c: &mut Criterion) {
    let trivial = MppiConfig {
        num_samples: 100,
        horizon: 2,
        u_bounds: Some(Bounds::symmetric(&[1.0]).expect("valid bounds")),
        ..MppiConfig::new(1, Covariance::diagonal(&[0.5]).expect("valid covariance"))
    };
    let mppi = Mppi::new(trivial, Integrator, ToTarget(vec![0.0])).expect("valid config");
    bench_command(c, "command trivial K=100 T=2", mppi, &[0.3]);

    for samples in [100, 1000] {
        let config = MppiConfig {
            num_samples: samples,
            horizon: 15,
            u_bounds: Some(Bounds::symmetric(&[2.0]).expect("valid bounds")),
            ..MppiConfig::new(2, Covariance::diagonal(&[10.0]).expect("valid covariance"))
        };
        let mppi = Mppi::new(config, Pendulum::default(), PendulumCost).expect("valid config");
        let name = format!("command pendulum K={samples} T=15");
        bench_command(c, &name, mppi, &[PI, 1.0]);
    }
}

/// A private module, so that the `pub fn` that `criterion_group!` writes needs no docs.
mod group {
    criterion::criterion_group!(mppi_benches, super::benches);
}
criterion_main!(group::mppi_benches);
