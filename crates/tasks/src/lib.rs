//! The drawing and pivoting tasks of the paper (Sec. 4, appendix B), shared by data
//! collection, the controller and the evaluation.
#![warn(missing_docs)]

pub mod collect;
pub mod config;
pub mod cost;
pub mod drawing;
pub mod error;
pub mod identity;
pub mod path;
pub mod perception;
pub mod pivoting;
pub mod rig;
pub mod robot_model;
pub mod score;
pub mod task;

pub use error::{Error, Result};
pub use identity::{AnyTask, TaskName};
