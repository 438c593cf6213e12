//! The observation model `g`: membrane state to grasped tool pose.
#![warn(missing_docs)]
