//! Tool models: collision shapes, physical parameters and surface point clouds.
//!
//! Tool frame convention: origin on the tool's main axis at the middle of its length, z along
//! the main axis pointing to the working end (a marker's tip, a pivoting tool's contact end).
//! The in-hand pose `q = (y, z, theta)` is the pose of this frame in the grasp frame's y-z plane.

use std::path::Path;

use membrane_core::math::{Point3, Pose3, UnitQuat, Vector3};
use parry3d_f64::shape::{SharedShape, TriMeshFlags};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::builder::Primitive;
use crate::mesh::{Mesh, SurfaceSampler};
use crate::urdf::{Source, pose_from_urdf, read_text, resolve_uri};
use crate::{Error, Result};

/// What a tool is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ToolKind {
    /// A marker for the drawing task.
    Marker,
    /// A tool for the pivoting task.
    Pivot,
}

/// Which split of the tool set a tool belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Used to collect training data.
    Train,
    /// Held out for evaluation.
    Test,
}

/// One collision shape of a tool, placed in the tool frame.
#[derive(Clone)]
pub struct ToolShape {
    /// Pose of the shape in the tool frame (parry's shape-local frame; parry cylinders and
    /// capsules have their axis along their local y).
    pub x_tool_shape: Pose3,
    /// The shape.
    pub shape: SharedShape,
}

impl std::fmt::Debug for ToolShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ToolShape")
            .field("x_tool_shape", &self.x_tool_shape)
            .field("shape_type", &self.shape.shape_type())
            .finish()
    }
}

/// The tip of a marker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarkerTip {
    /// The tip point in the tool frame.
    pub tip_tool: Point3,
    /// Width of the ink line it draws, metres.
    pub ink_width_m: f64,
}

/// A rigid tool with known geometry.
#[derive(Debug, Clone)]
pub struct ToolModel {
    /// Unique name (the URDF robot name).
    pub name: String,
    /// Marker or pivoting tool.
    pub kind: ToolKind,
    /// Train or test split.
    pub split: Split,
    /// Collision shapes in the tool frame.
    pub shapes: Vec<ToolShape>,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass in the tool frame.
    pub com_tool: Point3,
    /// Coulomb friction coefficient against the latex membrane.
    pub friction_membrane: f64,
    /// Coulomb friction coefficient against environment surfaces.
    pub friction_environment: f64,
    /// Length along the tool axis, metres.
    pub length_m: f64,
    /// Radius of the grasped section (half its width across the grasp axis), metres.
    pub radius_m: f64,
    /// The marker tip, for markers.
    pub marker: Option<MarkerTip>,
    /// Points sampled from the surface, in the tool frame (seeded, see the loader).
    pub points_tool: Vec<Point3>,
}

/// Default number of surface points sampled per tool by [`ToolModel::from_urdf`] callers that
/// have no preference (the catalogue's default).
pub const DEFAULT_POINTS: usize = 1024;

/// A point counts as inside another shape of the tool (and is rejected from the surface cloud)
/// when it lies deeper than this below that shape's surface, metres.
const INSIDE_TOL_M: f64 = 1e-7;

impl ToolModel {
    /// Loads a tool URDF (one link with collision geometry and `<inertial>`, plus the
    /// `<membrane:tool>` and, for markers, `<membrane:marker>` elements) and samples
    /// `n_points` surface points with `seed`. Mesh `package://` paths resolve against
    /// [`crate::assets_dir`].
    pub fn from_urdf(path: impl AsRef<Path>, n_points: usize, seed: u64) -> Result<Self> {
        Self::from_urdf_with_assets(path, &crate::assets_dir(), n_points, seed)
    }

