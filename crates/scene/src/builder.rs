//! Tools built in code, for tests, benches and experiments.
//!
//! A [`ToolBuilder`] makes the same [`ToolModel`] the URDF loader makes: its primitives are the
//! URDF's (`box`, `cylinder`, `capsule`, `sphere`, cylinders and capsules along their own z),
//! turned into shapes by the same code, and its surface points come from the same sampler
//! ([`ToolModel::sample_surface_points`]). Place the shapes following the tool-frame convention
//! of [`crate::tool`] (origin on the axis at mid-length, z towards the working end).
//!
//! ```
//! use membrane_scene::{ToolBuilder, ToolKind};
//!
//! let marker = ToolBuilder::marker("marker", 0.13, 0.007, 0.01).mass_kg(0.015).build()?;
//! assert_eq!(marker.kind, ToolKind::Marker);
//! assert!((marker.length_m - 0.13).abs() < 1e-12);
//! assert!((marker.radius_m - 0.007).abs() < 1e-12);
//! // The tip is the working end of the axis, and the surface points cover it.
//! let tip = marker.marker.unwrap().tip_tool;
//! assert!((tip.z - 0.065).abs() < 1e-12);
//! assert!(marker.points_tool.iter().any(|p| p.z > 0.064));
//! # Ok::<(), membrane_scene::Error>(())
//! ```

use membrane_core::math::{Point3, Pose3, Vector3};
use parry3d_f64::query::Ray;

use crate::tool::{DEFAULT_POINTS, primitive_shape};
use crate::{Error, MarkerTip, Result, Split, ToolKind, ToolModel, ToolShape};

/// Radius of the tip of [`ToolBuilder::marker`], metres.
pub const MARKER_TIP_RADIUS_M: f64 = 0.0015;

/// A URDF collision primitive, in its own frame (cylinders and capsules along its z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// A box with these side lengths, centred on the frame.
    Box {
        /// Side lengths along x, y, z, metres.
        size_m: [f64; 3],
    },
    /// A cylinder along z, centred on the frame.
    Cylinder {
        /// Radius, metres.
        radius_m: f64,
        /// Length along z, metres.
        length_m: f64,
    },
    /// A capsule along z, centred on the frame: a cylinder of `length_m` with hemispheres of
    /// `radius_m` on both ends (overall `length_m + 2 radius_m`, as in URDF).
    Capsule {
        /// Radius, metres.
        radius_m: f64,
        /// Length of the cylindrical part, metres.
        length_m: f64,
    },
    /// A sphere centred on the frame.
    Sphere {
        /// Radius, metres.
        radius_m: f64,
    },
}

/// Builds a [`ToolModel`] from primitives; see the module documentation.
#[derive(Debug, Clone)]
pub struct ToolBuilder {
    name: String,
    kind: ToolKind,
    split: Split,
    shapes: Vec<(Pose3, Primitive)>,
    mass_kg: f64,
    com_tool: Point3,
    friction_membrane: f64,
    friction_environment: f64,
    length_m: Option<f64>,
    radius_m: Option<f64>,
    ink_width_m: f64,
    n_points: usize,
    seed: u64,
}

