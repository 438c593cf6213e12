//! A rigid-imprint membrane model for tests, benches and examples.
//!
//! Where a tool placed in the grasp frame reaches inside a membrane's rest surface, the membrane
//! takes the tool's shape: along each camera ray the deformation is `rest depth - depth of the
//! first tool hit`, zero elsewhere. It has none of the simulator's physics (no hugging beyond the
//! contact patch, no bulge, no noise); it exists so this crate can check its own geometry
//! without `membrane-sim`.

use crate::imprint::RestSurface;
use membrane_core::DeformationMap;
use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_scene::ToolModel;
use parry3d_f64::query::Ray;

/// Renders one membrane's deformation map for `tool` at `x_grasp_tool`, camera at
/// `x_grasp_camera`.
pub fn render_deformation(
    rest: &RestSurface,
    tool: &ToolModel,
    x_grasp_tool: &Pose3,
    x_grasp_camera: &Pose3,
) -> DeformationMap {
    let x_camera_tool = x_grasp_camera.inverse() * x_grasp_tool;
    let shapes: Vec<(Pose3, &dyn parry3d_f64::shape::Shape)> = tool
        .shapes
        .iter()
        .map(|s| (x_camera_tool * s.x_tool_shape, s.shape.as_ref()))
        .collect();
    let (w, h) = (rest.width(), rest.height());
    let mut map = DeformationMap::zeros(w, h);
    for v in 0..h {
        for u in 0..w {
            let Some(d_rest) = rest.rest_depth_m(u, v) else {
                map.data_m[v * w + u] = f32::NAN;
                continue;
            };
            let d_rest = f64::from(d_rest);
            // The rest point's ray, scaled to unit z so the time of impact is the z-depth.
            let p = rest.deproject(v * w + u, 0.0);
            let dir = Vector3::new(p.x / p.z, p.y / p.z, 1.0);
            let ray = Ray::new(Point3::origin(), dir);
            let mut hit = f64::INFINITY;
            for (iso, shape) in &shapes {
                if let Some(t) = shape.cast_ray(iso, &ray, d_rest, true) {
                    hit = hit.min(t);
                }
            }
            if hit < d_rest {
                map.data_m[v * w + u] = (d_rest - hit) as f32;
            }
        }
    }
    map
}
