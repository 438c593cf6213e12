//! The MPPI controller.

use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::batch::{Batch, BatchMut, Trajectories, TrajectoriesBuf};
use crate::config::MppiConfig;
use crate::error::{MppiError, Result};
use crate::model::{Dynamics, NoTerminalCost, RunningCost, TerminalCost};

/// Runs `$body` with `$n` bound to the action dimension, as a constant for the common small
/// dimensions so that the row loops inside unroll.
macro_rules! with_nu {
    ($nu:expr, $n:ident => $body:expr) => {
        match $nu {
            1 => {
                let $n = 1;
                $body
            }
            2 => {
                let $n = 2;
                $body
            }
            3 => {
                let $n = 3;
                $body
            }
            4 => {
                let $n = 4;
                $body
            }
            other => {
                let $n = other;
                $body
            }
        }
    };
}

/// The state a command starts from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InitialState<'a> {
    /// One state of `nx` values, shared by every sample.
    Single(&'a [f64]),
    /// One state per sample (K x nx), e.g. to propagate a distribution of states; for
    /// [`Mppi::nominal_rollouts`], one state per rollout.
    PerSample(Batch<'a>),
}

impl<'a> From<&'a [f64]> for InitialState<'a> {
    fn from(state: &'a [f64]) -> Self {
        Self::Single(state)
    }
}

impl<'a> From<&'a Vec<f64>> for InitialState<'a> {
    fn from(state: &'a Vec<f64>) -> Self {
        Self::Single(state)
    }
}

impl<'a, const N: usize> From<&'a [f64; N]> for InitialState<'a> {
    fn from(state: &'a [f64; N]) -> Self {
        Self::Single(state)
    }
}

impl<'a> From<Batch<'a>> for InitialState<'a> {
    fn from(states: Batch<'a>) -> Self {
        Self::PerSample(states)
    }
}

/// A batched MPPI controller over dynamics `D`, running cost `C` and terminal cost `F`.
///
/// All buffers are sized in [`Mppi::new`] (and again in [`Mppi::change_horizon`]), so
/// [`Mppi::command`] and [`Mppi::refine`] allocate nothing: what they call is the models.
///
/// Buffer shapes, with K samples, M rollouts, horizon T:
/// - nominal sequence: T x nu;
/// - sampled actions and their noise: T x K x nu (time-major);
/// - actions given to the models: T x (M K) x nu, row `m K + k` is rollout `m` of sample `k`;
/// - states: (T + 1) x (M K) x nx, step 0 is the start state.
pub struct Mppi<D, C, F = NoTerminalCost> {
    config: MppiConfig,
    nx: usize,
    nu: usize,
    rng: Xoshiro256PlusPlus,
    mu: Vec<f64>,
    u_init: Vec<f64>,
    dynamics: D,
    running_cost: C,
    terminal_cost: F,
    /// The sampled sequence U (T x nu): actions, or action derivatives in the smooth variant.
    u: Vec<f64>,
    /// Smooth variant: the action sequence (T x nu); empty otherwise.
    actions: Vec<f64>,
    /// `initial_nominal`, kept at the current horizon.
    initial: Option<Vec<f64>>,
    noise: Vec<f64>,
    perturbed: Vec<f64>,
    scaled: Vec<f64>,
    states: Vec<f64>,
    step_cost: Vec<f64>,
    cost_samples: Vec<f64>,
    cost_var: Vec<f64>,
    cost_total: Vec<f64>,
    weights: Vec<f64>,
    sigma_inv_u: Vec<f64>,
    z: Vec<f64>,
    /// Per-dimension parameters repeated K times (K x nu): derivative (or action) bounds,
    /// action bounds of the smooth variant, noise mean and standard deviation (diagonal
    /// covariance), and scratch for U_t and a_t repeated.
    lo_rep: Vec<f64>,
    hi_rep: Vec<f64>,
    alo_rep: Vec<f64>,
    ahi_rep: Vec<f64>,
    mu_rep: Vec<f64>,
    sd_rep: Vec<f64>,
    u_rep: Vec<f64>,
    a_rep: Vec<f64>,
}

impl<D: Dynamics, C: RunningCost> Mppi<D, C, NoTerminalCost> {
    /// A controller with no terminal cost; add one with [`Mppi::with_terminal_cost`].
    ///
    /// Fails if the configuration is inconsistent (shapes, non-positive lambda, zero
    /// samples, ...).
    pub fn new(config: MppiConfig, dynamics: D, running_cost: C) -> Result<Self> {
        validate(&config)?;
        let nx = config.state_dim;
        let nu = config.action_dim();
        let mu = config.noise_mu.clone().unwrap_or_else(|| vec![0.0; nu]);
        let u_init = config.u_init.clone().unwrap_or_else(|| vec![0.0; nu]);
        let initial = config
            .initial_nominal
            .as_ref()
            .map(|b| b.as_slice().to_vec());
        let mut mppi = Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(config.seed),
            config,
            nx,
            nu,
            mu,
            u_init,
            dynamics,
            running_cost,
            terminal_cost: NoTerminalCost,
            u: Vec::new(),
            actions: Vec::new(),
            initial,
            noise: Vec::new(),
            perturbed: Vec::new(),
            scaled: Vec::new(),
            states: Vec::new(),
            step_cost: Vec::new(),
            cost_samples: Vec::new(),
            cost_var: Vec::new(),
            cost_total: Vec::new(),
            weights: Vec::new(),
            sigma_inv_u: Vec::new(),
            z: vec![0.0; nu],
            lo_rep: Vec::new(),
            hi_rep: Vec::new(),
            alo_rep: Vec::new(),
            ahi_rep: Vec::new(),
            mu_rep: Vec::new(),
            sd_rep: Vec::new(),
            u_rep: Vec::new(),
            a_rep: Vec::new(),
        };
        mppi.allocate();
        mppi.reset();
        Ok(mppi)
    }
}

