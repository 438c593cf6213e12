//! Closed-loop control: the controller reaches and holds its targets.

mod common;

use std::f64::consts::PI;

use common::{ArriveAtRest, DoubleIntegrator, PositionCost};
use membrane_mppi::classic::{Integrator, Pendulum, PendulumCost, ToTarget, angle_normalize};
use membrane_mppi::{
    Batch, BatchBuf, BatchMut, Bounds, Covariance, Dynamics, Mppi, MppiConfig, Result, Smoothing,
};

fn double_integrator_config(seed: u64) -> MppiConfig {
    MppiConfig {
        num_samples: 200,
        horizon: 20,
        lambda: 0.1,
        u_bounds: Some(Bounds::symmetric(&[1.0]).unwrap()),
        seed,
        ..MppiConfig::new(2, Covariance::diagonal(&[0.5]).unwrap())
    }
}

/// Runs `steps` commands on the double integrator from rest at 0; returns the final state and
/// the applied accelerations.
fn run_double_integrator(config: MppiConfig, steps: usize) -> ([f64; 2], Vec<f64>) {
    let plant = DoubleIntegrator { dt_s: 0.1 };
    let cost = PositionCost {
        target_m: 1.0,
        w_v: 0.1,
    };
    let terminal = ArriveAtRest {
        target_m: 1.0,
        w: 10.0,
    };
    let mut mppi = Mppi::new(config, DoubleIntegrator { dt_s: 0.1 }, cost)
        .unwrap()
        .with_terminal_cost(terminal);
    let mut x = [0.0, 0.0];
    let mut applied = Vec::new();
    for _ in 0..steps {
        let a = mppi.command(&x).unwrap().get(0, 0);
        applied.push(a);
        x = plant.step_one(&x, a);
    }
    (x, applied)
}

#[test]
fn double_integrator_reaches_its_target_and_stops() {
    let (x, applied) = run_double_integrator(double_integrator_config(3), 80);
    assert!((x[0] - 1.0).abs() < 0.05, "position {}", x[0]);
    assert!(x[1].abs() < 0.05, "velocity {}", x[1]);
    assert!(applied.iter().all(|a| a.abs() <= 1.0));
}

#[test]
fn pendulum_swings_up_and_holds() {
    let pendulum = Pendulum::default();
    let config = MppiConfig {
        num_samples: 100,
        horizon: 15,
        lambda: 1.0,
        u_bounds: Some(Bounds::symmetric(&[2.0]).unwrap()),
        seed: 11,
        ..MppiConfig::new(2, Covariance::diagonal(&[10.0]).unwrap())
    };
    let mut mppi = Mppi::new(config, pendulum.clone(), PendulumCost).unwrap();
    let mut x = [PI, 1.0];
    let mut angles = Vec::new();
    for _ in 0..120 {
        let u = mppi.command(&x).unwrap().get(0, 0);
        x = pendulum.step_one(&x, u);
        angles.push(angle_normalize(x[0]));
    }
    // It must actually swing (leave the bottom), then hold the top for the last 2 s.
    assert!(angles.iter().any(|a| a.abs() < 1.0));
    let held = &angles[80..];
    assert!(
        held.iter().all(|a| a.abs() < 0.1),
        "max angle from upright over the last 40 steps: {}",
        held.iter().fold(0.0_f64, |m, a| m.max(a.abs()))
    );
}

fn total_variation(actions: &[f64]) -> f64 {
    actions.windows(2).map(|w| (w[1] - w[0]).abs()).sum()
}

fn smooth_config(w_action_seq_cost: f64, seed: u64) -> MppiConfig {
    MppiConfig {
        // Noise on the action derivative, integrated over delta_t.
        noise_sigma: Covariance::diagonal(&[1.0]).unwrap(),
        u_bounds: None,
        smooth: Some(Smoothing {
            delta_t: 0.1,
            w_action_seq_cost,
            action_bounds: Some(Bounds::symmetric(&[1.0]).unwrap()),
        }),
        ..double_integrator_config(seed)
    }
}

