//! Depth frames, camera models and deformation maps.

use crate::error::{Error, Result};
use crate::math::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Width of a PicoFlexx depth image in pixels.
pub const PICO_FLEXX_WIDTH: usize = 224;
/// Height of a PicoFlexx depth image in pixels.
pub const PICO_FLEXX_HEIGHT: usize = 171;

/// One depth image from a ToF camera, in metres along the optical axis (z-depth).
///
/// Pixels are stored row-major (`index = v * width + u`); an invalid pixel is `NaN`
/// (ROS images use 0, converted at the reading boundary).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthFrame {
    /// The optical frame the image is expressed in, e.g. `pico_flexx_left_optical_frame`.
    pub frame_id: String,
    /// Sequence number, increasing by one per frame of this camera.
    pub seq: u64,
    /// Capture time on the sensor's clock, nanoseconds.
    pub stamp_sensor_ns: u64,
    /// Reception time on the host's clock, nanoseconds.
    pub stamp_host_ns: u64,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Depth per pixel in metres, `NaN` where invalid; `width * height` values.
    pub depth_m: Vec<f32>,
    /// Optional per-pixel noise standard deviation in metres (the PicoFlexx reports one).
    pub noise_m: Option<Vec<f32>>,
}

impl DepthFrame {
    /// Builds a frame, checking that `depth_m` has `width * height` values.
    pub fn new(
        frame_id: impl Into<String>,
        width: usize,
        height: usize,
        depth_m: Vec<f32>,
    ) -> Result<Self> {
        let frame_id = frame_id.into();
        if depth_m.len() != width * height {
            return Err(Error::SizeMismatch {
                what: format!("depth frame {frame_id}"),
                expected: width * height,
                got: depth_m.len(),
            });
        }
        Ok(Self {
            frame_id,
            seq: 0,
            stamp_sensor_ns: 0,
            stamp_host_ns: 0,
            width,
            height,
            depth_m,
            noise_m: None,
        })
    }

    /// Depth at column `u`, row `v`; `None` outside the image.
    pub fn get(&self, u: usize, v: usize) -> Option<f32> {
        (u < self.width && v < self.height).then(|| self.depth_m[v * self.width + u])
    }

    /// Number of valid (finite) pixels.
    pub fn valid_count(&self) -> usize {
        self.depth_m.iter().filter(|d| d.is_finite()).count()
    }
}

/// A pinhole camera model in ROS `sensor_msgs/CameraInfo` form (`plumb_bob` distortion).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// The optical frame (z forward, x right, y down).
    pub frame_id: String,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Row-major intrinsic matrix `[fx, 0, cx, 0, fy, cy, 0, 0, 1]`, pixels.
    pub k: [f64; 9],
    /// Distortion model name, `plumb_bob` for the PicoFlexx.
    pub distortion_model: String,
    /// Distortion coefficients `[k1, k2, t1, t2, k3]`.
    pub d: Vec<f64>,
}

impl CameraInfo {
    /// A distortion-free pinhole model with square pixels and the principal point at the centre.
    pub fn pinhole(frame_id: impl Into<String>, width: usize, height: usize, f_px: f64) -> Self {
        let cx = (width as f64 - 1.0) / 2.0;
        let cy = (height as f64 - 1.0) / 2.0;
        Self {
            frame_id: frame_id.into(),
            width,
            height,
            k: [f_px, 0.0, cx, 0.0, f_px, cy, 0.0, 0.0, 1.0],
            distortion_model: "plumb_bob".to_owned(),
            d: vec![0.0; 5],
        }
    }

    /// The PicoFlexx model used by the simulator: 224x171 pixels, 62 deg horizontal field of view
    /// (about 49 deg vertical with square pixels), no distortion.
    pub fn pico_flexx(frame_id: impl Into<String>) -> Self {
        let f_px = (PICO_FLEXX_WIDTH as f64 / 2.0) / (31.0f64).to_radians().tan();
        Self::pinhole(frame_id, PICO_FLEXX_WIDTH, PICO_FLEXX_HEIGHT, f_px)
    }