impl<D: Dynamics, C: RunningCost, F: TerminalCost> Mppi<D, C, F> {
    /// The same controller with `terminal_cost` added to every sample's cost.
    pub fn with_terminal_cost<G: TerminalCost>(self, terminal_cost: G) -> Mppi<D, C, G> {
        Mppi {
            config: self.config,
            nx: self.nx,
            nu: self.nu,
            rng: self.rng,
            mu: self.mu,
            u_init: self.u_init,
            dynamics: self.dynamics,
            running_cost: self.running_cost,
            terminal_cost,
            u: self.u,
            actions: self.actions,
            initial: self.initial,
            noise: self.noise,
            perturbed: self.perturbed,
            scaled: self.scaled,
            states: self.states,
            step_cost: self.step_cost,
            cost_samples: self.cost_samples,
            cost_var: self.cost_var,
            cost_total: self.cost_total,
            weights: self.weights,
            sigma_inv_u: self.sigma_inv_u,
            z: self.z,
            lo_rep: self.lo_rep,
            hi_rep: self.hi_rep,
            alo_rep: self.alo_rep,
            ahi_rep: self.ahi_rep,
            mu_rep: self.mu_rep,
            sd_rep: self.sd_rep,
            u_rep: self.u_rep,
            a_rep: self.a_rep,
        }
    }