impl ToolBuilder {
    /// A pivoting tool with no shapes yet: 20 g, centre of mass at the origin, friction 0.8
    /// against the membrane and 0.5 against the environment, train split,
    /// [`DEFAULT_POINTS`] surface points with seed 0.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            kind: ToolKind::Pivot,
            split: Split::Train,
            shapes: Vec::new(),
            mass_kg: 0.02,
            com_tool: Point3::origin(),
            friction_membrane: 0.8,
            friction_environment: 0.5,
            length_m: None,
            radius_m: None,
            ink_width_m: 0.003,
            n_points: DEFAULT_POINTS,
            seed: 0,
        }
    }

    /// A pivoting tool: one cylinder along the axis, `length_m` long.
    pub fn cylinder(name: &str, length_m: f64, radius_m: f64) -> Self {
        Self::new(name).shape(
            Pose3::identity(),
            Primitive::Cylinder { radius_m, length_m },
        )
    }

    /// A pivoting tool: one capsule along the axis, `length_m` long overall.
    pub fn capsule(name: &str, length_m: f64, radius_m: f64) -> Self {
        Self::new(name).shape(
            Pose3::identity(),
            Primitive::Capsule {
                radius_m,
                length_m: length_m - 2.0 * radius_m,
            },
        )
    }

    /// A pivoting tool: one box centred on the origin.
    pub fn cuboid(name: &str, size_m: [f64; 3]) -> Self {
        Self::new(name).shape(Pose3::identity(), Primitive::Box { size_m })
    }

    /// A marker `length_m` long overall: a cylindrical body of `radius_m` and, reaching
    /// `tip_length_m` beyond it, a capsule tip of [`MARKER_TIP_RADIUS_M`] whose end is the
    /// marker tip (3 mm ink line).
    pub fn marker(name: &str, length_m: f64, radius_m: f64, tip_length_m: f64) -> Self {
        let half = 0.5 * length_m;
        let body_m = length_m - tip_length_m;
        let r = MARKER_TIP_RADIUS_M;
        // The tip capsule runs from inside the body to the working end, its end sphere's far
        // point on z = L/2.
        let tip_from = half - tip_length_m - r;
        let tip_to = half - r;
        Self::new(name)
            .shape(
                Pose3::translation(0.0, 0.0, -half + 0.5 * body_m),
                Primitive::Cylinder {
                    radius_m,
                    length_m: body_m,
                },
            )
            .shape(
                Pose3::translation(0.0, 0.0, 0.5 * (tip_from + tip_to)),
                Primitive::Capsule {
                    radius_m: r,
                    length_m: tip_to - tip_from,
                },
            )
            .marker_tip(0.003)
    }

    /// Adds a primitive placed at `x_tool_shape` in the tool frame.
    pub fn shape(mut self, x_tool_shape: Pose3, primitive: Primitive) -> Self {
        self.shapes.push((x_tool_shape, primitive));
        self
    }

    /// Makes the tool a marker whose tip is the working end of its axis, `(0, 0, max z)` of
    /// the shapes, drawing a line `ink_width_m` wide.
    pub fn marker_tip(mut self, ink_width_m: f64) -> Self {
        self.kind = ToolKind::Marker;
        self.ink_width_m = ink_width_m;
        self
    }

    /// Train or test split.
    pub fn split(mut self, split: Split) -> Self {
        self.split = split;
        self
    }

    /// Mass, kg.
    pub fn mass_kg(mut self, mass_kg: f64) -> Self {
        self.mass_kg = mass_kg;
        self
    }

    /// Centre of mass in the tool frame.
    pub fn com_tool(mut self, com_tool: Point3) -> Self {
        self.com_tool = com_tool;
        self
    }

    /// Coulomb friction against the membrane.
    pub fn friction_membrane(mut self, mu: f64) -> Self {
        self.friction_membrane = mu;
        self
    }

    /// Coulomb friction against environment surfaces (combined with the surface's own, see
    /// [`crate::Surface::friction_with`]).
    pub fn friction_environment(mut self, mu: f64) -> Self {
        self.friction_environment = mu;
        self
    }

    /// Length along the axis; by default the shapes' extent along the tool z.
    pub fn length_m(mut self, length_m: f64) -> Self {
        self.length_m = Some(length_m);
        self
    }

    /// Radius of the grasped section; by default where the shapes cross the tool's +x axis
    /// (the grasp axis through the origin).
    pub fn grasp_radius_m(mut self, radius_m: f64) -> Self {
        self.radius_m = Some(radius_m);
        self
    }

    /// Number of surface points and the seed of their sampler.
    pub fn points(mut self, n: usize, seed: u64) -> Self {
        self.n_points = n;
        self.seed = seed;
        self
    }

    /// The tool; fails on non-positive dimensions or mass, frictions outside `[0, 3]`, no
    /// shape, no shape on the grasp axis (without [`Self::grasp_radius_m`]) or a marker tip
    /// that is not on the surface.
    pub fn build(self) -> Result<ToolModel> {
        let invalid = |field: &str, reason: String| Error::InvalidParameter {
            field: format!("{}: {field}", self.name),
            reason,
        };
        if self.name.is_empty() {
            return Err(invalid("name", "a tool needs a name".into()));
        }
        if self.shapes.is_empty() {
            return Err(invalid("shapes", "a tool needs at least one shape".into()));
        }
        if !(self.mass_kg.is_finite() && self.mass_kg > 0.0) {
            return Err(invalid(
                "mass_kg",
                format!("must be positive, got {}", self.mass_kg),
            ));
        }
        for (field, mu) in [
            ("friction_membrane", self.friction_membrane),
            ("friction_environment", self.friction_environment),
        ] {
            if !(0.0..=3.0).contains(&mu) {
                return Err(invalid(field, format!("must lie in [0, 3], got {mu}")));
            }
        }
        let shapes = self
            .shapes
            .iter()
            .map(|(pose, p)| primitive_shape(*pose, p).map_err(|e| invalid("shapes", e)))
            .collect::<Result<Vec<ToolShape>>>()?;
        let mut tool = ToolModel {
            name: self.name.clone(),
            kind: self.kind,
            split: self.split,
            shapes,
            mass_kg: self.mass_kg,
            com_tool: self.com_tool,
            friction_membrane: self.friction_membrane,
            friction_environment: self.friction_environment,
            length_m: 0.0,
            radius_m: 0.0,
            marker: None,
            points_tool: Vec::new(),
        };
        let (lo, hi) = tool.aabb_tool();
        tool.length_m = self.length_m.unwrap_or(hi.z - lo.z);
        tool.radius_m = match self.radius_m {
            Some(r) => r,
            None => grasp_radius(&tool).ok_or_else(|| {
                invalid(
                    "radius_m",
                    "no shape crosses the grasp axis at the origin; set grasp_radius_m".into(),
                )
            })?,
        };
        for (field, v) in [("length_m", tool.length_m), ("radius_m", tool.radius_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(field, format!("must be positive, got {v}")));
            }
        }
        if self.kind == ToolKind::Marker {
            if !(self.ink_width_m > 0.0 && self.ink_width_m <= 0.05) {
                return Err(invalid(
                    "ink_width_m",
                    format!("must lie in (0, 0.05], got {}", self.ink_width_m),
                ));
            }
            let tip_tool = Point3::new(0.0, 0.0, hi.z);
            if tool.distance_to_surface_m(&tip_tool).0 > 1e-9 {
                return Err(invalid(
                    "marker",
                    format!("the tip {tip_tool} (the axis at the largest z) is not on a shape"),
                ));
            }
            tool.marker = Some(MarkerTip {
                tip_tool,
                ink_width_m: self.ink_width_m,
            });
        }
        tool.points_tool = tool.sample_surface_points(self.n_points, self.seed)?;
        Ok(tool)
    }
}

