//! Experiments run in the simulated world.

pub mod compare_sensors;
pub mod random_actions;