    /// Shifts the nominal sequence one step, then optimises it from `state` and returns its
    /// first `u_per_command` actions (u_per_command x nu, unscaled, within the bounds).
    ///
    /// This is the call to make once per control step, applying the returned action.
    /// On error the nominal sequence is shifted but not updated.
    pub fn command<'s>(&mut self, state: impl Into<InitialState<'s>>) -> Result<Batch<'_>> {
        let state = state.into();
        self.check_state(state, self.config.num_samples)?;
        self.shift_nominal();
        self.optimise(state)?;
        Ok(self.leading_actions())
    }

    /// Optimises the nominal sequence from `state` without shifting it (pytorch_mppi's
    /// `command(state, shift_nominal_trajectory=False)`), e.g. for extra iterations within one
    /// control step. Returns the leading actions like [`Mppi::command`].
    pub fn refine<'s>(&mut self, state: impl Into<InitialState<'s>>) -> Result<Batch<'_>> {
        let state = state.into();
        self.check_state(state, self.config.num_samples)?;
        self.optimise(state)?;
        Ok(self.leading_actions())
    }

    /// Moves the nominal sequence one step forward; the last step becomes `u_init` (smooth
    /// variant: the derivative becomes `u_init` and the last action repeats).
    pub fn shift_nominal(&mut self) {
        let nu = self.nu;
        self.u.rotate_left(nu);
        let len = self.u.len();
        self.u[len - nu..].copy_from_slice(&self.u_init);
        if self.config.smooth.is_some() {
            self.actions.rotate_left(nu);
            if len >= 2 * nu {
                self.actions.copy_within(len - 2 * nu..len - nu, len - nu);
            }
        }
    }

    /// Back to the initial nominal sequence: `initial_nominal` if one was configured, else a
    /// fresh draw from the noise distribution (smooth variant: zeros), as pytorch_mppi does.
    /// After [`Mppi::change_horizon`] the initial sequence is the configured one resized the
    /// same way as the nominal one. The random generator is not reseeded.
    pub fn reset(&mut self) {
        let smooth = self.config.smooth.is_some();
        if smooth {
            self.u.fill(0.0);
            match &self.initial {
                Some(init) => self.actions.copy_from_slice(init),
                None => self.actions.fill(0.0),
            }
        } else {
            match &self.initial {
                Some(init) => self.u.copy_from_slice(init),
                None => {
                    let nu = self.nu;
                    let mut u = std::mem::take(&mut self.u);
                    for row in u.chunks_exact_mut(nu) {
                        self.sample_noise_into(row);
                    }
                    self.u = u;
                }
            }
        }
    }

    /// Replaces the bounds of the perturbed controls (`MppiConfig::u_bounds`; the smooth
    /// variant's derivatives), as a task narrows its action space for a step; `None` removes
    /// them. The nominal sequence is clamped into them. The noise distribution is kept.
    ///
    /// Fails if the bounds' dimension is not the controls'.
    pub fn set_u_bounds(&mut self, bounds: Option<crate::noise::Bounds>) -> Result<()> {
        if let Some(b) = &bounds
            && b.dim() != self.nu
        {
            return Err(MppiError::Shape {
                what: "u_bounds",
                expected: self.nu,
                got: b.dim(),
            });
        }
        let k = self.config.num_samples;
        let (lo, hi) = bound_rows(bounds.as_ref(), self.nu);
        self.lo_rep = lo.repeat(k);
        self.hi_rep = hi.repeat(k);
        if let Some(b) = &bounds {
            for u_t in self.u.chunks_exact_mut(self.nu) {
                b.clamp(u_t);
            }
        }
        self.config.u_bounds = bounds;
        Ok(())
    }

    /// Changes the horizon T: truncates the nominal sequence, or extends it with `u_init`
    /// (smooth variant: the action sequence extends with its last action). Reallocates the
    /// buffers.
    ///
    /// Fails if `horizon` is zero or below `u_per_command`.
    pub fn change_horizon(&mut self, horizon: usize) -> Result<()> {
        check_horizon(horizon, self.config.u_per_command)?;
        let nu = self.nu;
        let smooth = self.config.smooth.is_some();
        resize_sequence(&mut self.u, horizon, nu, Some(&self.u_init));
        if smooth {
            resize_sequence(&mut self.actions, horizon, nu, None);
        }
        if let Some(init) = &mut self.initial {
            let fill = if smooth { None } else { Some(&self.u_init[..]) };
            resize_sequence(init, horizon, nu, fill);
        }
        self.config.horizon = horizon;
        self.allocate();
        Ok(())
    }

    /// Rolls the nominal action sequence out from `state` `num_rollouts` times (several only
    /// help with stochastic dynamics), for plotting: num_rollouts x T x nx, the states after
    /// each step (pytorch_mppi's `get_rollouts`). Allocates.
    pub fn nominal_rollouts<'s>(
        &mut self,
        state: impl Into<InitialState<'s>>,
        num_rollouts: usize,
    ) -> Result<TrajectoriesBuf> {
        let state = state.into();
        if num_rollouts == 0 {
            return Err(MppiError::InvalidParameter {
                name: "num_rollouts",
                requirement: "at least 1",
                value: 0.0,
            });
        }
        self.check_state(state, num_rollouts)?;
        let (nx, nu, horizon) = (self.nx, self.nu, self.config.horizon);
        let n = num_rollouts;
        let mut states = vec![0.0; (horizon + 1) * n * nx];
        fill_start_states(&mut states[..n * nx], state, n, 1);
        let nominal = self.nominal_actions().as_slice().to_vec();
        let mut actions = vec![0.0; n * nu];
        for t in 0..horizon {
            for row in actions.chunks_exact_mut(nu) {
                for (a, u) in row.iter_mut().zip(&nominal[t * nu..(t + 1) * nu]) {
                    *a = self.config.u_scale * u;
                }
            }
            let (done, rest) = states.split_at_mut((t + 1) * n * nx);
            self.dynamics.step(
                Batch::from_parts(&done[t * n * nx..], n, nx),
                Batch::from_parts(&actions, n, nu),
                t,
                BatchMut::from_parts(&mut rest[..n * nx], n, nx),
            )?;
        }
        states.drain(..n * nx);
        Ok(TrajectoriesBuf::from_parts(states, n, horizon, nx))
    }

    /// The nominal action sequence, T x nu (pytorch_mppi's `get_action_sequence()`).
    pub fn nominal_actions(&self) -> Batch<'_> {
        let seq = if self.config.smooth.is_some() {
            &self.actions
        } else {
            &self.u
        };
        Batch::from_parts(seq, self.config.horizon, self.nu)
    }

    /// The sequence the noise is added to, T x nu (pytorch_mppi's `U`): the nominal actions,
    /// or in the smooth variant their derivatives.
    pub fn nominal_u(&self) -> Batch<'_> {
        Batch::from_parts(&self.u, self.config.horizon, self.nu)
    }

    /// Replaces the nominal action sequence (T x nu), e.g. to warm-start from a plan. In the
    /// smooth variant this sets the actions and zeroes their derivatives.
    pub fn set_nominal_actions(&mut self, actions: Batch<'_>) -> Result<()> {
        let expected = self.config.horizon * self.nu;
        if actions.dim() != self.nu || actions.as_slice().len() != expected {
            return Err(MppiError::Shape {
                what: "nominal actions",
                expected,
                got: actions.as_slice().len(),
            });
        }
        if self.config.smooth.is_some() {
            self.actions.copy_from_slice(actions.as_slice());
            self.u.fill(0.0);
        } else {
            self.u.copy_from_slice(actions.as_slice());
        }
        Ok(())
    }

    /// The action sequences sampled by the last optimisation, K x T x nu (time-major),
    /// unscaled and clamped (pytorch_mppi's `perturbed_action`). Zeros before the first one.
    pub fn sampled_actions(&self) -> Trajectories<'_> {
        let (k, t) = (self.config.num_samples, self.config.horizon);
        Trajectories::from_parts(&self.perturbed, k, t, self.nu)
    }

    /// The states of the last optimisation's rollouts, (M K) x T x nx (time-major, the states
    /// after each step; pytorch_mppi's `states`). Zeros before the first one.
    pub fn sampled_states(&self) -> Trajectories<'_> {
        let mk = self.config.num_samples * self.config.rollout_samples;
        let n = mk * self.nx;
        Trajectories::from_parts(&self.states[n..], mk, self.config.horizon, self.nx)
    }

    /// Total cost of each sample in the last optimisation, K values (pytorch_mppi's
    /// `cost_total`).
    pub fn sample_costs(&self) -> &[f64] {
        &self.cost_total
    }

    /// Normalised weight of each sample in the last optimisation, K values summing to one
    /// (pytorch_mppi's `omega`).
    pub fn sample_weights(&self) -> &[f64] {
        &self.weights
    }

    /// The configuration (with the current horizon).
    pub fn config(&self) -> &MppiConfig {
        &self.config
    }

    /// The dynamics.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }

    /// The dynamics, mutable (e.g. to update a learned model).
    pub fn dynamics_mut(&mut self) -> &mut D {
        &mut self.dynamics
    }

    /// The running cost.
    pub fn running_cost(&self) -> &C {
        &self.running_cost
    }

    /// The running cost, mutable (e.g. to move the goal).
    pub fn running_cost_mut(&mut self) -> &mut C {
        &mut self.running_cost
    }

    /// The terminal cost.
    pub fn terminal_cost(&self) -> &F {
        &self.terminal_cost
    }

    /// The terminal cost, mutable.
    pub fn terminal_cost_mut(&mut self) -> &mut F {
        &mut self.terminal_cost
    }

    fn allocate(&mut self) {
        let (k, t, m) = (
            self.config.num_samples,
            self.config.horizon,
            self.config.rollout_samples,
        );
        let (nx, nu) = (self.nx, self.nu);
        self.u.resize(t * nu, 0.0);
        if self.config.smooth.is_some() {
            self.actions.resize(t * nu, 0.0);
        }
        let resize = |v: &mut Vec<f64>, n: usize| {
            v.clear();
            v.resize(n, 0.0);
        };
        resize(&mut self.noise, t * k * nu);
        resize(&mut self.perturbed, t * k * nu);
        // Unused when the models can read the sampled actions directly (see `optimise`).
        let direct = m == 1 && self.config.u_scale == 1.0;
        resize(&mut self.scaled, if direct { 0 } else { t * m * k * nu });
        resize(&mut self.states, (t + 1) * m * k * nx);
        resize(&mut self.step_cost, m * k);
        resize(&mut self.cost_samples, m * k);
        resize(&mut self.cost_var, k);
        resize(&mut self.cost_total, k);
        resize(&mut self.weights, k);
        resize(&mut self.sigma_inv_u, t * nu);
        let (lo, hi) = bound_rows(self.config.u_bounds.as_ref(), nu);
        let smooth_bounds = self
            .config
            .smooth
            .as_ref()
            .and_then(|s| s.action_bounds.as_ref());
        let (alo, ahi) = bound_rows(smooth_bounds, nu);
        let l = self.config.noise_sigma.cholesky_lower();
        let sd: Vec<f64> = (0..nu).map(|i| l[i * nu + i]).collect();
        self.lo_rep = lo.repeat(k);
        self.hi_rep = hi.repeat(k);
        self.alo_rep = alo.repeat(k);
        self.ahi_rep = ahi.repeat(k);
        self.mu_rep = self.mu.repeat(k);
        self.sd_rep = sd.repeat(k);
        resize(&mut self.u_rep, k * nu);
        resize(&mut self.a_rep, k * nu);
    }

    fn check_state(&self, state: InitialState<'_>, rows: usize) -> Result<()> {
        match state {
            InitialState::Single(x) if x.len() != self.nx => Err(MppiError::Shape {
                what: "state",
                expected: self.nx,
                got: x.len(),
            }),
            InitialState::PerSample(b) if b.dim() != self.nx || b.n_rows() != rows => {
                Err(MppiError::Shape {
                    what: "per-sample states",
                    expected: rows * self.nx,
                    got: b.as_slice().len(),
                })
            }
            _ => Ok(()),
        }
    }

    fn leading_actions(&self) -> Batch<'_> {
        let n = self.config.u_per_command;
        let seq = self.nominal_actions();
        Batch::from_parts(&seq.as_slice()[..n * self.nu], n, self.nu)
    }

    fn sample_noise_into(&mut self, out: &mut [f64]) {
        for z in self.z.iter_mut() {
            *z = self.rng.sample(StandardNormal);
        }
        self.config.noise_sigma.transform(&self.mu, &self.z, out);
    }

    /// One MPPI iteration: sample, roll out, weight, update the nominal sequence.
    fn optimise(&mut self, state: InitialState<'_>) -> Result<()> {
        let k_n = self.config.num_samples;
        let m_n = self.config.rollout_samples;
        let horizon = self.config.horizon;
        let (nx, nu) = (self.nx, self.nu);
        let mk = m_n * k_n;

        self.sample_perturbations();
        self.action_costs();

        // Actions as the models see them: scaled, repeated over the M rollouts (the sampled
        // ones as they are when that changes nothing).
        let u_scale = self.config.u_scale;
        let direct = m_n == 1 && u_scale == 1.0;
        for t in (0..horizon).filter(|_| !direct) {
            let src = &self.perturbed[t * k_n * nu..(t + 1) * k_n * nu];
            let dst = &mut self.scaled[t * mk * nu..(t + 1) * mk * nu];
            for rollout in dst.chunks_exact_mut(k_n * nu) {
                for (d, s) in rollout.iter_mut().zip(src) {
                    *d = u_scale * s;
                }
            }
        }

        fill_start_states(&mut self.states[..mk * nx], state, k_n, m_n);
        self.cost_samples.fill(0.0);
        self.cost_var.fill(0.0);
        let mut discount = 1.0;
        for t in 0..horizon {
            let (done, rest) = self.states.split_at_mut((t + 1) * mk * nx);
            let next = &mut rest[..mk * nx];
            let model_actions = if direct {
                &self.perturbed
            } else {
                &self.scaled
            };
            let actions = Batch::from_parts(&model_actions[t * mk * nu..(t + 1) * mk * nu], mk, nu);
            self.dynamics.step(
                Batch::from_parts(&done[t * mk * nx..], mk, nx),
                actions,
                t,
                BatchMut::from_parts(next, mk, nx),
            )?;
            self.step_cost.fill(0.0);
            self.running_cost.cost(
                Batch::from_parts(next, mk, nx),
                actions,
                t,
                &mut self.step_cost,
            )?;
            for (acc, c) in self.cost_samples.iter_mut().zip(&self.step_cost) {
                *acc += c;
            }
            if m_n > 1 {
                add_rollout_variance(&self.step_cost, k_n, m_n, discount, &mut self.cost_var);
                discount *= self.config.rollout_var_discount;
            }
        }

        self.step_cost.fill(0.0);
        self.terminal_cost.cost(
            Trajectories::from_parts(&self.states[mk * nx..], mk, horizon, nx),
            Trajectories::from_parts(
                if direct {
                    &self.perturbed
                } else {
                    &self.scaled
                },
                mk,
                horizon,
                nu,
            ),
            &mut self.step_cost,
        )?;
        let inv_m = 1.0 / m_n as f64;
        let var_cost = self.config.rollout_var_cost;
        for k in 0..k_n {
            let mut sum = 0.0;
            for m in 0..m_n {
                let r = m * k_n + k;
                sum += self.cost_samples[r] + self.step_cost[r];
            }
            self.cost_total[k] += sum * inv_m;
            if m_n > 1 {
                self.cost_total[k] += var_cost * self.cost_var[k];
            }
        }

        self.compute_weights()?;
        self.update_nominal();
        Ok(())
    }

    /// Draws the noise, builds the clamped sampled actions and recomputes the noise from them.
    ///
    /// Flat passes over each step's K x nu block, with the per-dimension parameters repeated
    /// K times, so the loops vectorise whatever nu is.
    fn sample_perturbations(&mut self) {
        let k_n = self.config.num_samples;
        let nu = self.nu;
        let kn = k_n * nu;
        for z in self.noise.iter_mut() {
            *z = self.rng.sample(StandardNormal);
        }
        if self.config.noise_sigma.is_diagonal() {
            for block in self.noise.chunks_exact_mut(kn) {
                for ((e, m), s) in block.iter_mut().zip(&self.mu_rep).zip(&self.sd_rep) {
                    *e = m + s * *e;
                }
            }
        } else {
            for row in self.noise.chunks_exact_mut(nu) {
                self.config.noise_sigma.transform_in_place(&self.mu, row);
            }
        }
        let null = self.config.sample_null_action;
        let blocks = self
            .noise
            .chunks_exact_mut(kn)
            .zip(self.perturbed.chunks_exact_mut(kn));
        match &self.config.smooth {
            None => {
                for ((e_t, p_t), u_t) in blocks.zip(self.u.chunks_exact(nu)) {
                    repeat_row(u_t, &mut self.u_rep);
                    let params = self.u_rep.iter().zip(self.lo_rep.iter().zip(&self.hi_rep));
                    for ((e, p), (u, (lo, hi))) in e_t.iter_mut().zip(p_t.iter_mut()).zip(params) {
                        let v = (u + *e).max(*lo).min(*hi);
                        *p = v;
                        *e = v - u;
                    }
                    if null {
                        for i in 0..nu {
                            let v = 0.0_f64.max(self.lo_rep[i]).min(self.hi_rep[i]);
                            p_t[i] = v;
                            e_t[i] = v - u_t[i];
                        }
                    }
                }
            }
            Some(smooth) => {
                let dt = smooth.delta_t;
                let inv_dt = 1.0 / dt;
                let steps = self.u.chunks_exact(nu).zip(self.actions.chunks_exact(nu));
                for ((e_t, p_t), (u_t, a_t)) in blocks.zip(steps) {
                    repeat_row(u_t, &mut self.u_rep);
                    repeat_row(a_t, &mut self.a_rep);
                    let derivative = self.lo_rep.iter().zip(&self.hi_rep);
                    let action = self.alo_rep.iter().zip(&self.ahi_rep);
                    let params = self
                        .u_rep
                        .iter()
                        .zip(&self.a_rep)
                        .zip(derivative.zip(action));
                    for ((e, p), ((u, a), ((lo, hi), (alo, ahi)))) in
                        e_t.iter_mut().zip(p_t.iter_mut()).zip(params)
                    {
                        // The perturbed derivative, clamped to its bounds, integrated.
                        let d = (u + *e).max(*lo).min(*hi);
                        let v = (a + d * dt).max(*alo).min(*ahi);
                        *p = v;
                        *e = (v - a) * inv_dt - u;
                    }
                    if null {
                        for i in 0..nu {
                            let v = 0.0_f64.max(self.alo_rep[i]).min(self.ahi_rep[i]);
                            p_t[i] = v;
                            e_t[i] = (v - a_t[i]) * inv_dt - u_t[i];
                        }
                    }
                }
            }
        }
    }

    /// Writes the action cost `lambda sum_t U_t^T Sigma^-1 noise_t` of each sample into
    /// `cost_total` (with `|noise|` under `noise_abs_cost`), plus the smoothness cost.
    fn action_costs(&mut self) {
        let k_n = self.config.num_samples;
        let nu = self.nu;
        let kn = k_n * nu;
        let lambda = self.config.lambda;
        let inv = self.config.noise_sigma.inverse();
        for (w_t, u_t) in self
            .sigma_inv_u
            .chunks_exact_mut(nu)
            .zip(self.u.chunks_exact(nu))
        {
            for (w, row) in w_t.iter_mut().zip(inv.chunks_exact(nu)) {
                *w = lambda * row.iter().zip(u_t).map(|(a, b)| a * b).sum::<f64>();
            }
        }
        self.cost_total.fill(0.0);
        let abs = self.config.noise_abs_cost;
        for (w_t, e_t) in self
            .sigma_inv_u
            .chunks_exact(nu)
            .zip(self.noise.chunks_exact(kn))
        {
            with_nu!(nu, n => {
                let rows = self.cost_total.iter_mut().zip(e_t.chunks_exact(n));
                if abs {
                    for (c, e) in rows {
                        *c += w_t.iter().zip(e).map(|(a, b)| a * b.abs()).sum::<f64>();
                    }
                } else {
                    for (c, e) in rows {
                        *c += w_t.iter().zip(e).map(|(a, b)| a * b).sum::<f64>();
                    }
                }
            });
        }
        if let Some(smooth) = &self.config.smooth {
            let w = smooth.w_action_seq_cost;
            let s2 = self.config.u_scale * self.config.u_scale;
            for t in 1..self.config.horizon {
                let prev = &self.perturbed[(t - 1) * kn..t * kn];
                let cur = &self.perturbed[t * kn..(t + 1) * kn];
                with_nu!(nu, n => {
                    for ((c, p), q) in self
                        .cost_total
                        .iter_mut()
                        .zip(prev.chunks_exact(n))
                        .zip(cur.chunks_exact(n))
                    {
                        let sq: f64 = p.iter().zip(q).map(|(a, b)| (b - a) * (b - a)).sum();
                        *c += w * s2 * sq;
                    }
                });
            }
        }
    }

    /// `omega_k = exp(-(c_k - min c) / lambda) / eta`; non-finite costs get weight zero.
    fn compute_weights(&mut self) -> Result<()> {
        let beta = self
            .cost_total
            .iter()
            .copied()
            .filter(|c| c.is_finite())
            .fold(f64::INFINITY, f64::min);
        if !beta.is_finite() {
            return Err(MppiError::NonFiniteCosts {
                num_samples: self.config.num_samples,
            });
        }
        let inv_lambda = 1.0 / self.config.lambda;
        let mut eta = 0.0;
        for (w, c) in self.weights.iter_mut().zip(&self.cost_total) {
            *w = if c.is_finite() {
                (-(c - beta) * inv_lambda).exp()
            } else {
                0.0
            };
            eta += *w;
        }
        // eta >= 1: the minimum's own weight is exp(0).
        let inv_eta = 1.0 / eta;
        for w in &mut self.weights {
            *w *= inv_eta;
        }
        Ok(())
    }

    fn update_nominal(&mut self) {
        let k_n = self.config.num_samples;
        let nu = self.nu;
        for (u_t, e_t) in self
            .u
            .chunks_exact_mut(nu)
            .zip(self.noise.chunks_exact(k_n * nu))
        {
            with_nu!(nu, n => {
                for (w, e) in self.weights.iter().zip(e_t.chunks_exact(n)) {
                    for (u, x) in u_t.iter_mut().zip(e) {
                        *u += w * x;
                    }
                }
            });
        }
        // The update is a convex combination of clamped samples, so it lies within the bounds
        // up to rounding; the clamp removes the rounding.
        match &self.config.smooth {
            None => {
                if let Some(b) = &self.config.u_bounds {
                    for u_t in self.u.chunks_exact_mut(nu) {
                        b.clamp(u_t);
                    }
                }
            }
            Some(smooth) => {
                let dt = smooth.delta_t;
                for (a, u) in self.actions.iter_mut().zip(&self.u) {
                    *a += u * dt;
                }
                if let Some(b) = &smooth.action_bounds {
                    for a_t in self.actions.chunks_exact_mut(nu) {
                        b.clamp(a_t);
                    }
                }
            }
        }
    }
}

