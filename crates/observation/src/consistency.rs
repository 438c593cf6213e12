//! How well a pose of the tool agrees with the whole measured membrane, not only its imprint.
//!
//! A membrane wraps the tool it touches: nowhere can the tool stand between the camera and the
//! membrane. For a hypothesised pose, each pixel's ray is cast against the tool's collision
//! shapes; where the tool would meet the ray in front of the measured membrane (deformed
//! `e = rest depth - tool depth` against the measured `m`), the tool stands through the
//! membrane by `e - m`. A pose turned within a flat face's plane, or a tool read end for end
//! where its section is not the same both ways, puts tool where the membrane is undeformed and
//! is scored down, while the ICP fit to the imprint cannot tell them apart.
//!
//! The check runs on the pooled maps (25 x 20 per membrane, each cell the mean of a 7 x 7 block),
//! whose noise is a seventh of a pixel's: the ray of a cell is the ray of its block's centre
//! pixel.

use crate::imprint::RestSurface;
use membrane_core::DeformationMap;
use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_scene::ToolShape;
use parry3d_f64::query::Ray;

/// One pooled cell's ray.
#[derive(Debug, Clone, Copy)]
struct CellRay {
    /// Index of the cell in the pooled map.
    cell: usize,
    /// The ray with unit z, camera frame (`dir * depth` is the point at that z-depth).
    dir: Vector3,
    /// The rest z-depth of the membrane on this ray, metres.
    rest_z_m: f64,
}

/// The rays of both membranes' pooled cells.
#[derive(Debug, Clone)]
pub struct MembraneRays {
    sides: [Vec<CellRay>; 2],
    pooled_width: usize,
    pooled_height: usize,
}

impl MembraneRays {
    /// The rays of `pooled_width x pooled_height` cells over the rest surfaces (left, right),
    /// one per cell through its block's centre pixel; cells whose centre pixel sees no
    /// membrane are left out.
    pub fn new(rest: &[RestSurface; 2], pooled_width: usize, pooled_height: usize) -> Self {
        let sides = rest.each_ref().map(|r| {
            let (w, h) = (r.width(), r.height());
            let (kx, ky) = (w / pooled_width.max(1), h / pooled_height.max(1));
            let mut rays = Vec::with_capacity(pooled_width * pooled_height);
            if kx == 0 || ky == 0 {
                return rays;
            }
            for pv in 0..pooled_height {
                for pu in 0..pooled_width {
                    let (u, v) = (pu * kx + kx / 2, pv * ky + ky / 2);
                    let Some(d) = r.rest_depth_m(u, v) else {
                        continue;
                    };
                    let p = r.deproject(v * w + u, 0.0);
                    let rest_z_m = f64::from(d);
                    rays.push(CellRay {
                        cell: pv * pooled_width + pu,
                        dir: p.coords / p.z,
                        rest_z_m,
                    });
                }
            }
            rays
        });
        Self {
            sides,
            pooled_width,
            pooled_height,
        }
    }

    /// Whether `maps` have the pooled size these rays were made for.
    pub fn fits(&self, maps: [&DeformationMap; 2]) -> bool {
        maps.iter().all(|m| {
            m.width == self.pooled_width
                && m.height == self.pooled_height
                && m.data_m.len() == m.width * m.height
        })
    }

    /// How the tool at `x_grasp_tool` disagrees with the measured membranes `pooled`, over
    /// every cell with a ray: the root mean square depth by which it stands through them
    /// (beyond `through_tolerance_m`), and the root mean square deformation it leaves
    /// unexplained (measured beyond what the tool pushes there, less
    /// `unexplained_tolerance_m`, which allows for the membrane's drape around the contact),
    /// metres. The cameras are at `x_grasp_camera` (left, right); `placed` is a buffer for
    /// the shapes' poses (it does not reallocate once its capacity suffices).
    #[allow(clippy::too_many_arguments)]
    pub fn disagreement_rms_m(
        &self,
        shapes: &[ToolShape],
        x_grasp_tool: &Pose3,
        x_grasp_camera: &[Pose3; 2],
        pooled: [&DeformationMap; 2],
        through_tolerance_m: f64,
        unexplained_tolerance_m: f64,
        placed: &mut Vec<Pose3>,
    ) -> (f64, f64) {
        let (mut through_sum, mut unexplained_sum) = (0.0, 0.0);
        let mut n = 0usize;
        for (s, rays) in self.sides.iter().enumerate() {
            let x_camera_tool = x_grasp_camera[s].inverse() * x_grasp_tool;
            placed.clear();
            placed.extend(shapes.iter().map(|t| x_camera_tool * t.x_tool_shape));
            let map = &pooled[s].data_m;
            for r in rays {
                let m = f64::from(map[r.cell]);
                if !m.is_finite() {
                    continue;
                }
                n += 1;
                let ray = Ray::new(Point3::origin(), r.dir);
                let mut hit = f64::INFINITY;
                for (iso, t) in placed.iter().zip(shapes) {
                    if let Some(toi) = t.shape.cast_ray(iso, &ray, r.rest_z_m, true) {
                        hit = hit.min(toi);
                    }
                }
                let pushed = if hit < r.rest_z_m {
                    r.rest_z_m - hit
                } else {
                    0.0
                };
                let through = pushed - m.max(0.0) - through_tolerance_m;
                if through > 0.0 {
                    through_sum += through * through;
                }
                let unexplained = m - pushed - unexplained_tolerance_m;
                if unexplained > 0.0 {
                    unexplained_sum += unexplained * unexplained;
                }
            }
        }
        if n == 0 {
            (0.0, 0.0)
        } else {
            let n = n as f64;
            ((through_sum / n).sqrt(), (unexplained_sum / n).sqrt())
        }
    }

