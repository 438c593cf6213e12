//! The paper's controller as a library: MPPI through each method's dynamics, the pose readout
//! of predicted states, the methods and their models, and the episode runner over any backend.
//!
//! - [`controller`]: [`ControllerConfig`] (`assets/config/controller.toml`) and the
//!   [`controller::Planner`]: one control step, MPPI (`membrane-mppi`) rolling sampled action
//!   sequences through a dynamics model, decoding and estimating each predicted state's tool
//!   pose, costing it against the task's goal; and the pseudo-random policy.
//! - [`methods`]: the evaluated [`Method`]s of the paper's Table 1.
//! - [`models`]: the trained [`Models`] a method plans with, read from a models directory.
//! - [`episode`] and [`run_loop`]: the [`Runner`] and the closed loop of one episode (start,
//!   then measure, plan, act until the task ends; the score), on any rig behind the hardware
//!   traits of `membrane-core` ([`run_loop::run_on_rig`]), with an optional episode log.
//! - [`sim_rig`]: the simulated backend as the tasks see it (sensors, arm, feeder, labeller).
//! - [`tools`]: tool selection as a command line spells it (`train`, `test`, names, URDF files).
//!
//! Nothing here needs zenoh or a command line: another program can run the controller on its
//! own robot by implementing the hardware traits and calling [`run_loop::run_on_rig`].
#![warn(missing_docs)]

pub mod controller;
pub mod episode;
pub mod error;
pub mod methods;
pub mod models;
pub mod run_loop;
pub mod sim_rig;
pub mod tools;

pub use controller::ControllerConfig;
pub use episode::{EpisodeOptions, EpisodeOutcome, Runner, StepLine};
pub use error::{Context, Error, Result};
pub use membrane_tasks::TaskName;
pub use methods::Method;
pub use models::{Models, default_models_dir};

pub(crate) use error::bail;