#[test]
fn smooth_variant_reaches_the_target_with_smoother_actions() {
    let (x_plain, a_plain) = run_double_integrator(double_integrator_config(4), 80);
    let (x_smooth, a_smooth) = run_double_integrator(smooth_config(1.0, 4), 80);
    let (_, a_less_smooth) = run_double_integrator(smooth_config(0.1, 4), 80);
    assert!((x_plain[0] - 1.0).abs() < 0.05);
    assert!(
        (x_smooth[0] - 1.0).abs() < 0.05,
        "smooth final state {x_smooth:?}"
    );
    assert!(x_smooth[1].abs() < 0.05, "smooth final state {x_smooth:?}");
    assert!(a_smooth.iter().all(|a| a.abs() <= 1.0));
    let tv_plain = total_variation(&a_plain);
    let tv_smooth = total_variation(&a_smooth);
    let tv_less_smooth = total_variation(&a_less_smooth);
    assert!(
        tv_smooth < 0.5 * tv_plain,
        "total variation smooth {tv_smooth} vs plain {tv_plain}"
    );
    // The action-change cost is what makes the difference.
    assert!(
        tv_smooth < tv_less_smooth,
        "total variation w = 1: {tv_smooth}, w = 0.1: {tv_less_smooth}"
    );
}

#[test]
fn u_scale_and_u_per_command() {
    // Commands and bounds are unscaled; the model sees u_scale times them.
    let config = MppiConfig {
        num_samples: 100,
        horizon: 5,
        lambda: 0.1,
        u_bounds: Some(Bounds::symmetric(&[0.05]).unwrap()),
        u_scale: 10.0,
        u_per_command: 3,
        ..MppiConfig::new(1, Covariance::diagonal(&[0.001]).unwrap())
    };
    let mut mppi = Mppi::new(config, Integrator, ToTarget(vec![2.0])).unwrap();
    let mut x = [0.0];
    for _ in 0..20 {
        let cmd = mppi.command(&x).unwrap();
        assert_eq!((cmd.n_rows(), cmd.dim()), (3, 1));
        assert!(cmd.as_slice().iter().all(|u| u.abs() <= 0.05));
        x[0] += 10.0 * cmd.get(0, 0);
    }
    assert!((x[0] - 2.0).abs() < 0.1, "x = {}", x[0]);
    let last = mppi.sampled_states().last_step().unwrap();
    // Some rollout moved further than unscaled actions could (5 steps of 0.05).
    assert!(last.rows().any(|r| (r[0] - x[0]).abs() > 0.3));
}

/// Records the steps it is called with, and applies `x' = x + u`.
struct StepRecorder(Vec<usize>);

impl Dynamics for StepRecorder {
    fn step(&mut self, x: Batch<'_>, u: Batch<'_>, t: usize, next: BatchMut<'_>) -> Result<()> {
        self.0.push(t);
        Integrator.step(x, u, t, next)
    }
}

#[test]
fn horizon_changes_reset_rollouts_and_step_index() {
    let init = BatchBuf::repeat_row(&[0.25], 6).unwrap();
    let config = MppiConfig {
        num_samples: 20,
        horizon: 6,
        u_init: Some(vec![0.5]),
        initial_nominal: Some(init.clone()),
        ..MppiConfig::new(1, Covariance::diagonal(&[0.1]).unwrap())
    };
    let mut mppi = Mppi::new(config, StepRecorder(Vec::new()), ToTarget(vec![1.0])).unwrap();
    assert_eq!(mppi.nominal_actions(), init.view());

    mppi.command(&[0.0]).unwrap();
    assert_eq!(mppi.dynamics().0, vec![0, 1, 2, 3, 4, 5]);

    // The rollout of the nominal sequence is the plain integral of its actions.
    let rollouts = mppi.nominal_rollouts(&[0.0], 2).unwrap();
    let view = rollouts.view();
    assert_eq!((view.n_samples(), view.horizon(), view.dim()), (2, 6, 1));
    let mut x = 0.0;
    for (t, u) in mppi.nominal_actions().as_slice().iter().enumerate() {
        x += u;
        assert!((view.get(1, t)[0] - x).abs() < 1e-12);
    }

    mppi.change_horizon(3).unwrap();
    assert_eq!(mppi.nominal_actions().n_rows(), 3);
    let kept = mppi.nominal_actions().as_slice().to_vec();
    mppi.change_horizon(5).unwrap();
    assert_eq!(&mppi.nominal_actions().as_slice()[..3], &kept[..]);
    assert_eq!(&mppi.nominal_actions().as_slice()[3..], &[0.5, 0.5]);
    mppi.dynamics_mut().0.clear();
    mppi.command(&[0.0]).unwrap();
    assert_eq!(mppi.dynamics().0, vec![0, 1, 2, 3, 4]);
    assert_eq!(mppi.sampled_actions().horizon(), 5);

    // Reset goes back to the initial sequence, at the current horizon.
    mppi.reset();
    // Truncated to 3 steps, then extended with u_init, like the nominal sequence.
    assert_eq!(
        mppi.nominal_actions().as_slice(),
        &[0.25, 0.25, 0.25, 0.5, 0.5]
    );
    assert!(mppi.change_horizon(0).is_err());
}

