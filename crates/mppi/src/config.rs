//! The controller's parameters, named after pytorch_mppi's where they have one.

use crate::batch::BatchBuf;
use crate::noise::{Bounds, Covariance};

/// Parameters of an [`Mppi`](crate::Mppi) controller.
///
/// Build one with [`MppiConfig::new`], which sets pytorch_mppi's defaults, then change fields
/// with struct-update syntax:
///
/// ```
/// use membrane_mppi::{Bounds, Covariance, MppiConfig};
/// # fn main() -> membrane_mppi::Result<()> {
/// let config = MppiConfig {
///     num_samples: 1000,
///     u_bounds: Some(Bounds::symmetric(&[2.0])?),
///     ..MppiConfig::new(2, Covariance::diagonal(&[10.0])?)
/// };
/// assert_eq!(config.horizon, 15);
/// # Ok(())
/// # }
/// ```
///
/// [`Mppi::new`](crate::Mppi::new) checks every field against the others.
#[derive(Clone, Debug)]
pub struct MppiConfig {
    /// State dimension `nx` (pytorch_mppi: `nx`).
    pub state_dim: usize,
    /// Covariance of the sampling noise, `nu x nu`; its dimension is the action dimension `nu`
    /// (pytorch_mppi: `noise_sigma`). In the smooth variant, the noise is on the action
    /// derivative.
    pub noise_sigma: Covariance,
    /// Mean of the sampling noise, `nu` values; `None` is zero (pytorch_mppi: `noise_mu`).
    pub noise_mu: Option<Vec<f64>>,
    /// Number of sampled action sequences K (pytorch_mppi: `num_samples`). Default 100.
    pub num_samples: usize,
    /// Horizon T, in steps (pytorch_mppi: `horizon`). Default 15.
    pub horizon: usize,
    /// Temperature lambda > 0: larger values average over more samples
    /// (pytorch_mppi: `lambda_`). Default 1.
    pub lambda: f64,
    /// Bounds on the sampled actions (pytorch_mppi: `u_min`, `u_max`); samples are clamped
    /// and their noise recomputed after clamping, so the clipped part is not charged in the
    /// action cost. In the smooth variant these bound the action derivative, and
    /// [`Smoothing::action_bounds`] bounds the actions. Default `None`.
    pub u_bounds: Option<Bounds>,
    /// Value of the step appended at the end of the nominal sequence when it shifts,
    /// `nu` values; `None` is zero (pytorch_mppi: `u_init`). In the smooth variant this is the
    /// appended action derivative.
    pub u_init: Option<Vec<f64>>,
    /// Initial nominal action sequence, T x nu (pytorch_mppi: `U_init`). `None` draws it from
    /// the noise distribution, as pytorch_mppi does (smooth variant: zeros). [`Mppi::reset`]
    /// goes back to it.
    ///
    /// [`Mppi::reset`]: crate::Mppi::reset
    pub initial_nominal: Option<BatchBuf>,
    /// Factor applied to actions before the dynamics and costs see them
    /// (pytorch_mppi: `u_scale`). Commands and bounds are in unscaled units. Default 1.
    pub u_scale: f64,
    /// Number of leading actions of the nominal sequence that a command returns
    /// (pytorch_mppi: `u_per_command`). Default 1.
    pub u_per_command: usize,
    /// Rollouts M per sampled action sequence, for stochastic dynamics; the sample's cost is
    /// their mean (pytorch_mppi: `rollout_samples`). Default 1.
    pub rollout_samples: usize,
    /// Weight of the variance over the M rollouts of each step's running cost
    /// (pytorch_mppi: `rollout_var_cost`). Default 0.
    pub rollout_var_cost: f64,
    /// Discount per step of that variance cost: step t is weighted `discount^t`
    /// (pytorch_mppi: `rollout_var_discount`). Default 0.95.
    pub rollout_var_discount: f64,
    /// Make sample 0 the all-zero action sequence (pytorch_mppi: `sample_null_action`).
    /// Default `false`.
    pub sample_null_action: bool,
    /// Charge the action cost on `|noise|` instead of `noise`, which removes the pull towards
    /// zero that the original cost has when all states cost the same
    /// (pytorch_mppi: `noise_abs_cost`). Default `false`.
    pub noise_abs_cost: bool,
    /// `Some` selects the smooth variant (pytorch_mppi's `SMPPI`). Default `None`.
    pub smooth: Option<Smoothing>,
    /// Seed of the controller's xoshiro256++ generator: the same seed gives the same commands.
    /// Default 0.
    pub seed: u64,
}

impl MppiConfig {
    /// pytorch_mppi's defaults for a system with `state_dim` states and the action dimension
    /// of `noise_sigma`.
    pub fn new(state_dim: usize, noise_sigma: Covariance) -> Self {
        Self {
            state_dim,
            noise_sigma,
            noise_mu: None,
            num_samples: 100,
            horizon: 15,
            lambda: 1.0,
            u_bounds: None,
            u_init: None,
            initial_nominal: None,
            u_scale: 1.0,
            u_per_command: 1,
            rollout_samples: 1,
            rollout_var_cost: 0.0,
            rollout_var_discount: 0.95,
            sample_null_action: false,
            noise_abs_cost: false,
            smooth: None,
            seed: 0,
        }
    }

    /// The action dimension `nu` (that of `noise_sigma`).
    pub fn action_dim(&self) -> usize {
        self.noise_sigma.dim()
    }
}

/// Parameters of the smooth variant (pytorch_mppi's `SMPPI`, after Kim et al. 2022,
/// "Smooth Model Predictive Path Integral Control without Smoothing").
///
/// The noise is sampled on the action derivative `U`; the action sequence integrates it,
/// `a_t <- a_t + U_t * delta_t`, and a cost `w_action_seq_cost * sum_t |u_scale (a_{t+1} -
/// a_t)|^2` penalises the change of action along each sampled sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Smoothing {
    /// Integration step of the action derivative (pytorch_mppi: `delta_t`). Default 1.
    pub delta_t: f64,
    /// Weight of the action-change cost (pytorch_mppi: `w_action_seq_cost`). Default 1.
    pub w_action_seq_cost: f64,
    /// Bounds on the actions themselves (pytorch_mppi: `action_min`, `action_max`).
    pub action_bounds: Option<Bounds>,
}

impl Default for Smoothing {
    fn default() -> Self {
        Self {
            delta_t: 1.0,
            w_action_seq_cost: 1.0,
            action_bounds: None,
        }
    }
}
