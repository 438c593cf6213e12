//! Reference systems for checks, examples and benches: the classic pendulum swing-up, and the
//! trivial integrator with a squared distance to a target.
//!
//! Gym's `Pendulum-v0` dynamics as pytorch_mppi's own pendulum test writes them: `g = 10`,
//! `m = 1`, `l = 1`, `dt = 0.05 s`, torque clamped to 2 N m, angular velocity clamped to 8 rad/s
//! after the angle update. The angle `theta` is 0 upright and pi hanging.

use std::f64::consts::{PI, TAU};

use crate::batch::{Batch, BatchMut};
use crate::error::Result;
use crate::model::{Dynamics, RunningCost};

/// Wraps an angle into `[-pi, pi)` (gym's `angle_normalize`).
#[inline]
pub fn angle_normalize(theta_rad: f64) -> f64 {
    // Python's floored modulo, without a libm fmod call.
    let x = theta_rad + PI;
    x - TAU * floor(x / TAU) - PI
}

/// `y.floor()`, by truncation where that is exact (a libm call on baseline x86-64 otherwise).
#[inline]
fn floor(y: f64) -> f64 {
    if y.abs() < 4.5e15 {
        let t = y as i64 as f64;
        if t > y { t - 1.0 } else { t }
    } else {
        y.floor()
    }
}

/// `theta_rad` wrapped into `[-pi, pi]` without branches, so that loops over it vectorise.
///
/// Equal to [`angle_normalize`] up to rounding, except that an odd multiple of pi may come
/// out as `pi` rather than `-pi`; their squares agree. Exact for `|theta_rad| < 1e15`.
#[inline]
fn wrap_branchless(theta_rad: f64) -> f64 {
    // k = round(theta / 2 pi) by the 1.5 * 2^52 trick, then theta - 2 pi k in two parts.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    const TAU_LO: f64 = 2.449_293_598_294_706_4e-16;
    let k = (theta_rad * (1.0 / TAU) + SHIFT) - SHIFT;
    (theta_rad - k * TAU) - k * TAU_LO
}

/// `sin(x)` within a few ulp of libm's for `|x| < 1e15`, without branches or libm calls, so
/// that a loop over it vectorises (libm's `sin` is a scalar call: two thirds of a pendulum
/// command at K = 1000 went there).
#[inline]
pub fn sin_branchless(x: f64) -> f64 {
    // k = round(x / pi) by the 1.5 * 2^52 trick; the low mantissa bit of the shifted value is
    // the parity of k.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    const PI_LO: f64 = 1.224_646_799_147_353_2e-16;
    let shifted = x * std::f64::consts::FRAC_1_PI + SHIFT;
    let k = shifted - SHIFT;
    // r = x - k pi in two parts (Cody-Waite), |r| <= pi/2 (up to rounding).
    let r = (x - k * PI) - k * PI_LO;
    let r2 = r * r;
    // Taylor series of sin to r^21: its remainder is below 1e-17 on [-pi/2, pi/2].
    const C: [f64; 10] = [
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
        1.0 / 355_687_428_096_000.0,
        -1.0 / 121_645_100_408_832_000.0,
        1.0 / 51_090_942_171_709_440_000.0,
    ];
    let mut p = C[9];
    for c in C[..9].iter().rev() {
        p = p * r2 + c;
    }
    let s = r + r * r2 * p;
    // sin(x) = (-1)^k sin(r).
    f64::from_bits(s.to_bits() ^ ((shifted.to_bits() & 1) << 63))
}

/// `x' = x + u` (nx = nu, any dimension): the trivial batched dynamics of the benches and
/// tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Integrator;

impl Dynamics for Integrator {
    fn step(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        _t: usize,
        mut next_states: BatchMut<'_>,
    ) -> Result<()> {
        let next = next_states.as_mut_slice();
        for ((n, x), u) in next
            .iter_mut()
            .zip(states.as_slice())
            .zip(actions.as_slice())
        {
            *n = x + u;
        }
        Ok(())
    }
}

/// The running cost `|x - target|^2` of each state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ToTarget(pub Vec<f64>);

impl RunningCost for ToTarget {
    fn cost(
        &mut self,
        states: Batch<'_>,
        _actions: Batch<'_>,
        _t: usize,
        costs: &mut [f64],
    ) -> Result<()> {
        for (c, x) in costs.iter_mut().zip(states.rows()) {
            *c = x.iter().zip(&self.0).map(|(a, b)| (a - b).powi(2)).sum();
        }
        Ok(())
    }
}

/// The gym pendulum; state `[theta_rad, theta_dot_rad_s]`, action `[torque_n_m]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Pendulum {
    /// Gravity, m/s^2.
    pub g_m_s2: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Length, m.
    pub length_m: f64,
    /// Time step, s.
    pub dt_s: f64,
    /// Torque limit, N m (the action is clamped to it).
    pub max_torque_n_m: f64,
    /// Angular velocity limit, rad/s.
    pub max_speed_rad_s: f64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self {
            g_m_s2: 10.0,
            mass_kg: 1.0,
            length_m: 1.0,
            dt_s: 0.05,
            max_torque_n_m: 2.0,
            max_speed_rad_s: 8.0,
        }
    }
}

impl Pendulum {
    /// One step of one pendulum: the next `[theta_rad, theta_dot_rad_s]`.
    #[inline]
    pub fn step_one(&self, state: &[f64], torque_n_m: f64) -> [f64; 2] {
        self.advance(state[0], state[1], torque_n_m)
    }

