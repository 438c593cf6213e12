//! Ray casts and support points on tool shapes: analytic for primitives, parry otherwise.

use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_scene::ToolModel;
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{Capsule, Cuboid, Cylinder};

/// Entry distance of the ray `origin + t dir` (`dir` unit) into the tool posed at `x_frame_tool`
/// in the ray's frame: the smallest `t` in `[0, max_t]` at which it enters a shape, if any.
/// A ray starting inside a shape returns 0.
pub fn ray_entry(
    tool: &ToolModel,
    x_frame_tool: &Pose3,
    origin: &Point3,
    dir: &Vector3,
    max_t: f64,
) -> Option<f64> {
    let mut best: Option<f64> = None;
    for s in &tool.shapes {
        let iso = x_frame_tool * s.x_tool_shape;
        let o = iso.inverse_transform_point(origin);
        let d = iso.inverse_transform_vector(dir);
        let hit = if let Some(c) = s.shape.as_cylinder() {
            cylinder_entry(c, &o, &d)
        } else if let Some(b) = s.shape.as_ball() {
            ball_entry(b.radius, &o.coords, &d)
        } else if let Some(c) = s.shape.as_capsule() {
            capsule_entry(c, &o, &d)
        } else if let Some(c) = s.shape.as_cuboid() {
            cuboid_entry(c, &o, &d)
        } else {
            s.shape.cast_local_ray(&Ray::new(o, d), max_t, true)
        };
        if let Some(t) = hit
            && t <= max_t
            && best.is_none_or(|b| t < b)
        {
            best = Some(t);
        }
    }
    best
}

/// Entry of a ray into a ball centred at the origin (`o` relative to the centre).
fn ball_entry(radius: f64, o: &Vector3, d: &Vector3) -> Option<f64> {
    let b = o.dot(d);
    let c = o.norm_squared() - radius * radius;
    if c <= 0.0 {
        return Some(0.0);
    }
    let disc = b * b - c;
    if disc < 0.0 || b > 0.0 {
        return None;
    }
    Some(-b - disc.sqrt())
}

/// Entry interval `[t0, t1]` of the ray into a slab `|coord| <= half`.
fn slab(o: f64, d: f64, half: f64) -> Option<(f64, f64)> {
    if d.abs() < 1e-15 {
        return (o.abs() <= half).then_some((f64::NEG_INFINITY, f64::INFINITY));
    }
    let t0 = (-half - o) / d;
    let t1 = (half - o) / d;
    Some((t0.min(t1), t0.max(t1)))
}

fn cylinder_entry(c: &Cylinder, o: &Point3, d: &Vector3) -> Option<f64> {
    // Infinite cylinder x^2 + z^2 = r^2 (parry's cylinders run along local y), then the caps.
    let (ax, az) = (d.x, d.z);
    let a = ax * ax + az * az;
    let b = o.x * ax + o.z * az;
    let cc = o.x * o.x + o.z * o.z - c.radius * c.radius;
    let side = if a < 1e-15 {
        (cc <= 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY))?
    } else {
        let disc = b * b - a * cc;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        ((-b - s) / a, (-b + s) / a)
    };
    let caps = slab(o.y, d.y, c.half_height)?;
    let t0 = side.0.max(caps.0);
    let t1 = side.1.min(caps.1);
    (t0 <= t1 && t1 >= 0.0).then_some(t0.max(0.0))
}

fn cuboid_entry(c: &Cuboid, o: &Point3, d: &Vector3) -> Option<f64> {
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    for i in 0..3 {
        let (a, b) = slab(o[i], d[i], c.half_extents[i])?;
        t0 = t0.max(a);
        t1 = t1.min(b);
    }
    (t0 <= t1 && t1 >= 0.0).then_some(t0.max(0.0))
}

