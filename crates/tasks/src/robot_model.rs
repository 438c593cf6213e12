//! The deterministic robot action model `f_robot_action(r_t, a_t) -> r_t+1` (appendix A.5,
//! "Fixed Model"): the grasp pose a rigid, perfectly tracking robot reaches. It lives in
//! `membrane-core` so that the dynamics baselines below this crate share it; re-exported here
//! for the tasks' callers.

pub use membrane_core::robot_model::next_grasp_pose;