    /// As [`Self::from_urdf`], resolving `package://` paths against `assets`.
    pub fn from_urdf_with_assets(
        path: impl AsRef<Path>,
        assets: &Path,
        n_points: usize,
        seed: u64,
    ) -> Result<Self> {
        let path = path.as_ref();
        let text = read_text(path)?;
        let src = Source::parse(path, &text)?;
        let el = src.ext_one("tool")?;
        let kind = match el.choice("kind", &["marker", "pivot"])? {
            "marker" => ToolKind::Marker,
            _ => ToolKind::Pivot,
        };
        let split = match el.choice("split", &["train", "test"])? {
            "train" => Split::Train,
            _ => Split::Test,
        };
        let link = match el.node.attribute("link") {
            Some(name) => src.link(name)?,
            None => match src.robot.links.as_slice() {
                [only] => only,
                _ => {
                    return Err(el.error(
                        "the robot has several links: name the tool's with attribute \"link\"",
                    ));
                }
            },
        };
        let friction_membrane = el.f64_in("friction_membrane", 0.0, 3.0, true)?;
        let friction_environment = el.f64_in("friction_environment", 0.0, 3.0, true)?;
        let length_m = el.f64_in("length", 0.0, 2.0, true)?;
        let radius_m = el.f64_in("grasp_radius", 0.0, 1.0, true)?;
        let marker = match (kind, src.ext_opt("marker")?) {
            (ToolKind::Marker, Some(m)) => Some(MarkerTip {
                tip_tool: m.vec3("tip")?.into(),
                ink_width_m: m.f64_in("ink_width", 0.0, 0.05, true)?,
            }),
            (ToolKind::Marker, None) => {
                return Err(el.error("a marker needs a <membrane:marker tip=... ink_width=...>"));
            }
            (ToolKind::Pivot, Some(m)) => {
                return Err(m.error("only tools of kind \"marker\" have a marker tip"));
            }
            (ToolKind::Pivot, None) => None,
        };
        let mass_kg = link.inertial.mass.value;
        if !(mass_kg.is_finite() && mass_kg > 0.0) {
            return Err(src.error_at(
                "link",
                Some(&link.name),
                "missing or non-positive <inertial><mass value=...>",
            ));
        }
        let com_tool = Point3::from(Vector3::from(link.inertial.origin.xyz.0));
        if link.collision.is_empty() {
            return Err(src.error_at("link", Some(&link.name), "the tool has no <collision>"));
        }
        let mut shapes = Vec::with_capacity(link.collision.len());
        for c in &link.collision {
            shapes.push(shape_from_urdf(&src, assets, &c.origin, &c.geometry)?);
        }
        let mut tool = Self {
            name: src.robot.name.clone(),
            kind,
            split,
            shapes,
            mass_kg,
            com_tool,
            friction_membrane,
            friction_environment,
            length_m,
            radius_m,
            marker,
            points_tool: Vec::new(),
        };
        if tool.name.is_empty() {
            return Err(src.error_at("robot", None, "the robot (tool) needs a name"));
        }
        tool.points_tool = tool
            .sample_surface_points(n_points, seed)
            .map_err(|e| Error::Load {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
        Ok(tool)
    }

    /// Total area of the shapes' surfaces, m^2 (overlaps counted twice).
    pub fn shapes_area_m2(&self) -> Result<f64> {
        self.shapes
            .iter()
            .map(|s| Sampler::new(&s.shape).map(|s| s.area()))
            .sum()
    }

    /// Samples `n` points uniformly by area from the surface of the union of the tool's shapes
    /// (points inside another shape are rejected), in the tool frame. Same seed, same points.
    pub fn sample_surface_points(&self, n: usize, seed: u64) -> Result<Vec<Point3>> {
        let samplers: Vec<Sampler<'_>> = self
            .shapes
            .iter()
            .map(|s| Sampler::new(&s.shape))
            .collect::<Result<_>>()?;
        let cdf: Vec<f64> = samplers
            .iter()
            .scan(0.0, |acc, s| {
                *acc += s.area();
                Some(*acc)
            })
            .collect();
        let total = cdf.last().copied().unwrap_or(0.0);
        if total.is_nan() || total <= 0.0 {
            return Err(Error::InvalidParameter {
                field: format!("{}: shapes", self.name),
                reason: "the shapes have no surface area".into(),
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut points = Vec::with_capacity(n);
        let max_tries = 100 * n + 1000;
        let mut tries = 0;
        while points.len() < n {
            tries += 1;
            if tries > max_tries {
                return Err(Error::InvalidParameter {
                    field: format!("{}: shapes", self.name),
                    reason: "almost all sampled surface points lie inside other shapes".into(),
                });
            }
            let u = rng.random::<f64>() * total;
            let i = cdf.partition_point(|&c| c <= u).min(samplers.len() - 1);
            let local = samplers[i].sample(&mut rng);
            let p = self.shapes[i].x_tool_shape * local;
            let buried = self.shapes.iter().enumerate().any(|(j, s)| {
                if j == i {
                    return false;
                }
                let q = s.x_tool_shape.inverse_transform_point(&p);
                s.shape.contains_local_point(&q)
                    && (s.shape.project_local_point(&q, false).point - q).norm() > INSIDE_TOL_M
            });
            if !buried {
                points.push(p);
            }
        }
        Ok(points)
    }

    /// Distance from a point in the tool frame to the surface of the nearest shape, metres, and
    /// whether it is inside one of the shapes.
    pub fn distance_to_surface_m(&self, p_tool: &Point3) -> (f64, bool) {
        let mut best = f64::INFINITY;
        let mut inside = false;
        for s in &self.shapes {
            let q = s.x_tool_shape.inverse_transform_point(p_tool);
            let proj = s.shape.project_local_point(&q, false);
            best = best.min((proj.point - q).norm());
            // `contains_local_point` uses a mesh's pseudo-normals; the projection's flag does not.
            inside |= s.shape.contains_local_point(&q);
        }
        (best, inside)
    }

    /// Axis-aligned bounding box of the shapes in the tool frame, `(min, max)`.
    pub fn aabb_tool(&self) -> (Point3, Point3) {
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        for s in &self.shapes {
            let b = s.shape.compute_aabb(&s.x_tool_shape);
            lo = lo.inf(&b.mins);
            hi = hi.sup(&b.maxs);
        }
        (lo, hi)
    }
}

/// Builds a parry shape from a URDF collision geometry, placed in the link frame.
fn shape_from_urdf(
    src: &Source<'_>,
    assets: &Path,
    origin: &urdf_rs::Pose,
    geometry: &urdf_rs::Geometry,
) -> Result<ToolShape> {
    let x_link_geom = pose_from_urdf(origin);
    let (tag, primitive) = match geometry {
        urdf_rs::Geometry::Box { size } => ("box", Primitive::Box { size_m: size.0 }),
        urdf_rs::Geometry::Cylinder { radius, length } => (
            "cylinder",
            Primitive::Cylinder {
                radius_m: *radius,
                length_m: *length,
            },
        ),
        urdf_rs::Geometry::Capsule { radius, length } => (
            "capsule",
            Primitive::Capsule {
                radius_m: *radius,
                length_m: *length,
            },
        ),
        urdf_rs::Geometry::Sphere { radius } => ("sphere", Primitive::Sphere { radius_m: *radius }),
        urdf_rs::Geometry::Mesh { filename, scale } => {
            let file = resolve_uri(filename, src.path, assets);
            let scale = scale
                .as_ref()
                .map_or(Vector3::repeat(1.0), |s| Vector3::from(s.0));
            if !scale.iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(src.error_at(
                    "mesh",
                    None,
                    format!("dimensions must be positive, got {:?}", scale.as_slice()),
                ));
            }
            let mesh = Mesh::read(&file)
                .map_err(|e| src.error_at("mesh", Some(filename), e.to_string()))?
                .scaled(scale);
            mesh.check_closed_outward().map_err(|reason| {
                src.error_at(
                    "mesh",
                    Some(filename),
                    format!(
                        "the mesh must be closed with outward-facing triangles (counter-clockwise \
                         seen from outside): {reason}"
                    ),
                )
            })?;
            let flags = TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES;
            let shape = SharedShape::trimesh_with_flags(mesh.vertices, mesh.triangles, flags)
                .map_err(|e| src.error_at("mesh", Some(filename), format!("bad mesh: {e:?}")))?;
            return Ok(ToolShape {
                x_tool_shape: x_link_geom,
                shape,
            });
        }
    };
    primitive_shape(x_link_geom, &primitive).map_err(|e| src.error_at(tag, None, e))
}

/// Builds a parry shape from a URDF primitive placed at `x_tool_geom` (the primitive's own
/// frame, cylinders and capsules along its z); the error says which dimension is bad.
pub(crate) fn primitive_shape(
    x_tool_geom: Pose3,
    primitive: &Primitive,
) -> std::result::Result<ToolShape, String> {
    // URDF cylinders and capsules run along their z; parry's along their y.
    let y_to_z = UnitQuat::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let positive = |vals: &[f64]| {
        if vals.iter().all(|v| v.is_finite() && *v > 0.0) {
            Ok(())
        } else {
            Err(format!("dimensions must be positive, got {vals:?}"))
        }
    };
    let (x_tool_shape, shape) = match *primitive {
        Primitive::Box { size_m } => {
            positive(&size_m)?;
            let [x, y, z] = size_m;
            (x_tool_geom, SharedShape::cuboid(x / 2.0, y / 2.0, z / 2.0))
        }
        Primitive::Cylinder { radius_m, length_m } => {
            positive(&[radius_m, length_m])?;
            (
                x_tool_geom * Pose3::from_parts(Point3::origin().into(), y_to_z),
                SharedShape::cylinder(length_m / 2.0, radius_m),
            )
        }
        Primitive::Capsule { radius_m, length_m } => {
            positive(&[radius_m, length_m])?;
            (
                x_tool_geom * Pose3::from_parts(Point3::origin().into(), y_to_z),
                SharedShape::capsule_y(length_m / 2.0, radius_m),
            )
        }
        Primitive::Sphere { radius_m } => {
            positive(&[radius_m])?;
            (x_tool_geom, SharedShape::ball(radius_m))
        }
    };
    Ok(ToolShape {
        x_tool_shape,
        shape,
    })
}

/// Uniform-by-area sampling on the surface of one primitive, in its local frame.
enum Sampler<'a> {
    Ball(f64),
    Cuboid(Vector3),
    Cylinder { half_height: f64, radius: f64 },
    Capsule { a: Point3, b: Point3, radius: f64 },
    Mesh(SurfaceSampler<'a, f64>),
}

impl<'a> Sampler<'a> {
    fn new(shape: &'a SharedShape) -> Result<Self> {
        if let Some(b) = shape.as_ball() {
            Ok(Self::Ball(b.radius))
        } else if let Some(c) = shape.as_cuboid() {
            Ok(Self::Cuboid(c.half_extents))
        } else if let Some(c) = shape.as_cylinder() {
            Ok(Self::Cylinder {
                half_height: c.half_height,
                radius: c.radius,
            })
        } else if let Some(c) = shape.as_capsule() {
            Ok(Self::Capsule {
                a: c.segment.a,
                b: c.segment.b,
                radius: c.radius,
            })
        } else if let Some(mesh) = shape.as_trimesh() {
            Ok(Self::Mesh(SurfaceSampler::new(
                mesh.vertices(),
                mesh.indices(),
            )?))
        } else {
            Err(Error::InvalidParameter {
                field: "shape".into(),
                reason: format!(
                    "cannot sample a {:?}; supported: ball, cuboid, cylinder, capsule, trimesh",
                    shape.shape_type()
                ),
            })
        }
    }

    fn area(&self) -> f64 {
        use std::f64::consts::PI;
        match self {
            Self::Ball(r) => 4.0 * PI * r * r,
            Self::Cuboid(h) => 8.0 * (h.x * h.y + h.y * h.z + h.z * h.x),
            Self::Cylinder {
                half_height,
                radius,
            } => 2.0 * PI * radius * (radius + 2.0 * half_height),
            Self::Capsule { a, b, radius } => {
                4.0 * PI * radius * radius + 2.0 * PI * radius * (b - a).norm()
            }
            Self::Mesh(sampler) => sampler.area(),
        }
    }

    fn sample(&self, rng: &mut ChaCha8Rng) -> Point3 {
        use std::f64::consts::TAU;
        match self {
            Self::Ball(r) => Point3::from(unit_vector(rng) * *r),
            Self::Cuboid(h) => {
                // Faces by area: pairs normal to x, y, z.
                let areas = [h.y * h.z, h.x * h.z, h.x * h.y];
                let axis = pick(rng, &areas);
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let mut p = Vector3::new(
                    h.x * (2.0 * rng.random::<f64>() - 1.0),
                    h.y * (2.0 * rng.random::<f64>() - 1.0),
                    h.z * (2.0 * rng.random::<f64>() - 1.0),
                );
                p[axis] = sign * h[axis];
                Point3::from(p)
            }
            Self::Cylinder {
                half_height,
                radius,
            } => {
                let side = 2.0 * half_height * radius;
                let caps = radius * radius;
                let phi = TAU * rng.random::<f64>();
                if rng.random::<f64>() * (side + caps) < side {
                    let y = half_height * (2.0 * rng.random::<f64>() - 1.0);
                    Point3::new(radius * phi.cos(), y, radius * phi.sin())
                } else {
                    let rho = radius * rng.random::<f64>().sqrt();
                    let y = if rng.random::<bool>() {
                        *half_height
                    } else {
                        -half_height
                    };
                    Point3::new(rho * phi.cos(), y, rho * phi.sin())
                }
            }
            Self::Capsule { a, b, radius } => {
                let axis = b - a;
                let len = axis.norm();
                let side = TAU * radius * len;
                let ends = 2.0 * TAU * radius * radius;
                let d = unit_vector(rng);
                if rng.random::<f64>() * (side + ends) < side && len > 0.0 {
                    let dir = axis / len;
                    let radial = (d - dir * d.dot(&dir)).try_normalize(1e-9);
                    let radial = radial.unwrap_or_else(|| dir.cross(&Vector3::x()).normalize());
                    a + axis * rng.random::<f64>() + radial * *radius
                } else {
                    // A full sphere split at the plane normal to the axis: each half on its end.
                    let toward_b = d.dot(&axis) > 0.0;
                    let c = if toward_b { b } else { a };
                    c + d * *radius
                }
            }
            Self::Mesh(sampler) => sampler.sample_one(rng),
        }
    }
}

fn unit_vector(rng: &mut ChaCha8Rng) -> Vector3 {
    loop {
        let v = Vector3::new(
            2.0 * rng.random::<f64>() - 1.0,
            2.0 * rng.random::<f64>() - 1.0,
            2.0 * rng.random::<f64>() - 1.0,
        );
        let n = v.norm();
        if n > 1e-6 && n <= 1.0 {
            return v / n;
        }
    }
}

fn pick(rng: &mut ChaCha8Rng, weights: &[f64; 3]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = rng.random::<f64>() * total;
    for (i, w) in weights.iter().enumerate() {
        if u < *w {
            return i;
        }
        u -= w;
    }
    2
}