fn capsule_entry(c: &Capsule, o: &Point3, d: &Vector3) -> Option<f64> {
    let a = c.segment.a;
    let b = c.segment.b;
    let r = c.radius;
    let axis = b - a;
    let len = axis.norm();
    let mut best: Option<f64> = None;
    let mut consider = |t: Option<f64>| {
        if let Some(t) = t
            && best.is_none_or(|b| t < b)
        {
            best = Some(t);
        }
    };
    consider(ball_entry(r, &(o - a), d));
    consider(ball_entry(r, &(o - b), d));
    if len > 1e-12 {
        let u = axis / len;
        // Cylinder of radius r about the segment, clipped to the segment's length.
        let oa = o - a;
        let dp = d - u * d.dot(&u);
        let op = oa - u * oa.dot(&u);
        let qa = dp.norm_squared();
        let qb = op.dot(&dp);
        let qc = op.norm_squared() - r * r;
        let side = if qa < 1e-15 {
            (qc <= 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY))
        } else {
            let disc = qb * qb - qa * qc;
            (disc >= 0.0).then(|| {
                let s = disc.sqrt();
                ((-qb - s) / qa, (-qb + s) / qa)
            })
        };
        let along = slab(oa.dot(&u) - 0.5 * len, d.dot(&u), 0.5 * len);
        if let (Some(side), Some(along)) = (side, along) {
            let t0 = side.0.max(along.0);
            let t1 = side.1.min(along.1);
            if t0 <= t1 && t1 >= 0.0 {
                consider(Some(t0.max(0.0)));
            }
        }
    }
    best
}

/// The point of the tool (posed at `x_frame_tool`) furthest along `dir`, in that frame.
///
/// Uses the shapes' support maps; shapes without one (meshes, compounds) fall back to the
/// tool's sampled surface points.
pub fn support_point(tool: &ToolModel, x_frame_tool: &Pose3, dir: &Vector3) -> Point3 {
    let mut best = Point3::origin();
    let mut best_dot = f64::NEG_INFINITY;
    let mut consider = |p: Point3| {
        let d = p.coords.dot(dir);
        if d > best_dot {
            best_dot = d;
            best = p;
        }
    };
    let mut need_points = false;
    for s in &tool.shapes {
        let iso = x_frame_tool * s.x_tool_shape;
        if let Some(sm) = s.shape.as_support_map() {
            let local_dir = iso.inverse_transform_vector(dir);
            consider(iso * sm.local_support_point(&local_dir));
        } else {
            need_points = true;
        }
    }
    if need_points || tool.shapes.is_empty() {
        for p in &tool.points_tool {
            consider(x_frame_tool * p);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use membrane_scene::ToolBuilder;
    use parry3d_f64::shape::SharedShape;

    #[test]
    fn analytic_casts_match_parry() {
        let shapes = [
            SharedShape::cylinder(0.05, 0.007),
            SharedShape::capsule_y(0.04, 0.006),
            SharedShape::cuboid(0.01, 0.03, 0.006),
            SharedShape::ball(0.01),
        ];
        let mut tool = ToolBuilder::cylinder("t", 0.1, 0.007)
            .mass_kg(0.02)
            .build()
            .unwrap();
        let pose = Pose3::new(
            Vector3::new(0.001, 0.002, 0.03),
            Vector3::new(0.3, 0.2, 0.1),
        );
        for shape in shapes {
            tool.shapes[0].shape = shape.clone();
            for i in 0..40 {
                let o = Point3::new(-0.02 + 0.001 * i as f64, 0.003, -0.02);
                let d = Vector3::new(0.05, 0.02, 1.0).normalize();
                let ours = ray_entry(&tool, &pose, &o, &d, 1.0);
                let iso = pose * tool.shapes[0].x_tool_shape;
                let theirs = shape.cast_ray(&iso, &Ray::new(o, d), 1.0, true);
                match (ours, theirs) {
                    (Some(a), Some(b)) => assert!((a - b).abs() < 1e-6, "{a} vs {b}"),
                    (None, None) => {}
                    other => panic!("mismatch {other:?} for {:?}", shape.shape_type()),
                }
            }
        }
    }
}
