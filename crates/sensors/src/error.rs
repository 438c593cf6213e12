//! The error type of `membrane-sensors`: the core's [`membrane_core::Error`], which the hardware
//! traits return, so a driver's or a replay's error passes through them unchanged.

pub use membrane_core::error::{Error, Result};
