//! Systems shared by the integration tests.
// Each test binary uses its own subset.
#![allow(dead_code)]

use membrane_mppi::{Batch, BatchMut, Result, RunningCost, TerminalCost, Trajectories};

/// 1-D double integrator: state `[p_m, v_m_s]`, action `[a_m_s2]`, time step `dt_s`.
pub struct DoubleIntegrator {
    pub dt_s: f64,
}

impl DoubleIntegrator {
    pub fn step_one(&self, x: &[f64], a: f64) -> [f64; 2] {
        let dt = self.dt_s;
        [x[0] + x[1] * dt + 0.5 * a * dt * dt, x[1] + a * dt]
    }
}

impl membrane_mppi::Dynamics for DoubleIntegrator {
    fn step(
        &mut self,
        x: Batch<'_>,
        u: Batch<'_>,
        _t: usize,
        mut next: BatchMut<'_>,
    ) -> Result<()> {
        for ((x, u), n) in x.rows().zip(u.rows()).zip(next.rows_mut()) {
            n.copy_from_slice(&self.step_one(x, u[0]));
        }
        Ok(())
    }
}

/// `(p - target)^2 + w_v v^2` on each step.
pub struct PositionCost {
    pub target_m: f64,
    pub w_v: f64,
}

impl RunningCost for PositionCost {
    fn cost(&mut self, x: Batch<'_>, _u: Batch<'_>, _t: usize, c: &mut [f64]) -> Result<()> {
        for (c, x) in c.iter_mut().zip(x.rows()) {
            *c = (x[0] - self.target_m).powi(2) + self.w_v * x[1].powi(2);
        }
        Ok(())
    }
}

/// `w ((p_T - target)^2 + v_T^2)` on the last state.
pub struct ArriveAtRest {
    pub target_m: f64,
    pub w: f64,
}

impl TerminalCost for ArriveAtRest {
    fn cost(&mut self, x: Trajectories<'_>, _u: Trajectories<'_>, c: &mut [f64]) -> Result<()> {
        let last = x.last_step().expect("horizon of at least one step");
        for (c, x) in c.iter_mut().zip(last.rows()) {
            *c = self.w * ((x[0] - self.target_m).powi(2) + x[1].powi(2));
        }
        Ok(())
    }
}