    /// [`Pendulum::step_one`] on the state's two values, always inlined so that the batched
    /// loop over it vectorises.
    #[inline(always)]
    fn advance(&self, th: f64, thdot: f64, torque_n_m: f64) -> [f64; 2] {
        let (max_u, max_v) = (self.max_torque_n_m, self.max_speed_rad_s);
        let u = torque_n_m.max(-max_u).min(max_u);
        let (g, m, l, dt) = (self.g_m_s2, self.mass_kg, self.length_m, self.dt_s);
        let (gravity, inertia) = (-3.0 * g / (2.0 * l), 3.0 / (m * l * l));
        let new_thdot = thdot + (gravity * sin_branchless(th + PI) + inertia * u) * dt;
        let new_th = th + new_thdot * dt;
        [new_th, new_thdot.max(-max_v).min(max_v)]
    }
}

impl Dynamics for Pendulum {
    fn step(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        _t: usize,
        mut next_states: BatchMut<'_>,
    ) -> Result<()> {
        let nu = actions.dim();
        let (x, u, next) = (
            states.as_slice(),
            actions.as_slice(),
            next_states.as_mut_slice(),
        );
        let n = (x.len() / 2).min(next.len() / 2).min(u.len() / nu);
        // Indexed over fixed-length slices, so that the bounds checks go and the loop
        // vectorises across samples (the strided state reads become shuffles).
        let (x, next) = (&x[..2 * n], &mut next[..2 * n]);
        if nu == 1 {
            // A unit stride over the torques, so the loop vectorises.
            let u = &u[..n];
            for i in 0..n {
                [next[2 * i], next[2 * i + 1]] = self.advance(x[2 * i], x[2 * i + 1], u[i]);
            }
        } else {
            for i in 0..n {
                [next[2 * i], next[2 * i + 1]] = self.advance(x[2 * i], x[2 * i + 1], u[i * nu]);
            }
        }
        Ok(())
    }
}

/// The swing-up cost `angle_normalize(theta)^2 + 0.1 theta_dot^2` (no action cost).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PendulumCost;

impl PendulumCost {
    /// The cost of one state `[theta_rad, theta_dot_rad_s]`.
    #[inline]
    pub fn of(state: &[f64]) -> f64 {
        let angle = wrap_branchless(state[0]);
        angle * angle + 0.1 * state[1] * state[1]
    }
}

impl RunningCost for PendulumCost {
    fn cost(
        &mut self,
        states: Batch<'_>,
        _actions: Batch<'_>,
        _t: usize,
        costs: &mut [f64],
    ) -> Result<()> {
        let x = states.as_slice();
        let n = costs.len().min(x.len() / 2);
        let (costs, x) = (&mut costs[..n], &x[..2 * n]);
        // Indexed, so that the loop vectorises across samples.
        for i in 0..n {
            costs[i] = Self::of(&x[2 * i..2 * i + 2]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn sin_branchless_matches_libm() {
        // Relative to the argument's own rounding (ulp(x) ~ 2.2e-16 |x|), as any sin must be.
        let mut worst = 0.0f64;
        for i in -200_000..=200_000 {
            let x = i as f64 * 1.3e-4 * if i % 7 == 0 { 100.0 } else { 1.0 };
            let err = (sin_branchless(x) - x.sin()).abs() / (1.0 + x.abs());
            worst = worst.max(err);
        }
        assert!(worst < 1e-15, "worst scaled error {worst}");
        for x in [0.0, PI, -PI, FRAC_PI_2, -FRAC_PI_2, 1e-300, 7.5, -1234.5] {
            assert!((sin_branchless(x) - x.sin()).abs() < 1e-13, "{x}");
        }
    }

    #[test]
    fn branchless_wrap_squares_like_angle_normalize() {
        for i in -20_000..=20_000 {
            let x = i as f64 * 1.7e-3;
            let (a, b) = (wrap_branchless(x), angle_normalize(x));
            assert!((a * a - b * b).abs() < 1e-12, "{x}: {a} vs {b}");
            assert!((-PI..=PI).contains(&a), "{x}: {a}");
        }
        for k in -5..=5 {
            let x = (2 * k + 1) as f64 * PI;
            assert!((wrap_branchless(x).abs() - PI).abs() < 1e-12, "{x}");
        }
    }

    #[test]
    fn angle_normalize_matches_floored_modulo() {
        for x in [-7.0, -PI, -1.0, 0.0, 1.0, PI, 4.0, 20.0] {
            let want = (x + PI).rem_euclid(TAU) - PI;
            assert!((angle_normalize(x) - want).abs() < 1e-12, "{x}");
        }
    }

    #[test]
    fn batched_step_matches_step_one() {
        let mut p = Pendulum::default();
        let x = [3.0, 1.0, -0.2, 9.0, 0.0, -3.0];
        let u = [5.0, -0.5, 1.0];
        let mut next = [0.0; 6];
        p.step(
            Batch::new(&x, 3, 2).unwrap(),
            Batch::new(&u, 3, 1).unwrap(),
            0,
            BatchMut::new(&mut next, 3, 2).unwrap(),
        )
        .unwrap();
        for r in 0..3 {
            let want = p.step_one(&x[2 * r..2 * r + 2], u[r]);
            assert_eq!(&next[2 * r..2 * r + 2], &want);
        }
    }

    #[test]
    fn pendulum_falls_from_near_upright() {
        let p = Pendulum::default();
        let mut x = [0.1, 0.0];
        for _ in 0..20 {
            x = p.step_one(&x, 0.0);
        }
        assert!(x[0] > 0.2, "gravity pulls it away from upright: {x:?}");
        assert!(p.step_one(&[0.0, 100.0], 0.0)[1] <= 8.0);
    }
}
