//! Deprojection of a deformation map to the deformed membrane's point cloud.

use super::check_map;
use crate::error::{Error, Result};
use crate::frame::{CameraInfo, DeformationMap};
use crate::math::{Point3, Pose3, Vector3};

/// A point cloud from [`deproject_into`], with the pixel each point came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DeprojectedCloud {
    /// Points, metres, in the frame `x_frame_camera` maps into.
    pub points: Vec<Point3>,
    /// For each point, its pixel's row-major index `v * width + u` in the deformation map.
    pub pixels: Vec<usize>,
}

impl DeprojectedCloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Removes all points, keeping the capacity.
    pub fn clear(&mut self) {
        self.points.clear();
        self.pixels.clear();
    }
}

/// The normalised ray `(x, y, 1)` of every pixel of a camera, distortion removed: deprojection
/// without per-call intrinsics work (undistortion is iterative and costs more than the rest).
#[derive(Debug, Clone, PartialEq)]
pub struct RayTable {
    width: usize,
    height: usize,
    rays: Vec<[f64; 2]>,
}

impl RayTable {
    /// The rays of `camera` (pinhole with `plumb_bob` distortion, ROS convention: pixel `(u, v)`
    /// has its centre at integer coordinates).
    ///
    /// Errors: a focal length that is zero or not finite, a distortion model other than
    /// `plumb_bob` with non-zero coefficients.
    pub fn new(camera: &CameraInfo) -> Result<Self> {
        let model = Intrinsics::new(camera)?;
        let mut rays = Vec::with_capacity(camera.width * camera.height);
        for v in 0..camera.height {
            for u in 0..camera.width {
                rays.push(model.ray(u, v));
            }
        }
        Ok(Self {
            width: camera.width,
            height: camera.height,
            rays,
        })
    }

    /// Width of the image the table covers, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height of the image the table covers, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The normalised ray `(x, y)` (with z = 1) of pixel `(u, v)`; `None` outside the image.
    pub fn ray(&self, u: usize, v: usize) -> Option<[f64; 2]> {
        (u < self.width && v < self.height).then(|| self.rays[v * self.width + u])
    }
}

/// Deprojects a deformation map to the deformed membrane's points.
///
/// Each pixel's deformed depth is `reference - deformation` (z-depth, metres; see
/// [`super::deformation`] for the sign), placed along the pixel's ray of `camera`, so the points
/// are in the camera's optical frame; `x_frame_camera` then maps them into another frame (the
/// identity keeps the camera frame, the camera's extrinsics `x_grasp_camera` give the grasp
/// frame). `camera` must be the intrinsics at the map's resolution (after cropping: see
/// [`super::CropWindow::camera_info`]).
///
/// Pixels where the deformation or the reference is `NaN`, or where the deformed depth is not
/// positive, give no point. Inputs that do not fit together (sizes, bad intrinsics) give an empty
/// cloud; [`deproject_into`] reports them as errors.
pub fn deproject(
    map: &DeformationMap,
    reference_depth_m: &[f32],
    camera: &CameraInfo,
    x_frame_camera: &Pose3,
) -> Vec<Point3> {
    let mut cloud = DeprojectedCloud::default();
    match deproject_into(map, reference_depth_m, camera, x_frame_camera, &mut cloud) {
        Ok(()) => cloud.points,
        Err(_) => Vec::new(),
    }
}

/// [`deproject`] into a reusable cloud, keeping each point's pixel index.
///
/// Errors: the map, the reference and the camera differ in size, or the intrinsics are unusable
/// (see [`RayTable::new`]); `out` is then empty.
pub fn deproject_into(
    map: &DeformationMap,
    reference_depth_m: &[f32],
    camera: &CameraInfo,
    x_frame_camera: &Pose3,
    out: &mut DeprojectedCloud,
) -> Result<()> {
    out.clear();
    check_inputs(map, reference_depth_m, camera.width, camera.height)?;
    let model = Intrinsics::new(camera)?;
    fill(map, reference_depth_m, x_frame_camera, out, |u, v| {
        model.ray(u, v)
    });
    Ok(())
}

