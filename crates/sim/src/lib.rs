//! The simulated Soft Bubble world, implementing the `membrane-sensors` traits.
#![warn(missing_docs)]
