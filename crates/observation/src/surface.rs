//! Closest-point queries on a tool's surface: analytic on parry primitives, a kd-tree on
//! meshes and point clouds.
//!
//! ICP needs, for a point in the tool frame, the nearest point *on the surface* (also from the
//! inside: an imprint point that the current estimate puts inside the tool must be pulled out to
//! the skin, so parry's projections are called with `solid = false`). Primitive shapes (ball,
//! cuboid, capsule, cylinder, cone, convex polyhedra, round shapes) use parry's closed-form
//! projections; triangle meshes are sampled evenly (area-weighted, seeded) and searched with a
//! kd-tree ([`crate::kdtree`]), as are bare point clouds.

use crate::config::SurfaceConfig;
use crate::error::{Error, Result};
use crate::kdtree::KdTree;
use membrane_core::math::{Matrix3, Point3, Pose3, Vector3};
use membrane_scene::{SurfaceSampler, ToolModel};
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{ShapeType, SharedShape};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Something ICP can register points against.
pub trait ClosestPoint: Sync {
    /// The point of the surface nearest to `p`, both in the surface's frame.
    fn closest_point(&self, p: &Point3) -> Point3;

    /// Whether [`ClosestPoint::closest_point_hinted`] uses its hint (ICP then keeps one per
    /// source point).
    fn uses_hints(&self) -> bool {
        false
    }

    /// The same point as [`ClosestPoint::closest_point`], given `hint`: what the last query of
    /// a nearby point left there (`u32::MAX` for none), updated for the next one. The result
    /// must not depend on the hint, only the time it takes.
    fn closest_point_hinted(&self, p: &Point3, hint: &mut u32) -> Point3 {
        let _ = hint;
        self.closest_point(p)
    }
}

/// A kd-tree over a point set.
pub struct PointCloudSurface {
    points: Vec<[f64; 3]>,
    tree: KdTree,
}

impl std::fmt::Debug for PointCloudSurface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointCloudSurface")
            .field("points", &self.points.len())
            .finish()
    }
}

impl PointCloudSurface {
    /// Builds the tree; non-finite points are rejected.
    pub fn new(points: &[Point3]) -> Result<Self> {
        if points.is_empty() {
            return Err(Error::Empty {
                what: "point cloud",
            });
        }
        if points
            .iter()
            .any(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(Error::InvalidInput {
                field: "point cloud",
                reason: "contains a non-finite coordinate",
            });
        }
        let points: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = KdTree::new(&points);
        Ok(Self { points, tree })
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud is empty (never, once built).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points.
    pub fn points(&self) -> impl Iterator<Item = Point3> + '_ {
        self.points.iter().map(|p| Point3::new(p[0], p[1], p[2]))
    }

    /// The nearest point to `p` closer than `bound_d2` (squared), if any.
    fn nearest_within(&self, p: &Point3, bound_d2: f64) -> Option<(f64, Point3)> {
        let (d2, i) = self
            .tree
            .nearest(&[p.x, p.y, p.z], Some((bound_d2, u32::MAX)))?;
        let q = self.tree.point(i as usize);
        Some((d2, Point3::new(q[0], q[1], q[2])))
    }

    fn nearest(&self, p: &Point3) -> (f64, Point3) {
        self.nearest_within(p, f64::INFINITY)
            .unwrap_or((f64::INFINITY, *p))
    }
}

impl ClosestPoint for PointCloudSurface {
    fn closest_point(&self, p: &Point3) -> Point3 {
        self.nearest(p).1
    }

    fn uses_hints(&self) -> bool {
        true
    }

    fn closest_point_hinted(&self, p: &Point3, hint: &mut u32) -> Point3 {
        let q = [p.x, p.y, p.z];
        let bound = (*hint < self.tree.len() as u32).then(|| {
            let h = self.tree.point(*hint as usize);
            let (x, y, z) = (h[0] - q[0], h[1] - q[1], h[2] - q[2]);
            (x * x + y * y + z * z, *hint)
        });
        match self.tree.nearest(&q, bound) {
            Some((_, i)) => {
                *hint = i;
                let c = self.tree.point(i as usize);
                Point3::new(c[0], c[1], c[2])
            }
            None => *p,
        }
    }
}

/// A primitive's projection, resolved once at construction so that the closest-point query
/// (the ICP's inner loop) does not downcast the shape every time.
enum Projector {
    Cylinder(parry3d_f64::shape::Cylinder),
    Capsule(parry3d_f64::shape::Capsule),
    Cuboid(parry3d_f64::shape::Cuboid),
    Ball(parry3d_f64::shape::Ball),
    Other,
}