/// [`deproject_into`] with precomputed rays (the fast path for a fixed camera).
pub fn deproject_rays_into(
    map: &DeformationMap,
    reference_depth_m: &[f32],
    rays: &RayTable,
    x_frame_camera: &Pose3,
    out: &mut DeprojectedCloud,
) -> Result<()> {
    out.clear();
    check_inputs(map, reference_depth_m, rays.width, rays.height)?;
    let w = rays.width;
    fill(map, reference_depth_m, x_frame_camera, out, |u, v| {
        rays.rays[v * w + u]
    });
    Ok(())
}

fn check_inputs(
    map: &DeformationMap,
    reference_depth_m: &[f32],
    width: usize,
    height: usize,
) -> Result<()> {
    check_map(map, "deprojected deformation map")?;
    if (map.width, map.height) != (width, height) {
        return Err(Error::ShapeMismatch {
            what: "deformation map against camera intrinsics".to_owned(),
            expected_width: width,
            expected_height: height,
            got_width: map.width,
            got_height: map.height,
        });
    }
    if reference_depth_m.len() != map.data_m.len() {
        return Err(Error::SizeMismatch {
            what: "reference depth for deprojection".to_owned(),
            expected: map.data_m.len(),
            got: reference_depth_m.len(),
        });
    }
    Ok(())
}

fn fill(
    map: &DeformationMap,
    reference_depth_m: &[f32],
    x_frame_camera: &Pose3,
    out: &mut DeprojectedCloud,
    ray: impl Fn(usize, usize) -> [f64; 2],
) {
    // A matrix once instead of a quaternion rotation per point.
    let r = x_frame_camera.rotation.to_rotation_matrix().into_inner();
    let t = x_frame_camera.translation.vector;
    let w = map.width;
    if w == 0 {
        return;
    }
    out.points.reserve(map.data_m.len());
    out.pixels.reserve(map.data_m.len());
    let rows = map
        .data_m
        .chunks_exact(w)
        .zip(reference_depth_m.chunks_exact(w));
    for (v, (d_row, r_row)) in rows.enumerate() {
        for (u, (&d, &r_m)) in d_row.iter().zip(r_row).enumerate() {
            let z = f64::from(r_m) - f64::from(d);
            // NaN in either input makes z NaN, which fails this test too.
            if !(z > 0.0 && z.is_finite()) {
                continue;
            }
            let [x, y] = ray(u, v);
            out.points
                .push(Point3::from(r * Vector3::new(x * z, y * z, z) + t));
            out.pixels.push(v * w + u);
        }
    }
}

/// Intrinsics checked once per call.
struct Intrinsics {
    inv_fx: f64,
    inv_fy: f64,
    cx: f64,
    cy: f64,
    /// `[k1, k2, p1, p2, k3]`, `None` when all zero.
    distortion: Option<[f64; 5]>,
}

impl Intrinsics {
    fn new(camera: &CameraInfo) -> Result<Self> {
        let (fx, fy) = (camera.fx(), camera.fy());
        let usable = [fx, fy, camera.cx(), camera.cy()]
            .iter()
            .all(|v| v.is_finite())
            && fx != 0.0
            && fy != 0.0;
        if !usable {
            return Err(Error::InvalidParameter {
                field: format!("intrinsics of {}", camera.frame_id),
                reason: format!("unusable K {:?}", camera.k),
            });
        }
        let nonzero = camera.d.iter().any(|&c| c != 0.0);
        let distortion = if !nonzero {
            None
        } else if camera.distortion_model == "plumb_bob" && camera.d.len() <= 5 {
            if camera.d.iter().any(|c| !c.is_finite()) {
                return Err(Error::InvalidParameter {
                    field: format!("distortion of {}", camera.frame_id),
                    reason: format!("non-finite coefficients {:?}", camera.d),
                });
            }
            let mut d = [0.0; 5];
            d[..camera.d.len()].copy_from_slice(&camera.d);
            Some(d)
        } else {
            return Err(Error::InvalidParameter {
                field: format!("distortion of {}", camera.frame_id),
                reason: format!(
                    "model {:?} with {} coefficients is not supported (plumb_bob, at most 5)",
                    camera.distortion_model,
                    camera.d.len()
                ),
            });
        };
        Ok(Self {
            inv_fx: 1.0 / fx,
            inv_fy: 1.0 / fy,
            cx: camera.cx(),
            cy: camera.cy(),
            distortion,
        })
    }

