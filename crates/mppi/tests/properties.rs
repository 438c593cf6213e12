//! Invariants: actions never leave their bounds; the same seed gives the same commands.

use std::f64::consts::PI;

use membrane_mppi::classic::{Integrator, ToTarget};
use membrane_mppi::classic::{Pendulum, PendulumCost};
use membrane_mppi::{Bounds, Covariance, Mppi, MppiConfig, Smoothing};
use proptest::prelude::*;

/// Per-dimension `(min, max)` bounds, a lower bound in [-3, 1] and a width in [0.01, 3]
/// (so zero may lie outside, which the null action must respect too).
fn bounds(nu: usize) -> impl Strategy<Value = Bounds> {
    proptest::collection::vec((-3.0..1.0f64, 0.01..3.0f64), nu).prop_map(|dims| {
        let (min, max) = dims.iter().map(|(lo, w)| (*lo, lo + w)).unzip();
        Bounds::new(min, max).unwrap()
    })
}

#[derive(Debug, Clone)]
struct Case {
    bounds: Bounds,
    variances: Vec<f64>,
    target: Vec<f64>,
    smooth: bool,
    sample_null_action: bool,
    noise_abs_cost: bool,
    u_per_command: usize,
    seed: u64,
}

fn case() -> impl Strategy<Value = Case> {
    (1usize..=3).prop_flat_map(|nu| {
        (
            bounds(nu),
            proptest::collection::vec(0.01..10.0f64, nu),
            proptest::collection::vec(-5.0..5.0f64, nu),
            any::<bool>(),
            any::<bool>(),
            any::<bool>(),
            1usize..=4,
            any::<u64>(),
        )
            .prop_map(
                |(bounds, variances, target, smooth, null, abs, u_per_command, seed)| Case {
                    bounds,
                    variances,
                    target,
                    smooth,
                    sample_null_action: null,
                    noise_abs_cost: abs,
                    u_per_command,
                    seed,
                },
            )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn actions_never_leave_the_bounds(case in case()) {
        let nu = case.bounds.dim();
        let base = MppiConfig::new(nu, Covariance::diagonal(&case.variances).unwrap());
        let config = if case.smooth {
            MppiConfig {
                smooth: Some(Smoothing {
                    delta_t: 0.2,
                    w_action_seq_cost: 0.5,
                    action_bounds: Some(case.bounds.clone()),
                }),
                ..base
            }
        } else {
            MppiConfig { u_bounds: Some(case.bounds.clone()), ..base }
        };
        let config = MppiConfig {
            num_samples: 16,
            horizon: 4,
            lambda: 0.5,
            sample_null_action: case.sample_null_action,
            noise_abs_cost: case.noise_abs_cost,
            u_per_command: case.u_per_command,
            seed: case.seed,
            ..config
        };
        let mut mppi = Mppi::new(config, Integrator, ToTarget(case.target.clone())).unwrap();
        let mut x = vec![0.0; nu];
        for _ in 0..4 {
            let cmd = mppi.command(&x).unwrap();
            prop_assert_eq!(cmd.n_rows(), case.u_per_command);
            for u in cmd.rows() {
                prop_assert!(case.bounds.contains(u), "command {:?} outside {:?}", u, case.bounds);
            }
            let u0 = cmd.row(0).to_vec();
            for u in mppi.nominal_actions().rows() {
                prop_assert!(case.bounds.contains(u), "nominal {:?}", u);
            }
            let sampled = mppi.sampled_actions();
            for t in 0..sampled.horizon() {
                for u in sampled.step(t).rows() {
                    prop_assert!(case.bounds.contains(u), "sample {:?} at step {}", u, t);
                }
            }
            for (xi, ui) in x.iter_mut().zip(&u0) {
                *xi += ui;
            }
        }
    }
}

fn pendulum_commands(seed: u64, smooth: bool) -> Vec<f64> {
    let pendulum = Pendulum::default();
    let config = MppiConfig {
        num_samples: 50,
        horizon: 10,
        u_bounds: Some(Bounds::symmetric(&[2.0]).unwrap()),
        smooth: smooth.then(Smoothing::default),
        seed,
        ..MppiConfig::new(2, Covariance::diagonal(&[10.0]).unwrap())
    };
    let mut mppi = Mppi::new(config, pendulum.clone(), PendulumCost).unwrap();
    let mut x = [PI, 1.0];
    let mut out = Vec::new();
    for _ in 0..30 {
        let u = mppi.command(&x).unwrap().get(0, 0);
        out.push(u);
        x = pendulum.step_one(&x, u);
    }
    mppi.reset();
    out.extend_from_slice(mppi.nominal_actions().as_slice());
    out
}

#[test]
fn same_seed_same_commands() {
    for smooth in [false, true] {
        let a = pendulum_commands(42, smooth);
        let b = pendulum_commands(42, smooth);
        // Bit for bit.
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_ne!(a, pendulum_commands(43, smooth));
    }
}