impl Projector {
    fn new(shape: &SharedShape) -> Self {
        if let Some(c) = shape.as_cylinder() {
            Self::Cylinder(*c)
        } else if let Some(c) = shape.as_capsule() {
            Self::Capsule(*c)
        } else if let Some(b) = shape.as_cuboid() {
            Self::Cuboid(*b)
        } else if let Some(b) = shape.as_ball() {
            Self::Ball(*b)
        } else {
            Self::Other
        }
    }
}

enum PartKind {
    /// A parry shape with a closed-form projection and support map.
    Primitive(SharedShape, Projector),
    /// Samples of a mesh (or a bare point cloud); `support` holds the points used for
    /// support queries (the mesh vertices, or the cloud itself).
    Sampled {
        cloud: PointCloudSurface,
        support: Vec<Point3>,
    },
}

struct Part {
    x_tool_part: Pose3,
    x_part_tool: Pose3,
    /// `x_part_tool` as a matrix and translation (cheaper to apply than a quaternion).
    r_part_tool: Matrix3,
    t_part_tool: Vector3,
    /// `x_tool_part` likewise.
    r_tool_part: Matrix3,
    t_tool_part: Vector3,
    /// Bounding sphere in the tool frame, to skip parts that cannot hold the closest point.
    centre_tool: Point3,
    radius_m: f64,
    kind: PartKind,
}

impl Part {
    fn new(x_tool_part: Pose3, kind: PartKind) -> Self {
        let x_part_tool = x_tool_part.inverse();
        let (centre_local, radius_m) = match &kind {
            PartKind::Primitive(shape, _) => {
                let bs = shape.compute_local_bounding_sphere();
                (bs.center, bs.radius)
            }
            PartKind::Sampled { cloud, .. } => {
                let n = cloud.len() as f64;
                let c = cloud.points().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
                let r = cloud
                    .points()
                    .map(|p| (p.coords - c).norm())
                    .fold(0.0, f64::max);
                (Point3::from(c), r)
            }
        };
        Self {
            x_tool_part,
            x_part_tool,
            r_part_tool: x_part_tool.rotation.to_rotation_matrix().into_inner(),
            t_part_tool: x_part_tool.translation.vector,
            r_tool_part: x_tool_part.rotation.to_rotation_matrix().into_inner(),
            t_tool_part: x_tool_part.translation.vector,
            centre_tool: x_tool_part * centre_local,
            radius_m,
            kind,
        }
    }
}

/// The surface of a tool, in the tool frame.
pub struct ToolSurface {
    name: String,
    parts: Vec<Part>,
}

impl std::fmt::Debug for ToolSurface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kinds: Vec<&str> = self
            .parts
            .iter()
            .map(|p| match &p.kind {
                PartKind::Primitive(..) => "primitive",
                PartKind::Sampled { .. } => "sampled",
            })
            .collect();
        f.debug_struct("ToolSurface")
            .field("name", &self.name)
            .field("parts", &kinds)
            .finish()
    }
}

fn is_primitive(t: ShapeType) -> bool {
    matches!(
        t,
        ShapeType::Ball
            | ShapeType::Cuboid
            | ShapeType::Capsule
            | ShapeType::Cylinder
            | ShapeType::Cone
            | ShapeType::ConvexPolyhedron
            | ShapeType::RoundCuboid
            | ShapeType::RoundCylinder
            | ShapeType::RoundCone
            | ShapeType::RoundConvexPolyhedron
            | ShapeType::Segment
            | ShapeType::Triangle
            | ShapeType::RoundTriangle
    )
}

impl ToolSurface {
    /// The surface of a tool model: its collision shapes, or its point cloud when it has none.
    pub fn from_tool(tool: &ToolModel, config: &SurfaceConfig) -> Result<Self> {
        let mut parts = Vec::new();
        for s in &tool.shapes {
            push_shape(&tool.name, s.x_tool_shape, &s.shape, config, &mut parts)?;
        }
        if parts.is_empty() && !tool.points_tool.is_empty() {
            let cloud = PointCloudSurface::new(&tool.points_tool)?;
            parts.push(Part::new(
                Pose3::identity(),
                PartKind::Sampled {
                    cloud,
                    support: tool.points_tool.clone(),
                },
            ));
        }
        if parts.is_empty() {
            return Err(Error::Empty {
                what: "tool model (no shapes and no points)",
            });
        }
        Ok(Self {
            name: tool.name.clone(),
            parts,
        })
    }

