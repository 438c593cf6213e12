//! The PicoFlexx processing chain: raw depth frames to deformation maps and point clouds.
//!
//! Each step is a function of its own, tested on known patterns:
//!
//! 1. [`crop`]: 224x171 ToF frame to the 175x140 window seen through the membrane
//!    ([`CropWindow`], from config; the default is the centred window).
//! 2. [`Reference::capture`]: the undeformed membrane, the per-pixel mean of N frames, with the
//!    number of valid samples per pixel kept.
//! 3. [`deformation`]: reference minus measured depth, so inward (towards the camera) is
//!    positive; `NaN` where either is invalid.
//! 4. [`avg_pool`]: 7x7 average pooling to 25x20 that skips invalid pixels (a window with none
//!    gives `NaN`; [`fill_invalid`] turns those into a value a network can take).
//! 5. [`upsample_bilinear`] / [`upsample_bilinear_into`]: back to 175x140, pixel-centre aligned
//!    (the convention of PyTorch's `align_corners=False` and OpenCV's `INTER_LINEAR`).
//! 6. [`deproject`] / [`deproject_into`]: the deformed membrane as a point cloud in the camera
//!    frame or, through extrinsics, any other frame (the grasp frame).
//!
//! Depth validity: a depth value is valid when it is finite and strictly positive; everything
//! else (`NaN`, infinities, zero, negative) counts as invalid.
//!
//! ```
//! use membrane_core::processing::{avg_pool, crop, deformation, upsample_bilinear, CropWindow, Reference};
//! use membrane_core::DepthFrame;
//!
//! // A flat membrane 40 mm away, then the same membrane pressed 2 mm inwards.
//! let flat = DepthFrame::new("cam", 224, 171, vec![0.040; 224 * 171]).unwrap();
//! let pressed = DepthFrame::new("cam", 224, 171, vec![0.038; 224 * 171]).unwrap();
//! let window = CropWindow::default();
//! let reference = Reference::capture(&[crop(&flat, &window).unwrap()]).unwrap();
//! let map = deformation(&reference, &crop(&pressed, &window).unwrap()).unwrap();
//! let pooled = avg_pool(&map, 7).unwrap();
//! assert_eq!((pooled.width, pooled.height), (25, 20));
//! let back = upsample_bilinear(&pooled, 175, 140);
//! assert!((back.data_m[0] - 0.002).abs() < 1e-6);
//! ```

mod crop;
mod deproject;
mod pool;
mod reference;
mod upsample;

pub use crop::{CropWindow, crop, crop_into};
pub use deproject::{DeprojectedCloud, RayTable, deproject, deproject_into, deproject_rays_into};
pub use pool::{avg_pool, avg_pool_into, fill_invalid};
pub use reference::{Reference, deformation, deformation_into};
pub use upsample::{
    bilinear_nan_aware, bilinear_source, upsample_bilinear, upsample_bilinear_into,
};

use crate::error::{Error, Result};
use crate::frame::{DeformationMap, DepthFrame};

/// Whether a depth value is usable: finite and strictly positive.
#[inline]
pub fn is_valid_depth(depth_m: f32) -> bool {
    depth_m.is_finite() && depth_m > 0.0
}

/// Checks that a frame's buffers match its claimed size (its fields are public, so a frame from
/// outside may disagree with itself).
pub(crate) fn check_frame(frame: &DepthFrame) -> Result<()> {
    let expected = frame
        .width
        .checked_mul(frame.height)
        .ok_or_else(|| Error::InvalidFrame {
            frame_id: frame.frame_id.clone(),
            reason: format!("size {}x{} overflows", frame.width, frame.height),
        })?;
    if frame.depth_m.len() != expected {
        return Err(Error::SizeMismatch {
            what: format!("depth frame {}", frame.frame_id),
            expected,
            got: frame.depth_m.len(),
        });
    }
    if let Some(noise) = &frame.noise_m
        && noise.len() != expected
    {
        return Err(Error::SizeMismatch {
            what: format!("noise plane of depth frame {}", frame.frame_id),
            expected,
            got: noise.len(),
        });
    }
    Ok(())
}

/// Checks that a map's buffer matches its claimed size.
pub(crate) fn check_map(map: &DeformationMap, what: &str) -> Result<()> {
    let expected = map
        .width
        .checked_mul(map.height)
        .ok_or_else(|| Error::InvalidParameter {
            field: what.to_owned(),
            reason: format!("size {}x{} overflows", map.width, map.height),
        })?;
    if map.data_m.len() != expected {
        return Err(Error::SizeMismatch {
            what: what.to_owned(),
            expected,
            got: map.data_m.len(),
        });
    }
    Ok(())
}