    /// The membrane points (grasp frame) of the cells deformed at least `threshold_m` into
    /// `out`, and the deepest deformation of any cell (`NaN` when none is finite).
    pub fn footprint(
        &self,
        pooled: [&DeformationMap; 2],
        x_grasp_camera: &[Pose3; 2],
        threshold_m: f64,
        out: &mut Vec<Point3>,
    ) {
        out.clear();
        for (s, rays) in self.sides.iter().enumerate() {
            let map = &pooled[s].data_m;
            for r in rays {
                let m = f64::from(map[r.cell]);
                if m.is_finite() && m >= threshold_m {
                    let p = Point3::from(r.dir * (r.rest_z_m - m));
                    out.push(x_grasp_camera[s] * p);
                }
            }
        }
    }

    /// The deepest finite deformation of the cells with a ray, metres (`None` when none).
    pub fn deepest_m(&self, pooled: [&DeformationMap; 2]) -> Option<f64> {
        let mut best: Option<f64> = None;
        for (s, rays) in self.sides.iter().enumerate() {
            for r in rays {
                let m = f64::from(pooled[s].data_m[r.cell]);
                if m.is_finite() {
                    best = Some(best.map_or(m, |b| b.max(m)));
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::render_deformation;
    use membrane_core::CameraInfo;
    use membrane_core::Side;
    use membrane_core::math::planar_pose;
    use membrane_core::processing::avg_pool;
    use membrane_core::state::{CROP_HEIGHT, CROP_WIDTH};
    use membrane_scene::{GripperModel, ToolBuilder};

    fn rest(gripper: &GripperModel) -> [RestSurface; 2] {
        Side::BOTH.map(|s| {
            let cam = CameraInfo::pico_flexx(s.camera_frame_id()).cropped(
                crate::model::CROP_U0,
                crate::model::CROP_V0,
                CROP_WIDTH,
                CROP_HEIGHT,
            );
            RestSurface::nominal(gripper, &cam).unwrap()
        })
    }

    #[test]
    fn the_true_pose_stands_through_nothing_and_a_turned_blade_does() {
        // A flat strip gripped on its faces, narrower than the contact patch: turned within its
        // own plane, the ICP fit of its face is the same, but its edges stand where the
        // membrane is not deformed. (A face wider than the patch shows no edge to turn: its
        // turn within its plane leaves no trace in the membrane at all.)
        let tool = ToolBuilder::cuboid("strip", [0.014, 0.008, 0.16])
            .build()
            .unwrap();
        let gripper = GripperModel::load_default().unwrap();
        let rest = rest(&gripper);
        let width = 0.02;
        let cams = Side::BOTH.map(|s| gripper.x_grasp_camera(s, width));
        let truth = planar_pose(0.0, 0.0, 0.2);
        let pooled = Side::BOTH.map(|s| {
            let full = render_deformation(&rest[s.index()], &tool, &truth, &cams[s.index()]);
            avg_pool(&full, 7).unwrap()
        });
        let rays = MembraneRays::new(&rest, 25, 20);
        let maps = [&pooled[0], &pooled[1]];
        assert!(rays.fits(maps));
        let through = |x: &Pose3| {
            rays.disagreement_rms_m(&tool.shapes, x, &cams, maps, 0.001, 0.002, &mut Vec::new())
                .0
        };
        let at_truth = through(&truth);
        let at_turned = through(&planar_pose(0.0, 0.0, 0.2 + 40f64.to_radians()));
        let deepest = rays.deepest_m(maps).unwrap();
        assert!(deepest > 0.003, "deepest {deepest}");
        assert!(at_truth < 1e-4, "true pose stands through by {at_truth}");
        assert!(
            at_turned > 4.0 * at_truth && at_turned > 2e-4,
            "{at_turned} vs {at_truth}"
        );
        let deepest = rays.deepest_m(maps).unwrap();
        let mut pts = Vec::new();
        rays.footprint(maps, &cams, 0.5 * deepest, &mut pts);
        assert!(!pts.is_empty());
    }
}