impl<D, C, F> std::fmt::Debug for Mppi<D, C, F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mppi")
            .field("config", &self.config)
            .field("nominal_u", &self.u)
            .field("nominal_actions", &self.actions)
            .finish_non_exhaustive()
    }
}

/// Lower and upper bounds per dimension, infinite where there are none.
fn bound_rows(bounds: Option<&crate::noise::Bounds>, nu: usize) -> (Vec<f64>, Vec<f64>) {
    match bounds {
        Some(b) => (b.min().to_vec(), b.max().to_vec()),
        None => (vec![f64::NEG_INFINITY; nu], vec![f64::INFINITY; nu]),
    }
}

/// Fills `out` with copies of `row`.
fn repeat_row(row: &[f64], out: &mut [f64]) {
    if let [v] = row {
        out.fill(*v);
    } else {
        for chunk in out.chunks_exact_mut(row.len()) {
            chunk.copy_from_slice(row);
        }
    }
}

/// Adds the discounted unbiased variance over the M rollouts of each sample's step cost.
fn add_rollout_variance(step_cost: &[f64], k_n: usize, m_n: usize, discount: f64, out: &mut [f64]) {
    let inv_m = 1.0 / m_n as f64;
    let inv_dof = 1.0 / (m_n - 1) as f64;
    for (k, var) in out.iter_mut().enumerate() {
        let mean = (0..m_n).map(|m| step_cost[m * k_n + k]).sum::<f64>() * inv_m;
        let ss: f64 = (0..m_n)
            .map(|m| (step_cost[m * k_n + k] - mean).powi(2))
            .sum();
        *var += ss * inv_dof * discount;
    }
}

