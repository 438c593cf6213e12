//! The traits a system implements to be controlled: batched dynamics and costs.
//!
//! Each is called once per time step with all rows of the step at once (K samples, times M
//! rollouts), so a neural network or a batched ICP runs once per step, not K times. The
//! number of rows is not fixed: [`Mppi::nominal_rollouts`](crate::Mppi::nominal_rollouts) calls
//! the same models with as many rows as rollouts asked for.

use crate::batch::{Batch, BatchMut, Trajectories};
use crate::error::Result;

/// Batched (possibly stochastic, possibly step-dependent) dynamics `x_{t+1} = f(x_t, u_t, t)`.
pub trait Dynamics {
    /// Writes the next state of every row into `next_states`.
    ///
    /// `states` is `n x nx`, `actions` is `n x nu` (already multiplied by `u_scale`),
    /// `next_states` is `n x nx`; row `r` of each belongs together. `t` is the step within the
    /// horizon (0-based), for step-dependent dynamics; ignore it otherwise. With M rollouts
    /// per sample, row `m * K + k` is rollout `m` of sample `k`.
    fn step(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        t: usize,
        next_states: BatchMut<'_>,
    ) -> Result<()>;
}

/// Batched running cost `c(x_{t+1}, u_t, t)`, summed over the horizon.
///
/// As in pytorch_mppi, the state is the one *reached* by the action: `states` are the rows
/// that [`Dynamics::step`] just wrote.
pub trait RunningCost {
    /// Writes the cost of every row into `costs` (length `n`, zeroed before the call).
    fn cost(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        t: usize,
        costs: &mut [f64],
    ) -> Result<()>;
}

/// Cost of whole trajectories, added once after the rollout (pytorch_mppi's
/// `terminal_state_cost`).
pub trait TerminalCost {
    /// Writes the cost of every trajectory into `costs` (length `n`, zeroed before the call).
    ///
    /// `states` and `actions` are `n` trajectories of T steps (time-major); the terminal
    /// state of trajectory `r` is `states.last_step()` row `r`.
    fn cost(
        &mut self,
        states: Trajectories<'_>,
        actions: Trajectories<'_>,
        costs: &mut [f64],
    ) -> Result<()>;
}

/// No terminal cost (the default).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoTerminalCost;

impl TerminalCost for NoTerminalCost {
    fn cost(&mut self, _: Trajectories<'_>, _: Trajectories<'_>, _: &mut [f64]) -> Result<()> {
        Ok(())
    }
}

impl<T: Dynamics + ?Sized> Dynamics for &mut T {
    fn step(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        t: usize,
        next_states: BatchMut<'_>,
    ) -> Result<()> {
        (**self).step(states, actions, t, next_states)
    }
}

impl<T: RunningCost + ?Sized> RunningCost for &mut T {
    fn cost(
        &mut self,
        states: Batch<'_>,
        actions: Batch<'_>,
        t: usize,
        costs: &mut [f64],
    ) -> Result<()> {
        (**self).cost(states, actions, t, costs)
    }
}

impl<T: TerminalCost + ?Sized> TerminalCost for &mut T {
    fn cost(
        &mut self,
        states: Trajectories<'_>,
        actions: Trajectories<'_>,
        costs: &mut [f64],
    ) -> Result<()> {
        (**self).cost(states, actions, costs)
    }
}
