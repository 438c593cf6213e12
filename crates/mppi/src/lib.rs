//! Generic batched MPPI (model-predictive path integral) control.
#![warn(missing_docs)]
