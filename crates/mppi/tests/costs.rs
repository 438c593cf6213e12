//! The cost options change what they should: `noise_abs_cost`, `sample_null_action`, the
//! variance cost over M rollouts; and failures surface as errors.

use membrane_mppi::classic::{Integrator, ToTarget};
use membrane_mppi::{
    Batch, BatchBuf, BatchMut, Covariance, Dynamics, Mppi, MppiConfig, MppiError, Result,
    RunningCost,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Every state costs the same.
struct Flat;

impl RunningCost for Flat {
    fn cost(&mut self, _x: Batch<'_>, _u: Batch<'_>, _t: usize, c: &mut [f64]) -> Result<()> {
        c.fill(1.0);
        Ok(())
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Mean nominal action after a few refinements from a nominal sequence of ones, when every
/// state costs the same.
fn drift_under_flat_cost(noise_abs_cost: bool) -> f64 {
    let config = MppiConfig {
        num_samples: 200,
        horizon: 10,
        initial_nominal: Some(BatchBuf::repeat_row(&[1.0], 10).unwrap()),
        noise_abs_cost,
        seed: 2,
        ..MppiConfig::new(1, Covariance::diagonal(&[1.0]).unwrap())
    };
    let mut mppi = Mppi::new(config, Integrator, Flat).unwrap();
    for _ in 0..3 {
        mppi.refine(&[0.0]).unwrap();
    }
    mean(mppi.nominal_actions().as_slice())
}

#[test]
fn noise_abs_cost_removes_the_pull_towards_zero() {
    // The original action cost lambda U Sigma^-1 noise favours noise against U: with flat
    // state costs the nominal sequence collapses to zero. With |noise| it stays put.
    let original = drift_under_flat_cost(false);
    let abs = drift_under_flat_cost(true);
    assert!(
        original.abs() < 0.2,
        "original cost left the mean at {original}"
    );
    assert!((abs - 1.0).abs() < 0.2, "abs cost moved the mean to {abs}");
}

/// `100 |u|^2`: only the null action is free.
struct ActionCost;

impl RunningCost for ActionCost {
    fn cost(&mut self, _x: Batch<'_>, u: Batch<'_>, _t: usize, c: &mut [f64]) -> Result<()> {
        for (c, u) in c.iter_mut().zip(u.rows()) {
            *c = 100.0 * u.iter().map(|v| v * v).sum::<f64>();
        }
        Ok(())
    }
}

fn first_command(sample_null_action: bool) -> (f64, Mppi<Integrator, ActionCost>) {
    let config = MppiConfig {
        num_samples: 50,
        horizon: 5,
        lambda: 0.01,
        initial_nominal: Some(BatchBuf::repeat_row(&[0.0, 0.0], 5).unwrap()),
        sample_null_action,
        ..MppiConfig::new(2, Covariance::diagonal(&[0.5, 0.5]).unwrap())
    };
    let mut mppi = Mppi::new(config, Integrator, ActionCost).unwrap();
    let u = mppi.refine(&[0.0, 0.0]).unwrap();
    let norm = u.row(0).iter().map(|v| v.abs()).sum();
    (norm, mppi)
}

#[test]
fn null_action_is_sample_zero_and_wins_when_it_is_best() {
    let (with_null, mppi) = first_command(true);
    for t in 0..5 {
        assert_eq!(mppi.sampled_actions().get(0, t), &[0.0, 0.0]);
    }
    assert!(mppi.sample_weights()[0] > 0.999);
    assert!(
        with_null < 1e-12,
        "command with the null action: {with_null}"
    );
    let (without, mppi) = first_command(false);
    assert!(mppi.sampled_actions().get(0, 0) != [0.0, 0.0]);
    assert!(without > 1e-3, "command without the null action: {without}");
}

/// `x' = x + |u| w` with `w ~ N(0, 1)` for `u > 0`, `x' = x` otherwise: both sides have the
/// same expected cost `x`, only `u > 0` is risky.
struct RiskyWhenPositive(ChaCha8Rng);

impl Dynamics for RiskyWhenPositive {
    fn step(
        &mut self,
        x: Batch<'_>,
        u: Batch<'_>,
        _t: usize,
        mut next: BatchMut<'_>,
    ) -> Result<()> {
        for ((n, x), u) in next
            .as_mut_slice()
            .iter_mut()
            .zip(x.as_slice())
            .zip(u.as_slice())
        {
            let w: f64 = StandardNormal.sample(&mut self.0);
            *n = if *u > 0.0 { x + u * w } else { *x };
        }
        Ok(())
    }
}

/// The state itself.
struct Linear;

impl RunningCost for Linear {
    fn cost(&mut self, x: Batch<'_>, _u: Batch<'_>, _t: usize, c: &mut [f64]) -> Result<()> {
        c.copy_from_slice(x.as_slice());
        Ok(())
    }
}

fn mean_nominal_with_variance_cost(rollout_var_cost: f64) -> f64 {
    let config = MppiConfig {
        num_samples: 100,
        horizon: 5,
        lambda: 0.5,
        initial_nominal: Some(BatchBuf::repeat_row(&[0.0], 5).unwrap()),
        rollout_samples: 8,
        rollout_var_cost,
        seed: 4,
        ..MppiConfig::new(1, Covariance::diagonal(&[0.25]).unwrap())
    };
    let dynamics = RiskyWhenPositive(ChaCha8Rng::seed_from_u64(9));
    let mut mppi = Mppi::new(config, dynamics, Linear).unwrap();
    for _ in 0..10 {
        mppi.refine(&[0.0]).unwrap();
    }
    assert_eq!(mppi.sampled_states().n_samples(), 800);
    mean(mppi.nominal_actions().as_slice())
}

#[test]
fn variance_cost_over_rollouts_avoids_the_risky_side() {
    // Exponential weighting of noisy costs is risk-seeking: lucky rollouts of the risky side
    // dominate. The variance cost turns that around.
    let risk_neutral = mean_nominal_with_variance_cost(0.0);
    let risk_averse = mean_nominal_with_variance_cost(5.0);
    assert!(risk_averse < 0.0, "with variance cost: {risk_averse}");
    assert!(
        risk_averse < risk_neutral - 0.1,
        "with variance cost {risk_averse}, without {risk_neutral}"
    );
}

/// Fails, or returns NaN for the first `nan_rows` rows.
struct Faulty {
    fail: bool,
    nan_rows: usize,
}

#[derive(Debug, thiserror::Error)]
#[error("network on fire")]
struct Fire;

impl Dynamics for Faulty {
    fn step(&mut self, x: Batch<'_>, u: Batch<'_>, t: usize, mut next: BatchMut<'_>) -> Result<()> {
        if self.fail {
            return Err(MppiError::model(Fire));
        }
        Integrator.step(x, u, t, BatchMut::new(next.as_mut_slice(), x.n_rows(), 1)?)?;
        for row in next.rows_mut().take(self.nan_rows) {
            row[0] = f64::NAN;
        }
        Ok(())
    }
}

fn faulty(fail: bool, nan_rows: usize) -> Mppi<Faulty, ToTarget> {
    let config = MppiConfig {
        num_samples: 10,
        horizon: 3,
        ..MppiConfig::new(1, Covariance::diagonal(&[0.1]).unwrap())
    };
    Mppi::new(config, Faulty { fail, nan_rows }, ToTarget(vec![1.0])).unwrap()
}

#[test]
fn failures_are_errors_and_nan_samples_get_no_weight() {
    let err = faulty(true, 0).command(&[0.0]).unwrap_err();
    assert!(matches!(err, MppiError::Model { .. }));
    assert_eq!(err.to_string(), "model failed: network on fire");

    let err = faulty(false, 10).command(&[0.0]).unwrap_err();
    assert!(matches!(err, MppiError::NonFiniteCosts { num_samples: 10 }));

    let mut mppi = faulty(false, 3);
    let u = mppi.command(&[0.0]).unwrap().get(0, 0);
    assert!(u.is_finite());
    assert_eq!(&mppi.sample_weights()[..3], &[0.0; 3]);
    assert!((mppi.sample_weights().iter().sum::<f64>() - 1.0).abs() < 1e-12);

    assert!(matches!(
        mppi.command(&[0.0, 1.0]),
        Err(MppiError::Shape {
            what: "state",
            expected: 1,
            got: 2
        })
    ));
}

#[test]
fn inconsistent_configs_are_refused() {
    let base = || MppiConfig::new(1, Covariance::diagonal(&[0.1]).unwrap());
    let refuse = |config: MppiConfig| Mppi::new(config, Integrator, ToTarget(vec![0.0])).is_err();
    assert!(refuse(MppiConfig {
        lambda: 0.0,
        ..base()
    }));
    assert!(refuse(MppiConfig {
        num_samples: 0,
        ..base()
    }));
    assert!(refuse(MppiConfig {
        u_per_command: 20,
        ..base()
    }));
    assert!(refuse(MppiConfig {
        noise_mu: Some(vec![0.0, 0.0]),
        ..base()
    }));
    assert!(refuse(MppiConfig {
        initial_nominal: Some(BatchBuf::repeat_row(&[0.0], 3).unwrap()),
        ..base()
    }));
    assert!(refuse(MppiConfig {
        u_scale: f64::NAN,
        ..base()
    }));
    assert!(matches!(
        Mppi::new(
            MppiConfig {
                lambda: -1.0,
                ..base()
            },
            Integrator,
            ToTarget(vec![0.0])
        ),
        Err(MppiError::InvalidParameter { name: "lambda", .. })
    ));
}