/// Writes the start states of `m_n` rollouts of `k_n` rows each.
fn fill_start_states(out: &mut [f64], state: InitialState<'_>, k_n: usize, m_n: usize) {
    let nx = out.len() / (k_n * m_n);
    match state {
        InitialState::Single(x) => {
            for row in out.chunks_exact_mut(nx) {
                row.copy_from_slice(x);
            }
        }
        InitialState::PerSample(b) => {
            for rollout in out.chunks_exact_mut(k_n * nx) {
                rollout.copy_from_slice(b.as_slice());
            }
        }
    }
}

/// Truncates a T x nu sequence, or extends it with `fill` (or its last row when `None`).
fn resize_sequence(seq: &mut Vec<f64>, horizon: usize, nu: usize, fill: Option<&[f64]>) {
    let old = seq.len() / nu;
    if horizon <= old {
        seq.truncate(horizon * nu);
        return;
    }
    let row: Vec<f64> = match fill {
        Some(f) => f.to_vec(),
        None => seq[(old - 1) * nu..].to_vec(),
    };
    for _ in old..horizon {
        seq.extend_from_slice(&row);
    }
}

fn check_horizon(horizon: usize, u_per_command: usize) -> Result<()> {
    if horizon == 0 || horizon < u_per_command {
        return Err(MppiError::InvalidParameter {
            name: "horizon",
            requirement: "at least 1 and at least u_per_command",
            value: horizon as f64,
        });
    }
    Ok(())
}

