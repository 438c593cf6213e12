//! Topic names of datasets and episode logs (listed with their schemas in `docs/formats.md`).
//!
//! Bubble topics take the [`Side`]: [`bubble_depth`]`(Side::Left)` is `/bubble_left/depth`.

use membrane_core::Side;

/// Raw depth frames of one bubble's ToF camera (`foxglove.RawImage`, 32FC1, metres).
pub fn bubble_depth(side: Side) -> String {
    format!("/bubble_{}/depth", side.name())
}

/// The undeformed reference frame of one bubble (`foxglove.RawImage`, 32FC1, metres), written
/// once per grasp.
pub fn bubble_reference(side: Side) -> String {
    format!("/bubble_{}/reference", side.name())
}

/// One bubble camera's model (`foxglove.CameraCalibration`), written before its first frame.
pub fn bubble_camera_info(side: Side) -> String {
    format!("/bubble_{}/camera_info", side.name())
}

/// Wrist force/torque samples (`membrane.WrenchSample`).
pub const WRIST_WRENCH: &str = "/wrist_ft/wrench";
/// Poses (`foxglove.FrameTransform`): `world -> grasp` (the robot's grasp pose `r_t`) and the
/// fixed `grasp -> bubble_*_optical` camera extrinsics.
pub const TF: &str = "/tf";
/// Actions sent to the robot (`membrane.GripperAction`).
pub const ACTION: &str = "/action";
/// Imprint points in the grasp frame (`foxglove.PointCloud`).
pub const IMPRINT_POINTS: &str = "/imprint/points";
/// Simulator ground truth, evaluation only: `grasp -> tool` (`foxglove.FrameTransform`).
pub const GROUND_TRUTH_TOOL: &str = "/ground_truth/tool_pose";
/// Episode labels (tool, task, split, seed): JSON with the caller's schema, once per episode.
pub const EPISODE_INFO: &str = "/episode/info";

#[cfg(test)]
mod tests {
    use membrane_core::Side;

    #[test]
    fn bubble_topics() {
        assert_eq!(super::bubble_depth(Side::Left), "/bubble_left/depth");
        assert_eq!(
            super::bubble_camera_info(Side::Right),
            "/bubble_right/camera_info"
        );
    }
}
