//! Generic batched MPPI (model-predictive path integral) control.
//!
//! A re-implementation of the feature set of `UM-ARM-Lab/pytorch_mppi` (Williams et al.,
//! "Information Theoretic MPC for Model-Based Reinforcement Learning", 2017) for any system:
//! the crate depends on nothing of its workspace.
//!
//! # How it works
//! Each command draws K action sequences around a nominal one (Gaussian noise of covariance
//! `noise_sigma`), clamps them to the bounds, rolls each out through the [`Dynamics`] (M times
//! for stochastic dynamics), sums the [`RunningCost`], the [`TerminalCost`] and the action
//! cost `lambda U^T Sigma^-1 noise`, weights the samples by `exp(-(cost - min) / lambda)` and
//! moves the nominal sequence to their weighted mean. The first action(s) are returned.
//!
//! # Shape contract
//! Models are called once per time step with every row at once (see [`model`]); shapes travel
//! in [`Batch`] (`n_rows x dim`) and [`Trajectories`] (`horizon x n_samples x dim`,
//! time-major) views of flat `f64` buffers. All buffers are preallocated:
//! [`Mppi::command`] allocates nothing itself.
//!
//! # Example
//! Drive a batch of 1-D points `x' = x + u` to `x = 1`:
//! ```
//! use membrane_mppi::{Batch, BatchMut, Bounds, Covariance, Dynamics, Mppi, MppiConfig,
//!     Result, RunningCost};
//!
//! struct Integrator;
//! impl Dynamics for Integrator {
//!     fn step(&mut self, x: Batch<'_>, u: Batch<'_>, _t: usize, mut next: BatchMut<'_>)
//!         -> Result<()> {
//!         for ((n, x), u) in next.as_mut_slice().iter_mut().zip(x.as_slice()).zip(u.as_slice()) {
//!             *n = x + u;
//!         }
//!         Ok(())
//!     }
//! }
//! struct ToOne;
//! impl RunningCost for ToOne {
//!     fn cost(&mut self, x: Batch<'_>, _u: Batch<'_>, _t: usize, c: &mut [f64]) -> Result<()> {
//!         for (c, x) in c.iter_mut().zip(x.as_slice()) {
//!             *c = (x - 1.0).powi(2);
//!         }
//!         Ok(())
//!     }
//! }
//!
//! # fn main() -> Result<()> {
//! let config = MppiConfig {
//!     num_samples: 200,
//!     horizon: 5,
//!     lambda: 0.1,
//!     u_bounds: Some(Bounds::symmetric(&[0.5])?),
//!     seed: 7,
//!     ..MppiConfig::new(1, Covariance::diagonal(&[0.1])?)
//! };
//! let mut mppi = Mppi::new(config, Integrator, ToOne)?;
//! let mut x = [0.0];
//! for _ in 0..15 {
//!     let u = mppi.command(&x)?.row(0)[0];
//!     assert!(u.abs() <= 0.5);
//!     x[0] += u;
//! }
//! assert!((x[0] - 1.0).abs() < 0.1, "reached {}", x[0]);
//! # Ok(())
//! # }
//! ```
//!
//! # Variants
//! [`MppiConfig::smooth`] selects the smooth variant (pytorch_mppi's `SMPPI`): noise on the
//! action derivative, with a cost on the change of action. `docs/mppi.md` maps every
//! parameter to pytorch_mppi's name.
#![warn(missing_docs)]

pub mod batch;
pub mod classic;
pub mod config;
pub mod controller;
pub mod error;
pub mod model;
pub mod noise;

pub use batch::{Batch, BatchBuf, BatchMut, Trajectories, TrajectoriesBuf};
pub use config::{MppiConfig, Smoothing};
pub use controller::{InitialState, Mppi};
pub use error::{MppiError, Result};
pub use model::{Dynamics, NoTerminalCost, RunningCost, TerminalCost};
pub use noise::{Bounds, Covariance};
