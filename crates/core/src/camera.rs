//! The [`DepthCamera`] trait: a source of depth frames (ToF camera, simulator, replay).

use crate::error::Result;
use crate::frame::{CameraInfo, DepthFrame};

/// A depth camera, such as the PicoFlexx inside a Soft Bubble.
///
/// Contract:
/// - [`DepthCamera::capture`] blocks until the next frame is available and returns it; frames are
///   z-depth in metres in the camera's optical frame (z forward, x right, y down), invalid pixels
///   `NaN`, `seq` increasing by one per frame.
/// - The frame's size and `frame_id` match [`DepthCamera::camera_info`].
/// - A device that stops delivering returns [`crate::Error::Device`] (after its own timeout);
///   a finished recording returns [`crate::Error::EndOfStream`].
pub trait DepthCamera: Send {
    /// The camera's intrinsics and frame id.
    fn camera_info(&self) -> &CameraInfo;

    /// Blocks for and returns the next frame.
    fn capture(&mut self) -> Result<crate::frame::DepthFrame>;
}

impl<T: DepthCamera + ?Sized> DepthCamera for Box<T> {
    fn camera_info(&self) -> &CameraInfo {
        (**self).camera_info()
    }
    fn capture(&mut self) -> Result<DepthFrame> {
        (**self).capture()
    }
}