    /// The tool's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The closest surface point to `p_tool` and its squared distance.
    pub fn closest(&self, p_tool: &Point3) -> (f64, Point3) {
        let mut no_hint = u32::MAX;
        self.closest_hinted(p_tool, &mut no_hint)
    }

    /// The smallest value of `direction_tool . x` over the tool's points `x` (tool frame).
    ///
    /// Used for the contact projection: with `direction` the environment normal, this is the
    /// tool's lowest point along it.
    pub fn min_along(&self, direction_tool: &Vector3) -> f64 {
        self.lowest_along(direction_tool).0
    }

    /// The tool's point farthest along `direction_tool` (tool frame): its support point. The
    /// origin for a tool without parts.
    pub fn support_point(&self, direction_tool: &Vector3) -> Point3 {
        self.lowest_along(&-direction_tool).1
    }

    /// The smallest value of `direction_tool . x` over the tool's points and a point where it
    /// is reached.
    fn lowest_along(&self, direction_tool: &Vector3) -> (f64, Point3) {
        let mut best = (f64::INFINITY, Point3::origin());
        for part in &self.parts {
            let candidate = match &part.kind {
                PartKind::Primitive(shape, _) => {
                    let d_local = part.x_part_tool.rotation * (-direction_tool);
                    shape.as_support_map().map(|sm| {
                        let s = part.x_tool_part * sm.local_support_point(&d_local);
                        (direction_tool.dot(&s.coords), s)
                    })
                }
                PartKind::Sampled { support, .. } => support
                    .iter()
                    .map(|s| {
                        let p = part.x_tool_part * s;
                        (direction_tool.dot(&p.coords), p)
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0)),
            };
            if let Some(c) = candidate
                && c.0 < best.0
            {
                best = c;
            }
        }
        best
    }
}

/// Bits of a [`ToolSurface`] hint that index the point within its part's cloud.
const HINT_POINT_BITS: u32 = 24;

/// The point bits of a [`ToolSurface`] hint that names a primitive part (its projection is
/// exact, so the hint only says which part to project onto first).
const HINT_PRIMITIVE: u32 = (1 << HINT_POINT_BITS) - 1;

impl ToolSurface {
    /// [`ToolSurface::closest`] starting from `hint` (the part, and for a sampled part the
    /// point, that the last query of a nearby point found; or `u32::MAX`), which it updates.
    /// The hinted part is tried first and its distance bounds every other part's: parts whose
    /// bounding sphere lies farther are skipped, and the clouds of mesh parts are searched
    /// only for nearer points. The result is the nearest point whatever the hint (distances
    /// compared in the tool frame, to rounding; on a tie the first part in order).
    pub fn closest_hinted(&self, p_tool: &Point3, hint: &mut u32) -> (f64, Point3) {
        let mask = (1u32 << HINT_POINT_BITS) - 1;
        // (squared distance, point, part)
        let mut best = (f64::INFINITY, *p_tool, usize::MAX);
        let mut skip = usize::MAX;
        if *hint != u32::MAX
            && let Some(part) = self.parts.get((*hint >> HINT_POINT_BITS) as usize)
        {
            let pi = (*hint >> HINT_POINT_BITS) as usize;
            match &part.kind {
                PartKind::Sampled { cloud, .. } if ((*hint & mask) as usize) < cloud.len() => {
                    let h = cloud.tree.point((*hint & mask) as usize);
                    let c = Point3::from(
                        part.r_tool_part * Vector3::new(h[0], h[1], h[2]) + part.t_tool_part,
                    );
                    best = ((c - p_tool).norm_squared(), c, pi);
                }
                PartKind::Primitive(shape, projector) if *hint & mask == HINT_PRIMITIVE => {
                    let local = Point3::from(part.r_part_tool * p_tool.coords + part.t_part_tool);
                    let c_local = project_primitive(projector, shape, &local);
                    let c = Point3::from(part.r_tool_part * c_local.coords + part.t_tool_part);
                    best = ((c - p_tool).norm_squared(), c, pi);
                    skip = pi;
                }
                _ => {}
            }
        }
        for (pi, part) in self.parts.iter().enumerate() {
            if pi == skip {
                continue;
            }
            let gap = (p_tool - part.centre_tool).norm() - part.radius_m;
            if gap > 0.0 && gap * gap >= best.0 && (gap * gap > best.0 || pi > best.2) {
                continue;
            }
            let local = Point3::from(part.r_part_tool * p_tool.coords + part.t_part_tool);
            let (c_local, found) = match &part.kind {
                PartKind::Primitive(shape, projector) => {
                    (project_primitive(projector, shape, &local), HINT_PRIMITIVE)
                }
                PartKind::Sampled { cloud, .. } => {
                    match cloud
                        .tree
                        .nearest(&[local.x, local.y, local.z], Some((best.0, u32::MAX)))
                    {
                        Some((_, i)) => {
                            let c = cloud.tree.point(i as usize);
                            (Point3::new(c[0], c[1], c[2]), i)
                        }
                        None => continue,
                    }
                }
            };
            let c = Point3::from(part.r_tool_part * c_local.coords + part.t_tool_part);
            let d2 = (c - p_tool).norm_squared();
            if d2 < best.0 || (d2 == best.0 && pi < best.2) {
                best = (d2, c, pi);
                if found < mask && pi < (1 << (32 - HINT_POINT_BITS)) - 1 {
                    *hint = ((pi as u32) << HINT_POINT_BITS) | found;
                } else if found == HINT_PRIMITIVE && pi < (1 << (32 - HINT_POINT_BITS)) - 1 {
                    *hint = ((pi as u32) << HINT_POINT_BITS) | HINT_PRIMITIVE;
                }
            }
        }
        (best.0, best.1)
    }
}