    #[inline]
    fn ray(&self, u: usize, v: usize) -> [f64; 2] {
        let xd = (u as f64 - self.cx) * self.inv_fx;
        let yd = (v as f64 - self.cy) * self.inv_fy;
        match &self.distortion {
            None => [xd, yd],
            Some(d) => undistort(d, xd, yd),
        }
    }
}

/// Applies the `plumb_bob` model `[k1, k2, p1, p2, k3]` to a normalised point (the forward model
/// [`undistort`] inverts; tests use it to make distorted pixels).
#[cfg(test)]
fn distort(d: &[f64; 5], x: f64, y: f64) -> (f64, f64) {
    let [k1, k2, p1, p2, k3] = *d;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// Inverts [`distort`] by fixed-point iteration (converges for the mild lens distortion of a
/// ToF camera; stops early once the residual is below 1e-12).
fn undistort(d: &[f64; 5], xd: f64, yd: f64) -> [f64; 2] {
    let [k1, k2, p1, p2, k3] = *d;
    let (mut x, mut y) = (xd, yd);
    for _ in 0..20 {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let (nx, ny) = ((xd - dx) / radial, (yd - dy) / radial);
        let done = (nx - x).abs() + (ny - y).abs() < 1e-12;
        (x, y) = (nx, ny);
        if done {
            break;
        }
    }
    [x, y]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Vector3, planar_pose};
    use crate::processing::CropWindow;

    fn flat(camera: &CameraInfo, depth_m: f32) -> Vec<f32> {
        vec![depth_m; camera.width * camera.height]
    }

    #[test]
    fn deformed_depth_along_each_ray() {
        let cam = CropWindow::default()
            .camera_info(&CameraInfo::pico_flexx("cam"))
            .unwrap();
        let reference = flat(&cam, 0.040);
        let mut map = DeformationMap::zeros(cam.width, cam.height);
        // 3 mm inwards at pixel (100, 50); an invalid pixel at (0, 0).
        map.data_m[50 * cam.width + 100] = 0.003;
        map.data_m[0] = f32::NAN;
        let mut cloud = DeprojectedCloud::default();
        deproject_into(&map, &reference, &cam, &Pose3::identity(), &mut cloud).unwrap();
        assert_eq!(cloud.len(), cam.width * cam.height - 1);
        assert_eq!(cloud.pixels[0], 1);
        let k = cloud
            .pixels
            .iter()
            .position(|&p| p == 50 * cam.width + 100)
            .unwrap();
        let p = cloud.points[k];
        assert!((p.z - 0.037).abs() < 1e-7);
        let expected = cam.deproject(100.0, 50.0, p.z);
        assert!((p - expected).norm() < 1e-12);
        // Undeformed pixels sit on the reference plane.
        assert!((cloud.points[1].z - 0.040).abs() < 1e-7);
        assert_eq!(
            deproject(&map, &reference, &cam, &Pose3::identity()),
            cloud.points
        );
    }

    #[test]
    fn extrinsics_map_points_into_the_grasp_frame() {
        let cam = CameraInfo::pinhole("cam", 4, 3, 100.0);
        let reference = flat(&cam, 0.05);
        let map = DeformationMap::zeros(4, 3);
        let x_grasp_camera = Pose3::new(Vector3::new(0.02, 0.0, 0.1), Vector3::y() * 0.3)
            * planar_pose(0.0, 0.0, 0.1);
        let in_camera = deproject(&map, &reference, &cam, &Pose3::identity());
        let in_grasp = deproject(&map, &reference, &cam, &x_grasp_camera);
        assert_eq!(in_camera.len(), 12);
        for (c, g) in in_camera.iter().zip(&in_grasp) {
            assert!((x_grasp_camera * c - g).norm() < 1e-12);
        }
    }

    #[test]
    fn empty_map_gives_empty_cloud() {
        let cam = CameraInfo::pinhole("cam", 0, 0, 100.0);
        let mut cloud = DeprojectedCloud::default();
        let map = DeformationMap::zeros(0, 0);
        deproject_into(&map, &[], &cam, &Pose3::identity(), &mut cloud).unwrap();
        assert!(cloud.is_empty());
    }

    #[test]
    fn points_behind_the_camera_are_dropped() {
        let cam = CameraInfo::pinhole("cam", 2, 1, 100.0);
        let map = DeformationMap::new(2, 1, vec![0.05, 0.01]).unwrap();
        let pts = deproject(&map, &[0.04, f32::NAN], &cam, &Pose3::identity());
        assert!(pts.is_empty());
    }

    #[test]
    fn mismatched_inputs_are_errors() {
        let cam = CameraInfo::pinhole("cam", 4, 3, 100.0);
        let map = DeformationMap::zeros(4, 3);
        let mut cloud = DeprojectedCloud::default();
        let id = Pose3::identity();
        assert!(matches!(
            deproject_into(&map, &[0.04; 11], &cam, &id, &mut cloud),
            Err(Error::SizeMismatch { .. })
        ));
        let wrong = DeformationMap::zeros(3, 4);
        assert!(matches!(
            deproject_into(&wrong, &[0.04; 12], &cam, &id, &mut cloud),
            Err(Error::ShapeMismatch { .. })
        ));
        assert!(deproject(&wrong, &[0.04; 12], &cam, &id).is_empty());
        let mut bad = cam.clone();
        bad.k[0] = 0.0;
        assert!(RayTable::new(&bad).is_err());
        let mut fisheye = cam.clone();
        fisheye.distortion_model = "equidistant".to_owned();
        fisheye.d = vec![0.1, 0.0, 0.0, 0.0];
        assert!(matches!(
            deproject_into(&map, &[0.04; 12], &fisheye, &id, &mut cloud),
            Err(Error::InvalidParameter { .. })
        ));
    }

    #[test]
    fn distortion_is_inverted() {
        let mut cam = CameraInfo::pico_flexx("cam");
        cam.d = vec![-0.12, 0.05, 0.001, -0.0005, 0.01];
        let d = [-0.12, 0.05, 0.001, -0.0005, 0.01];
        // A point seen through the lens: distort its normalised coordinates, project with K.
        let p = Point3::new(-0.012, 0.008, 0.04);
        let (xd, yd) = distort(&d, p.x / p.z, p.y / p.z);
        let (u, v) = (cam.fx() * xd + cam.cx(), cam.fy() * yd + cam.cy());
        let model = Intrinsics::new(&cam).unwrap();
        let [x, y] = undistort(model.distortion.as_ref().unwrap(), xd, yd);
        assert!((x - p.x / p.z).abs() < 1e-10 && (y - p.y / p.z).abs() < 1e-10);
        // The table gives the same rays as the per-call path, at integer pixels.
        let rays = RayTable::new(&cam).unwrap();
        let (ui, vi) = (u.round() as usize, v.round() as usize);
        assert_eq!(rays.ray(ui, vi), Some(model.ray(ui, vi)));
        assert_eq!(rays.ray(cam.width, 0), None);

        let map = DeformationMap::zeros(cam.width, cam.height);
        let reference = flat(&cam, 0.04);
        let (mut a, mut b) = (DeprojectedCloud::default(), DeprojectedCloud::default());
        let id = Pose3::identity();
        deproject_into(&map, &reference, &cam, &id, &mut a).unwrap();
        deproject_rays_into(&map, &reference, &rays, &id, &mut b).unwrap();
        assert_eq!(a, b);
        // Distortion pulls the corners: they differ from the pinhole rays.
        let pinhole = deproject(&map, &reference, &CameraInfo::pico_flexx("cam"), &id);
        assert!((pinhole[0] - a.points[0]).norm() > 1e-4);
    }
}
