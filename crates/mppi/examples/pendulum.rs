//! Swing-up of the classic pendulum, the check pytorch_mppi runs on itself.
//!
//! `cargo run --release -p membrane-mppi --example pendulum -- [--samples 100] [--horizon 15]
//! [--steps 100] [--json]`
//!
//! Gym's pendulum (g = 10, m = 1, l = 1, dt = 0.05 s, torque clamped to 2 N m, velocity to
//! 8 rad/s) starts hanging at theta = pi rad with theta_dot = 1 rad/s; MPPI with lambda = 1 and
//! noise covariance 10 minimises `angle_normalize(theta)^2 + 0.1 theta_dot^2`. The pendulum
//! counts as upright within 0.1 rad of the top; `upright_at_step` is the first step from which
//! it stays there until the end (`null` if it does not).

use membrane_output::outln;
use std::f64::consts::PI;
use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use membrane_mppi::classic::{Pendulum, PendulumCost, angle_normalize};
use membrane_mppi::{Bounds, Covariance, Mppi, MppiConfig};

/// Angle from the top under which the pendulum counts as upright, rad.
const UPRIGHT_RAD: f64 = 0.1;

#[derive(Parser, Debug)]
#[command(about = "MPPI swing-up of gym's pendulum")]
struct Args {
    /// Number of sampled action sequences K.
    #[arg(long, default_value_t = 100)]
    samples: usize,
    /// Horizon T, in steps of 0.05 s.
    #[arg(long, default_value_t = 15)]
    horizon: usize,
    /// Number of control steps to run.
    #[arg(long, default_value_t = 100)]
    steps: usize,
    /// Seed of the controller's random generator.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

fn run() -> Result<()> {
    let args = Args::parse();
    let pendulum = Pendulum::default();
    let config = MppiConfig {
        num_samples: args.samples,
        horizon: args.horizon,
        lambda: 1.0,
        u_bounds: Some(Bounds::symmetric(&[pendulum.max_torque_n_m])?),
        seed: args.seed,
        ..MppiConfig::new(2, Covariance::diagonal(&[10.0])?)
    };
    let mut mppi = Mppi::new(config, pendulum.clone(), PendulumCost)?;

    let mut state = [PI, 1.0];
    let mut upright_at_step = None;
    let mut command_s = 0.0;
    for step in 0..args.steps {
        let start = Instant::now();
        let torque_n_m = mppi.command(&state)?.get(0, 0);
        command_s += start.elapsed().as_secs_f64();
        state = pendulum.step_one(&state, torque_n_m);
        if angle_normalize(state[0]).abs() < UPRIGHT_RAD {
            upright_at_step.get_or_insert(step);
        } else {
            upright_at_step = None;
        }
        if !args.json && step % 10 == 9 {
            outln!(
                "step {:4}  theta {:+.3} rad  theta_dot {:+.3} rad/s  torque {:+.3} N m",
                step + 1,
                angle_normalize(state[0]),
                state[1],
                torque_n_m
            );
        }
    }
    let final_angle_rad = angle_normalize(state[0]);
    let us_per_command = 1e6 * command_s / args.steps.max(1) as f64;
    if args.json {
        let out = serde_json::json!({
            "final_angle_rad": final_angle_rad,
            "upright_at_step": upright_at_step,
            "us_per_command": us_per_command,
        });
        outln!("{out}");
    } else {
        outln!("final angle {final_angle_rad:+.4} rad (0 is upright)");
        match upright_at_step {
            Some(s) => outln!("upright (within {UPRIGHT_RAD} rad) from step {s} on"),
            None => outln!("not upright at the end"),
        }
        outln!(
            "{us_per_command:.1} us per command (K = {}, T = {})",
            args.samples,
            args.horizon
        );
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    membrane_output::exit(run())
}
