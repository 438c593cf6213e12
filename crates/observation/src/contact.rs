//! Contact detection from the wrench and projection onto the object-environment contact
//! manifold.
//!
//! When the force the wrist measures along the environment normal exceeds a threshold, the tool
//! is taken to touch the environment: the estimate is translated along the normal until the
//! tool's lowest point lies on the surface (no penetration, no gap), orientation unchanged, so
//! the ICP fit's shape is kept.

use crate::error::{Error, Result};
use crate::surface::ToolSurface;
use membrane_core::Wrench;
use membrane_core::math::{Point3, Pose3, Vector3};

/// A plane: the points `x` with `normal . (x - point) = 0`; `normal` points into free space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// A point on the plane.
    pub point: Point3,
    /// Unit normal, towards the side the tool is on.
    pub normal: Vector3,
}

impl Plane {
    /// A plane through `point` with normal `normal` (normalised here).
    pub fn new(point: Point3, normal: Vector3) -> Result<Self> {
        let n = normal.norm();
        if !(n.is_finite() && n > 1e-12 && point.coords.iter().all(|c| c.is_finite())) {
            return Err(Error::InvalidInput {
                field: "plane",
                reason: "normal must be finite and non-zero, point finite",
            });
        }
        Ok(Self {
            point,
            normal: normal / n,
        })
    }

    /// The same plane expressed in frame `a`, given `x_a_b` with the plane in `b`
    /// (e.g. `x_grasp_world = x_world_grasp.inverse()` to bring a world plane to the grasp frame).
    pub fn transformed(&self, x_a_b: &Pose3) -> Self {
        Self {
            point: x_a_b * self.point,
            normal: x_a_b.rotation * self.normal,
        }
    }

    /// Signed distance of `p` from the plane (positive on the normal's side).
    pub fn signed_distance(&self, p: &Point3) -> f64 {
        self.normal.dot(&(p - self.point))
    }
}

/// Whether the wrench (in the F/T frame at `x_grasp_ft`) indicates contact with `plane` (grasp
/// frame): the magnitude of its force along the normal exceeds `threshold_n`.
pub fn in_contact(wrench_ft: &Wrench, x_grasp_ft: &Pose3, plane: &Plane, threshold_n: f64) -> bool {
    let f_grasp = x_grasp_ft.rotation * wrench_ft.force_n;
    f_grasp.dot(&plane.normal).abs() > threshold_n
}

/// Signed distance from `plane` to the tool's lowest point along its normal, with the tool at
/// `x_grasp_tool` (negative: penetration).
pub fn clearance(tool: &ToolSurface, x_grasp_tool: &Pose3, plane: &Plane) -> f64 {
    let n_tool = x_grasp_tool.rotation.inverse() * plane.normal;
    let lowest_tool = tool.min_along(&n_tool);
    // n . (R x + t - p0) = (R^T n) . x + n . (t - p0)
    lowest_tool
        + plane
            .normal
            .dot(&(x_grasp_tool.translation.vector - plane.point.coords))
}

/// Translates `x_grasp_tool` along the plane normal so the tool touches the plane; returns the
/// new pose and the signed shift applied along the normal, metres.
pub fn project_to_contact(tool: &ToolSurface, x_grasp_tool: &Pose3, plane: &Plane) -> (Pose3, f64) {
    slide(tool, x_grasp_tool, plane, &plane.normal, 1.0)
}

/// Translates `x_grasp_tool` along the unit `direction` (grasp frame) so the tool touches the
/// plane; returns the new pose and the signed shift along `direction`, metres. Falls back to
/// [`project_to_contact`] (shift along the normal) when `direction` meets the plane at less
/// than `min_incidence_rad`, where sliding along it would go far for little height.
pub fn project_to_contact_along(
    tool: &ToolSurface,
    x_grasp_tool: &Pose3,
    plane: &Plane,
    direction: &Vector3,
    min_incidence_rad: f64,
) -> (Pose3, f64) {
    let along = plane.normal.dot(direction);
    if along.abs() >= min_incidence_rad.sin() && along.abs() > 1e-9 {
        slide(tool, x_grasp_tool, plane, direction, along)
    } else {
        project_to_contact(tool, x_grasp_tool, plane)
    }
}

/// Moves the pose along `direction`, whose component along the normal is `along` (non-zero),
/// until the clearance is zero: a translation `t v` moves the lowest point by `t (n . v)`.
fn slide(
    tool: &ToolSurface,
    x_grasp_tool: &Pose3,
    plane: &Plane,
    direction: &Vector3,
    along: f64,
) -> (Pose3, f64) {
    let shift = -clearance(tool, x_grasp_tool, plane) / along;
    let mut out = *x_grasp_tool;
    out.translation.vector += direction * shift;
    (out, shift)
}