#[test]
fn per_sample_start_states() {
    // Half the samples start at -1, half at +1: the average pull is towards the target 0.5.
    let config = MppiConfig {
        num_samples: 50,
        horizon: 4,
        ..MppiConfig::new(1, Covariance::diagonal(&[0.1]).unwrap())
    };
    let mut mppi = Mppi::new(config, Integrator, ToTarget(vec![0.5])).unwrap();
    let starts: Vec<f64> = (0..50)
        .map(|k| if k % 2 == 0 { -1.0 } else { 1.0 })
        .collect();
    let starts = Batch::new(&starts, 50, 1).unwrap();
    mppi.refine(starts).unwrap();
    let first = mppi.sampled_states().step(0);
    for k in 0..50 {
        let u = mppi.sampled_actions().get(k, 0)[0];
        assert!((first.get(k, 0) - (starts.get(k, 0) + u)).abs() < 1e-12);
    }
    // The wrong number of rows is refused.
    let short = Batch::new(&[0.0; 10], 10, 1).unwrap();
    assert!(mppi.refine(short).is_err());
}

#[test]
fn narrowed_control_bounds_hold_from_the_next_command() {
    let cost = PositionCost {
        target_m: 1.0,
        w_v: 0.1,
    };
    let plant = DoubleIntegrator { dt_s: 0.1 };
    let mut mppi = Mppi::new(
        double_integrator_config(5),
        DoubleIntegrator { dt_s: 0.1 },
        cost,
    )
    .unwrap()
    .with_terminal_cost(ArriveAtRest {
        target_m: 1.0,
        w: 10.0,
    });
    let mut x = [0.0, 0.0];
    // Far from the target the controller pushes at its bound.
    let a = mppi.command(&x).unwrap().get(0, 0);
    assert!(a > 0.5, "first push {a}");
    x = plant.step_one(&x, a);
    mppi.set_u_bounds(Some(Bounds::symmetric(&[0.2]).unwrap()))
        .unwrap();
    let nominal = mppi.nominal_actions().as_slice().to_vec();
    assert!(
        nominal.iter().all(|u| u.abs() <= 0.2),
        "nominal {nominal:?}"
    );
    let mut pushes = Vec::new();
    for _ in 0..10 {
        let a = mppi.command(&x).unwrap().get(0, 0);
        pushes.push(a);
        x = plant.step_one(&x, a);
    }
    assert!(pushes.iter().all(|a| a.abs() <= 0.2), "{pushes:?}");
    assert!(
        pushes.iter().any(|a| *a > 0.15),
        "still pushing: {pushes:?}"
    );
    mppi.set_u_bounds(Some(Bounds::symmetric(&[1.0]).unwrap()))
        .unwrap();
    let a = mppi.command(&x).unwrap().get(0, 0);
    assert!(a.abs() > 0.2, "widened again: {a}");
    assert!(
        mppi.set_u_bounds(Some(Bounds::symmetric(&[1.0, 1.0]).unwrap()))
            .is_err()
    );
}