    /// Focal length along x, pixels.
    pub fn fx(&self) -> f64 {
        self.k[0]
    }
    /// Focal length along y, pixels.
    pub fn fy(&self) -> f64 {
        self.k[4]
    }
    /// Principal point column, pixels.
    pub fn cx(&self) -> f64 {
        self.k[2]
    }
    /// Principal point row, pixels.
    pub fn cy(&self) -> f64 {
        self.k[5]
    }

    /// The unnormalised ray through pixel `(u, v)` with z = 1 (distortion ignored).
    pub fn ray(&self, u: f64, v: f64) -> Vector3 {
        Vector3::new(
            (u - self.cx()) / self.fx(),
            (v - self.cy()) / self.fy(),
            1.0,
        )
    }

    /// Deprojects pixel `(u, v)` with z-depth `depth_m` to a point in the optical frame.
    pub fn deproject(&self, u: f64, v: f64, depth_m: f64) -> Point3 {
        Point3::from(self.ray(u, v) * depth_m)
    }

    /// Projects a point in the optical frame to pixel coordinates; `None` behind the camera.
    pub fn project(&self, p: &Point3) -> Option<(f64, f64)> {
        (p.z > 0.0).then(|| {
            (
                self.fx() * p.x / p.z + self.cx(),
                self.fy() * p.y / p.z + self.cy(),
            )
        })
    }

    /// The intrinsics of a crop window starting at column `u0`, row `v0`.
    pub fn cropped(&self, u0: usize, v0: usize, width: usize, height: usize) -> Self {
        let mut out = self.clone();
        out.width = width;
        out.height = height;
        out.k[2] -= u0 as f64;
        out.k[5] -= v0 as f64;
        out
    }
}

/// A dense per-pixel map of membrane deformation in metres, row-major.
///
/// Sign convention: deformation = reference depth minus measured depth, so a membrane pushed
/// towards its camera (inward, by a grasped tool) is positive and a bulge outward is negative.
/// Invalid pixels are `NaN`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeformationMap {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Deformation per pixel in metres; `width * height` values.
    pub data_m: Vec<f32>,
}

impl DeformationMap {
    /// Builds a map, checking its length.
    pub fn new(width: usize, height: usize, data_m: Vec<f32>) -> Result<Self> {
        if data_m.len() != width * height {
            return Err(Error::SizeMismatch {
                what: "deformation map".to_owned(),
                expected: width * height,
                got: data_m.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data_m,
        })
    }

    /// A map of zeros.
    pub fn zeros(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data_m: vec![0.0; width * height],
        }
    }

    /// Value at column `u`, row `v`; `None` outside the map.
    pub fn get(&self, u: usize, v: usize) -> Option<f32> {
        (u < self.width && v < self.height).then(|| self.data_m[v * self.width + u])
    }

    /// Largest finite value, `None` if there is none.
    pub fn max(&self) -> Option<f32> {
        self.data_m
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .reduce(f32::max)
    }

    /// Smallest finite value, `None` if there is none.
    pub fn min(&self) -> Option<f32> {
        self.data_m
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .reduce(f32::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_size_is_checked() {
        assert!(DepthFrame::new("f", 2, 2, vec![0.0; 3]).is_err());
        let f = DepthFrame::new("f", 2, 2, vec![1.0, f32::NAN, 2.0, 3.0]).unwrap();
        assert_eq!(f.valid_count(), 3);
        assert_eq!(f.get(0, 1), Some(2.0));
        assert_eq!(f.get(2, 0), None);
    }

    #[test]
    fn deproject_inverts_project() {
        let cam = CameraInfo::pico_flexx("cam");
        let p = cam.deproject(10.0, 150.0, 0.04);
        let (u, v) = cam.project(&p).unwrap();
        assert!((u - 10.0).abs() < 1e-9 && (v - 150.0).abs() < 1e-9);
        let fov_v = 2.0 * ((cam.height as f64 / 2.0) / cam.fy()).atan();
        assert!((fov_v.to_degrees() - 49.0).abs() < 1.0);
    }
}