fn validate(c: &MppiConfig) -> Result<()> {
    let nu = c.action_dim();
    let positive = |name: &'static str, value: f64| {
        if value > 0.0 && value.is_finite() {
            Ok(())
        } else {
            Err(MppiError::InvalidParameter {
                name,
                requirement: "positive and finite",
                value,
            })
        }
    };
    let at_least_one = |name: &'static str, value: usize| {
        if value >= 1 {
            Ok(())
        } else {
            Err(MppiError::InvalidParameter {
                name,
                requirement: "at least 1",
                value: 0.0,
            })
        }
    };
    let finite = |name: &'static str, value: f64| {
        if value.is_finite() {
            Ok(())
        } else {
            Err(MppiError::InvalidParameter {
                name,
                requirement: "finite",
                value,
            })
        }
    };
    let shape = |what: &'static str, got: usize, expected: usize| {
        if got == expected {
            Ok(())
        } else {
            Err(MppiError::Shape {
                what,
                expected,
                got,
            })
        }
    };
    at_least_one("state_dim", c.state_dim)?;
    at_least_one("num_samples", c.num_samples)?;
    at_least_one("u_per_command", c.u_per_command)?;
    at_least_one("rollout_samples", c.rollout_samples)?;
    check_horizon(c.horizon, c.u_per_command)?;
    positive("lambda", c.lambda)?;
    finite("u_scale", c.u_scale)?;
    if c.rollout_var_cost < 0.0 || !c.rollout_var_cost.is_finite() {
        return Err(MppiError::InvalidParameter {
            name: "rollout_var_cost",
            requirement: "non-negative and finite",
            value: c.rollout_var_cost,
        });
    }
    finite("rollout_var_discount", c.rollout_var_discount)?;
    if let Some(mu) = &c.noise_mu {
        shape("noise_mu", mu.len(), nu)?;
        for v in mu {
            finite("noise_mu", *v)?;
        }
    }
    if let Some(u) = &c.u_init {
        shape("u_init", u.len(), nu)?;
        for v in u {
            finite("u_init", *v)?;
        }
    }
    if let Some(b) = &c.u_bounds {
        shape("u_bounds", b.dim(), nu)?;
    }
    if let Some(init) = &c.initial_nominal {
        shape("initial_nominal", init.as_slice().len(), c.horizon * nu)?;
        shape("initial_nominal dim", init.dim(), nu)?;
        for v in init.as_slice() {
            finite("initial_nominal", *v)?;
        }
    }
    if let Some(s) = &c.smooth {
        positive("delta_t", s.delta_t)?;
        finite("w_action_seq_cost", s.w_action_seq_cost)?;
        if let Some(b) = &s.action_bounds {
            shape("action_bounds", b.dim(), nu)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::BatchBuf;
    use crate::noise::Covariance;

    struct Still;
    impl Dynamics for Still {
        fn step(
            &mut self,
            x: Batch<'_>,
            _: Batch<'_>,
            _: usize,
            mut n: BatchMut<'_>,
        ) -> Result<()> {
            n.as_mut_slice().copy_from_slice(x.as_slice());
            Ok(())
        }
    }
    struct Zero;
    impl RunningCost for Zero {
        fn cost(&mut self, _: Batch<'_>, _: Batch<'_>, _: usize, _: &mut [f64]) -> Result<()> {
            Ok(())
        }
    }

    fn full_covariance_mppi(num_samples: usize, horizon: usize) -> Mppi<Still, Zero> {
        let sigma = Covariance::full(2, &[2.0, 0.6, 0.6, 0.5]).unwrap();
        let config = MppiConfig {
            num_samples,
            horizon,
            noise_mu: Some(vec![0.3, -0.2]),
            initial_nominal: Some(BatchBuf::new([1.0, -2.0].repeat(horizon), horizon, 2).unwrap()),
            seed: 5,
            ..MppiConfig::new(1, sigma)
        };
        Mppi::new(config, Still, Zero).unwrap()
    }

    #[test]
    fn noise_has_the_configured_mean_and_full_covariance() {
        let n = 40_000;
        let mut mppi = full_covariance_mppi(n, 1);
        mppi.sample_perturbations();
        let e = &mppi.noise;
        let mean = |i: usize| (0..n).map(|k| e[2 * k + i]).sum::<f64>() / n as f64;
        let (m0, m1) = (mean(0), mean(1));
        assert!(
            (m0 - 0.3).abs() < 0.03 && (m1 + 0.2).abs() < 0.02,
            "mean {m0} {m1}"
        );
        let cov = |i: usize, j: usize| {
            let mi = [m0, m1][i];
            let mj = [m0, m1][j];
            (0..n)
                .map(|k| (e[2 * k + i] - mi) * (e[2 * k + j] - mj))
                .sum::<f64>()
                / n as f64
        };
        for (i, j, want) in [(0, 0, 2.0), (0, 1, 0.6), (1, 1, 0.5)] {
            let got = cov(i, j);
            assert!(
                (got - want).abs() < 0.05 * want.max(1.0),
                "cov({i},{j}) {got}"
            );
        }
    }

    #[test]
    fn action_cost_is_lambda_u_sigma_inv_noise() {
        for abs in [false, true] {
            let mut mppi = full_covariance_mppi(4, 3);
            mppi.config.lambda = 0.7;
            mppi.config.noise_abs_cost = abs;
            mppi.sample_perturbations();
            mppi.action_costs();
            let inv = mppi.config.noise_sigma.inverse().to_vec();
            for k in 0..4 {
                let mut want = 0.0;
                for t in 0..3 {
                    let u = &mppi.u[2 * t..2 * t + 2];
                    let e: Vec<f64> = mppi.noise[(t * 4 + k) * 2..(t * 4 + k) * 2 + 2]
                        .iter()
                        .map(|v| if abs { v.abs() } else { *v })
                        .collect();
                    for i in 0..2 {
                        for j in 0..2 {
                            want += 0.7 * e[i] * inv[i * 2 + j] * u[j];
                        }
                    }
                }
                assert!((mppi.cost_total[k] - want).abs() < 1e-12, "sample {k}");
            }
        }
    }
}
