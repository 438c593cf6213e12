//! Cropping a ToF frame to the part of the image that sees the membrane.

use super::check_frame;
use crate::error::{Error, Result};
use crate::frame::{CameraInfo, DepthFrame, PICO_FLEXX_HEIGHT, PICO_FLEXX_WIDTH};
use crate::state::{CROP_HEIGHT, CROP_WIDTH};
use serde::{Deserialize, Serialize};

/// A rectangular window of an image: columns `u0..u0 + width`, rows `v0..v0 + height`.
///
/// The default is the paper's 175x140 window centred in the PicoFlexx's 224x171 image
/// (`u0 = 24`, `v0 = 15`; the odd margins round down). Configs may give any window that fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CropWindow {
    /// First column, pixels.
    pub u0: usize,
    /// First row, pixels.
    pub v0: usize,
    /// Width of the window, pixels.
    pub width: usize,
    /// Height of the window, pixels.
    pub height: usize,
}

impl Default for CropWindow {
    fn default() -> Self {
        Self::centred(PICO_FLEXX_WIDTH, PICO_FLEXX_HEIGHT, CROP_WIDTH, CROP_HEIGHT)
    }
}

impl CropWindow {
    /// The `width` x `height` window centred in an image of `image_width` x `image_height`
    /// (rounding the margins down; a window larger than the image starts at 0).
    pub fn centred(image_width: usize, image_height: usize, width: usize, height: usize) -> Self {
        Self {
            u0: image_width.saturating_sub(width) / 2,
            v0: image_height.saturating_sub(height) / 2,
            width,
            height,
        }
    }

    /// Checks that the window is non-empty and lies inside an image of the given size.
    pub fn check(&self, image_width: usize, image_height: usize) -> Result<()> {
        let bad = |reason: String| Error::InvalidParameter {
            field: "crop window".to_owned(),
            reason,
        };
        if self.width == 0 || self.height == 0 {
            return Err(bad(format!("empty window {}x{}", self.width, self.height)));
        }
        let fits_u = self
            .u0
            .checked_add(self.width)
            .is_some_and(|e| e <= image_width);
        let fits_v = self
            .v0
            .checked_add(self.height)
            .is_some_and(|e| e <= image_height);
        if !fits_u || !fits_v {
            return Err(bad(format!(
                "{}x{} at ({}, {}) does not fit in a {image_width}x{image_height} image",
                self.width, self.height, self.u0, self.v0
            )));
        }
        Ok(())
    }

    /// The intrinsics of the cropped image (principal point shifted by the window's origin).
    pub fn camera_info(&self, camera: &CameraInfo) -> Result<CameraInfo> {
        self.check(camera.width, camera.height)?;
        Ok(camera.cropped(self.u0, self.v0, self.width, self.height))
    }
}

/// Crops `frame` to `window`, keeping its frame id, sequence number and stamps (and cropping its
/// noise plane, if it has one).
///
/// Errors: the window does not fit the frame, or the frame's buffers do not match its size.
pub fn crop(frame: &DepthFrame, window: &CropWindow) -> Result<DepthFrame> {
    let mut out = DepthFrame {
        frame_id: String::new(),
        seq: 0,
        stamp_sensor_ns: 0,
        stamp_host_ns: 0,
        width: 0,
        height: 0,
        depth_m: Vec::with_capacity(window.width.saturating_mul(window.height)),
        noise_m: None,
    };
    crop_into(frame, window, &mut out)?;
    Ok(out)
}

/// [`crop`] into an existing frame, reusing its buffers (no allocation once they are large
/// enough, apart from the frame id string).
pub fn crop_into(frame: &DepthFrame, window: &CropWindow, out: &mut DepthFrame) -> Result<()> {
    check_frame(frame)?;
    window.check(frame.width, frame.height)?;
    out.frame_id.clone_from(&frame.frame_id);
    out.seq = frame.seq;
    out.stamp_sensor_ns = frame.stamp_sensor_ns;
    out.stamp_host_ns = frame.stamp_host_ns;
    out.width = window.width;
    out.height = window.height;
    copy_window(&frame.depth_m, frame.width, window, &mut out.depth_m);
    match &frame.noise_m {
        Some(noise) => {
            let dst = out.noise_m.get_or_insert_with(Vec::new);
            copy_window(noise, frame.width, window, dst);
        }
        None => out.noise_m = None,
    }
    Ok(())
}

