//! ToF rendering of a membrane: per-pixel rays precomputed against the rest shape, then the
//! deformed depth from the membrane's deflection grid.
//!
//! The camera's optical frame is parallel to the bubble's footprint frame and sits
//! `camera_depth_m` behind the plate, so the z-depth of the deformed surface is the rest z-depth
//! minus the deflection `w` (which is along the optical axis). The lateral shift of the hit point
//! under deformation is neglected.

use crate::config::CameraParams;
use crate::membrane::{Membrane, MembraneGrid, RestShape};
use membrane_core::CameraInfo;
use rand::Rng;
use rand_distr::StandardNormal;

/// One pixel's precomputed ray.
#[derive(Debug, Clone, Copy)]
struct PixelRay {
    /// z-depth of the rest surface along the ray, metres.
    depth_rest_m: f64,
    /// Hit point on the rest surface, footprint coordinates.
    x_m: f64,
    y_m: f64,
    /// Unnormalised ray `(u', v', 1)` over its norm, for the grazing test.
    dir: [f64; 3],
    /// Rest surface gradient at the hit.
    grad_rest: (f64, f64),
}

/// Renders one bubble's depth images.
#[derive(Debug, Clone)]
pub struct MembraneRenderer {
    /// The camera model.
    pub info: CameraInfo,
    params: CameraParams,
    pixels: Vec<Option<PixelRay>>,
}

impl MembraneRenderer {
    /// Precomputes every pixel's hit on the rest surface (`BubbleGeometry::rest_hit`; the
    /// camera sits the geometry's `camera_depth_m` behind the footprint plane).
    pub fn new(info: CameraInfo, rest: &RestShape, params: CameraParams) -> Self {
        let mut pixels = Vec::with_capacity(info.width * info.height);
        for v in 0..info.height {
            for u in 0..info.width {
                let r = info.ray(u as f64, v as f64);
                pixels.push(rest.geometry().rest_hit(r.x, r.y).and_then(|(t, x, y)| {
                    let n = (r.x * r.x + r.y * r.y + 1.0).sqrt();
                    let px = PixelRay {
                        depth_rest_m: t,
                        x_m: x,
                        y_m: y,
                        dir: [r.x / n, r.y / n, 1.0 / n],
                        grad_rest: rest.gradient(x, y),
                    };
                    (t * n <= params.max_range_m).then_some(px)
                }));
            }
        }
        Self {
            info,
            params,
            pixels,
        }
    }

    /// Renders the membrane's current deflection: z-depth per pixel in metres, `NaN` where
    /// invalid. With `rng`, adds Gaussian noise of `noise_fraction` of the distance.
    pub fn render<R: Rng>(&self, membrane: &Membrane, mut rng: Option<&mut R>) -> Vec<f32> {
        let grid = &membrane.grid;
        let w = &membrane.deflection_m;
        let (gx, gy) = node_gradients(grid, w);
        let cos_max = self.params.grazing_angle_rad.cos();
        let mut out = Vec::with_capacity(self.pixels.len());
        for px in &self.pixels {
            let Some(px) = px else {
                out.push(f32::NAN);
                continue;
            };
            let Some((k, wx, wy)) = grid.cell(px.x_m, px.y_m) else {
                out.push(f32::NAN);
                continue;
            };
            let nx = grid.nx;
            let bil = |f: &[f64]| {
                (1.0 - wy) * ((1.0 - wx) * f[k] + wx * f[k + 1])
                    + wy * ((1.0 - wx) * f[k + nx] + wx * f[k + nx + 1])
            };
            let defl = bil(w);
            // Deformed surface z = z_rest - w: normal ~ (-dz/dx, -dz/dy, 1).
            let sx = px.grad_rest.0 - bil(&gx);
            let sy = px.grad_rest.1 - bil(&gy);
            let nn = (sx * sx + sy * sy + 1.0).sqrt();
            let cos = (-sx * px.dir[0] - sy * px.dir[1] + px.dir[2]).abs() / nn;
            if cos < cos_max {
                out.push(f32::NAN);
                continue;
            }
            let mut depth = px.depth_rest_m - defl;
            if let Some(rng) = rng.as_deref_mut() {
                let n: f64 = rng.sample(StandardNormal);
                depth += n * self.params.noise_fraction * depth;
            }
            out.push(depth as f32);
        }
        out
    }

    /// The rest (undeformed, noise-free) depth image.
    pub fn rest_depth(&self) -> Vec<f32> {
        self.pixels
            .iter()
            .map(|p| p.map_or(f32::NAN, |p| p.depth_rest_m as f32))
            .collect()
    }

    /// Deflection (rest depth minus depth) per pixel, noise-free, from the membrane grid;
    /// `NaN` outside the footprint.
    pub fn deflection(&self, membrane: &Membrane) -> Vec<f32> {
        self.pixels
            .iter()
            .map(|p| {
                p.map_or(f32::NAN, |p| {
                    membrane
                        .grid
                        .interpolate(&membrane.deflection_m, p.x_m, p.y_m)
                        as f32
                })
            })
            .collect()
    }
}

/// Central-difference gradients of a node field.
fn node_gradients(grid: &MembraneGrid, w: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (nx, ny) = (grid.nx, grid.ny);
    let inv = 0.5 / grid.spacing_m;
    let mut gx = vec![0.0; w.len()];
    let mut gy = vec![0.0; w.len()];
    for j in 1..ny - 1 {
        for i in 1..nx - 1 {
            let k = j * nx + i;
            gx[k] = (w[k + 1] - w[k - 1]) * inv;
            gy[k] = (w[k + nx] - w[k - nx]) * inv;
        }
    }
    (gx, gy)
}