/// Where a ray along -x from outside the tool first meets it on the grasp axis.
fn grasp_radius(tool: &ToolModel) -> Option<f64> {
    let (lo, hi) = tool.aabb_tool();
    let start = hi.x.max(-lo.x) + 1.0;
    let ray_tool = Ray::new(Point3::new(start, 0.0, 0.0), -Vector3::x());
    tool.shapes
        .iter()
        .filter_map(|s| {
            let ray = ray_tool.inverse_transform_by(&s.x_tool_shape);
            s.shape.cast_local_ray(&ray, f64::MAX, true)
        })
        .min_by(f64::total_cmp)
        .map(|toi| start - toi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_follow_the_tool_frame_convention() {
        for tool in [
            ToolBuilder::cylinder("c", 0.14, 0.007).build().unwrap(),
            ToolBuilder::capsule("p", 0.14, 0.007).build().unwrap(),
            ToolBuilder::cuboid("b", [0.016, 0.03, 0.14])
                .build()
                .unwrap(),
            ToolBuilder::marker("m", 0.14, 0.007, 0.012)
                .build()
                .unwrap(),
        ] {
            let (lo, hi) = tool.aabb_tool();
            assert!((lo.z + 0.07).abs() < 1e-12 && (hi.z - 0.07).abs() < 1e-12);
            assert!((tool.length_m - 0.14).abs() < 1e-12, "{}", tool.name);
            let r = if tool.name == "b" { 0.008 } else { 0.007 };
            assert!((tool.radius_m - r).abs() < 1e-12, "{}", tool.name);
            assert_eq!(tool.points_tool.len(), DEFAULT_POINTS);
            for p in &tool.points_tool {
                assert!(tool.distance_to_surface_m(p).0 < 1e-9, "{}: {p}", tool.name);
            }
            assert_eq!(tool.marker.is_some(), tool.name == "m");
        }
    }

    #[test]
    fn bad_tools_are_errors_naming_the_field() {
        let cases = [
            (ToolBuilder::new("t"), "shapes"),
            (ToolBuilder::cylinder("t", 0.1, -0.01), "shapes"),
            (
                ToolBuilder::cylinder("t", 0.1, 0.01).mass_kg(0.0),
                "mass_kg",
            ),
            (
                ToolBuilder::cylinder("t", 0.1, 0.01).friction_membrane(f64::NAN),
                "friction_membrane",
            ),
            (
                ToolBuilder::new("t").shape(
                    Pose3::translation(0.0, 0.05, 0.0),
                    Primitive::Sphere { radius_m: 0.01 },
                ),
                "radius_m",
            ),
            (
                ToolBuilder::new("t")
                    .shape(
                        Pose3::translation(0.02, 0.0, 0.0),
                        Primitive::Box {
                            size_m: [0.01, 0.01, 0.1],
                        },
                    )
                    .grasp_radius_m(0.01)
                    .marker_tip(0.003),
                "marker",
            ),
        ];
        for (builder, field) in cases {
            let e = builder.build().unwrap_err().to_string();
            assert!(e.contains(&format!("t: {field}")), "{field}: {e}");
        }
    }
}