fn copy_window(src: &[f32], src_width: usize, window: &CropWindow, dst: &mut Vec<f32>) {
    dst.clear();
    for v in window.v0..window.v0 + window.height {
        let start = v * src_width + window.u0;
        dst.extend_from_slice(&src[start..start + window.width]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(width: usize, height: usize) -> DepthFrame {
        let data = (0..width * height).map(|i| i as f32).collect();
        let mut f = DepthFrame::new("cam", width, height, data).unwrap();
        f.seq = 7;
        f.stamp_sensor_ns = 11;
        f.stamp_host_ns = 13;
        f
    }

    #[test]
    fn default_is_centred_paper_window() {
        let w = CropWindow::default();
        assert_eq!(
            w,
            CropWindow {
                u0: 24,
                v0: 15,
                width: 175,
                height: 140
            }
        );
        w.check(224, 171).unwrap();
    }

    #[test]
    fn crop_picks_the_window_and_keeps_metadata() {
        let f = ramp(224, 171);
        let c = crop(&f, &CropWindow::default()).unwrap();
        assert_eq!((c.width, c.height), (175, 140));
        assert_eq!((c.seq, c.stamp_sensor_ns, c.stamp_host_ns), (7, 11, 13));
        // Pixel (u, v) of the crop is pixel (u + 24, v + 15) of the frame.
        for (u, v) in [(0, 0), (174, 0), (0, 139), (174, 139), (80, 60)] {
            assert_eq!(c.get(u, v), f.get(u + 24, v + 15));
        }
    }

    #[test]
    fn crop_crops_noise_plane() {
        let mut f = ramp(6, 5);
        f.noise_m = Some(f.depth_m.iter().map(|d| d * 2.0).collect());
        let w = CropWindow {
            u0: 1,
            v0: 2,
            width: 3,
            height: 2,
        };
        let c = crop(&f, &w).unwrap();
        assert_eq!(c.depth_m, vec![13.0, 14.0, 15.0, 19.0, 20.0, 21.0]);
        assert_eq!(c.noise_m.unwrap(), vec![26.0, 28.0, 30.0, 38.0, 40.0, 42.0]);
    }

    #[test]
    fn window_outside_frame_is_an_error() {
        let f = ramp(10, 10);
        for w in [
            CropWindow {
                u0: 5,
                v0: 0,
                width: 6,
                height: 2,
            },
            CropWindow {
                u0: 0,
                v0: usize::MAX,
                width: 1,
                height: 2,
            },
            CropWindow {
                u0: 0,
                v0: 0,
                width: 0,
                height: 2,
            },
        ] {
            assert!(matches!(crop(&f, &w), Err(Error::InvalidParameter { .. })));
        }
    }

    #[test]
    fn inconsistent_frame_is_an_error() {
        let mut f = ramp(10, 10);
        f.depth_m.pop();
        let w = CropWindow::centred(10, 10, 4, 4);
        assert!(matches!(crop(&f, &w), Err(Error::SizeMismatch { .. })));
    }

    #[test]
    fn cropped_intrinsics_shift_principal_point() {
        let cam = CameraInfo::pico_flexx("cam");
        let w = CropWindow::default();
        let c = w.camera_info(&cam).unwrap();
        assert_eq!((c.width, c.height), (175, 140));
        assert!((c.cx() - (cam.cx() - 24.0)).abs() < 1e-12);
        assert!((c.cy() - (cam.cy() - 15.0)).abs() < 1e-12);
    }

    #[test]
    fn window_from_config() {
        let w: CropWindow =
            serde_json::from_str(r#"{"u0": 10, "v0": 3, "width": 175, "height": 140}"#).unwrap();
        assert_eq!((w.u0, w.v0), (10, 3));
        // Missing fields take the default window's values; unknown ones are rejected.
        let d: CropWindow = serde_json::from_str("{}").unwrap();
        assert_eq!(d, CropWindow::default());
        assert!(serde_json::from_str::<CropWindow>(r#"{"x0": 1}"#).is_err());
    }
}