impl ClosestPoint for ToolSurface {
    fn closest_point(&self, p: &Point3) -> Point3 {
        self.closest(p).1
    }

    fn uses_hints(&self) -> bool {
        // A hint names the part to try first (and a sampled part's point), so it pays with
        // more than one part or with a cloud.
        self.parts.len() > 1
            || self
                .parts
                .iter()
                .any(|p| matches!(p.kind, PartKind::Sampled { .. }))
    }

    fn closest_point_hinted(&self, p: &Point3, hint: &mut u32) -> Point3 {
        self.closest_hinted(p, hint).1
    }
}

#[inline]
fn project_primitive(projector: &Projector, shape: &SharedShape, p: &Point3) -> Point3 {
    // Static dispatch for the common primitives; all are parry's closed-form projections.
    match projector {
        Projector::Cylinder(c) => c.project_local_point(p, false).point,
        Projector::Capsule(c) => c.project_local_point(p, false).point,
        Projector::Cuboid(b) => b.project_local_point(p, false).point,
        Projector::Ball(b) => b.project_local_point(p, false).point,
        Projector::Other => shape.project_local_point(p, false).point,
    }
}

fn push_shape(
    tool: &str,
    x_tool_shape: Pose3,
    shape: &SharedShape,
    config: &SurfaceConfig,
    parts: &mut Vec<Part>,
) -> Result<()> {
    let t = shape.shape_type();
    if let Some(compound) = shape.as_compound() {
        for (x_shape_sub, sub) in compound.shapes() {
            push_shape(tool, x_tool_shape * x_shape_sub, sub, config, parts)?;
        }
        return Ok(());
    }
    let kind = if is_primitive(t) {
        PartKind::Primitive(shape.clone(), Projector::new(shape))
    } else if let Some(mesh) = shape.as_trimesh() {
        // Area-weighted samples at about the configured spacing, plus the vertices.
        let mut rng = ChaCha8Rng::seed_from_u64(config.mesh_sample_seed);
        let samples = SurfaceSampler::new(mesh.vertices(), mesh.indices())
            .map_err(|e| Error::InvalidParameter {
                field: format!("tool {tool:?}: mesh"),
                reason: e.to_string(),
            })?
            .sample_at_spacing(config.mesh_sample_spacing_m, &mut rng);
        let cloud = PointCloudSurface::new(&samples)?;
        PartKind::Sampled {
            cloud,
            support: mesh.vertices().to_vec(),
        }
    } else {
        return Err(Error::UnsupportedShape {
            tool: tool.to_owned(),
            shape_type: format!("{t:?}"),
        });
    };
    parts.push(Part::new(x_tool_shape, kind));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use membrane_scene::{ToolBuilder, ToolShape};
    use rand::Rng;

    /// A tool of the scene's builder whose only shape is `shape` (shapes the builder has no
    /// primitive for included).
    pub(crate) fn tool_with(shape: SharedShape, x_tool_shape: Pose3) -> ToolModel {
        let mut tool = ToolBuilder::cylinder("test", 0.1, 0.01)
            .points(0, 0)
            .build()
            .unwrap();
        tool.shapes = vec![ToolShape {
            x_tool_shape,
            shape,
        }];
        tool
    }

    #[test]
    fn cylinder_projection_from_inside_and_outside() {
        // Axis along tool z: parry's cylinder axis is its local y, rotate it onto z.
        let x = Pose3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2);
        let tool = tool_with(SharedShape::cylinder(0.05, 0.01), x);
        let s = ToolSurface::from_tool(&tool, &SurfaceConfig::default()).unwrap();
        let (d2, c) = s.closest(&Point3::new(0.02, 0.0, 0.01));
        assert!((d2.sqrt() - 0.01).abs() < 1e-12);
        assert!((c - Point3::new(0.01, 0.0, 0.01)).norm() < 1e-12);
        // Inside: pulled out to the nearest skin.
        let (d2, c) = s.closest(&Point3::new(0.0, 0.008, 0.0));
        assert!((d2.sqrt() - 0.002).abs() < 1e-12);
        assert!((c.y - 0.01).abs() < 1e-12);
        // Support along -z: the bottom cap.
        assert!((s.min_along(&Vector3::z()) + 0.05).abs() < 1e-12);
    }

    #[test]
    fn hinted_queries_find_the_closest_point_of_unhinted_ones() {
        // A mesh part beside a primitive, as the catalogue's tools have (body + nib).
        let b = parry3d_f64::shape::Cuboid::new(Vector3::new(0.004, 0.005, 0.006));
        let (v, i) = b.to_trimesh();
        let mut tool = tool_with(
            SharedShape::trimesh(v, i).unwrap(),
            Pose3::translation(0.0, 0.0, -0.01),
        );
        tool.shapes.push(ToolShape {
            x_tool_shape: Pose3::translation(0.0, 0.0, 0.03),
            shape: SharedShape::ball(0.008),
        });
        let s = ToolSurface::from_tool(&tool, &SurfaceConfig::default()).unwrap();
        assert!(s.uses_hints());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut hint = u32::MAX;
        for _ in 0..2000 {
            // Points drifting a little, then jumping: fresh, good and stale hints alike.
            let p = Point3::new(
                rng.random_range(-0.02..0.02),
                rng.random_range(-0.02..0.02),
                rng.random_range(-0.03..0.05),
            );
            let (d2, c) = s.closest(&p);
            let (d2h, ch) = s.closest_hinted(&p, &mut hint);
            assert!((d2 - d2h).abs() <= 1e-15, "{p:?}: {d2} vs {d2h}");
            assert!(
                (c - ch).norm() <= 1e-12 || (d2 - d2h).abs() <= 1e-18,
                "{p:?}"
            );
            let near = p + Vector3::new(1e-4, -1e-4, 5e-5);
            let (d2, _) = s.closest(&near);
            let (d2h, _) = s.closest_hinted(&near, &mut hint);
            assert!((d2 - d2h).abs() <= 1e-15);
        }
        // A hint that points nowhere is ignored.
        let mut bad = (7 << HINT_POINT_BITS) | 5;
        let p = Point3::new(0.01, 0.0, 0.0);
        assert_eq!(s.closest_hinted(&p, &mut bad).0, s.closest(&p).0);
    }

    #[test]
    fn mesh_is_sampled_into_a_kd_tree() {
        let b = parry3d_f64::shape::Cuboid::new(Vector3::new(0.01, 0.02, 0.03));
        let (v, i) = b.to_trimesh();
        let mesh = SharedShape::trimesh(v, i).unwrap();
        let tool = tool_with(mesh, Pose3::identity());
        let s = ToolSurface::from_tool(&tool, &SurfaceConfig::default()).unwrap();
        let (d2, c) = s.closest(&Point3::new(0.015, 0.0, 0.0));
        // Nearest sample lies on the +x face within about a sample spacing.
        assert!((c.x - 0.01).abs() < 1e-9);
        assert!(d2.sqrt() < 0.005 + 0.001);
        assert!((s.min_along(&Vector3::y()) + 0.02).abs() < 1e-12);
    }

    #[test]
    fn unsupported_and_empty_are_errors() {
        let hs = SharedShape::halfspace(Vector3::z_axis());
        let tool = tool_with(hs, Pose3::identity());
        assert!(matches!(
            ToolSurface::from_tool(&tool, &SurfaceConfig::default()),
            Err(Error::UnsupportedShape { .. })
        ));
        let mut tool = tool_with(SharedShape::ball(0.01), Pose3::identity());
        tool.shapes.clear();
        assert!(matches!(
            ToolSurface::from_tool(&tool, &SurfaceConfig::default()),
            Err(Error::Empty { .. })
        ));
        assert!(matches!(
            PointCloudSurface::new(&[]),
            Err(Error::Empty { .. })
        ));
    }
}
