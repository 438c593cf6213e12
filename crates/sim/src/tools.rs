//! Tool models built in code: cylinders and markers for tests, benches and experiments.
//!
//! The catalogue of `membrane-scene` loads the project's tools from URDF; these builders make the
//! same [`ToolModel`]s directly, with the tool-frame convention of `membrane_scene::tool`
//! (origin mid-length on the axis, z towards the working end).

use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_scene::{MarkerTip, Split, ToolKind, ToolModel, ToolShape};
use parry3d_f64::shape::SharedShape;

/// Rotation taking parry's cylinder axis (local y) onto the tool's z axis.
fn y_to_z() -> Pose3 {
    Pose3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2)
}

/// Rings of surface points on a cylinder of the given length and radius (tool frame).
fn cylinder_points(length_m: f64, radius_m: f64) -> Vec<Point3> {
    let mut pts = Vec::new();
    let rings = 24;
    let around = 16;
    for i in 0..=rings {
        let z = -0.5 * length_m + length_m * i as f64 / rings as f64;
        for j in 0..around {
            let a = std::f64::consts::TAU * j as f64 / around as f64;
            pts.push(Point3::new(radius_m * a.cos(), radius_m * a.sin(), z));
        }
    }
    pts
}

/// A plain cylinder tool (a pivoting tool): `length_m` long, `radius_m` radius, `mass_kg`.
pub fn cylinder_tool(name: &str, length_m: f64, radius_m: f64, mass_kg: f64) -> ToolModel {
    ToolModel {
        name: name.to_owned(),
        kind: ToolKind::Pivot,
        split: Split::Train,
        shapes: vec![ToolShape {
            x_tool_shape: y_to_z(),
            shape: SharedShape::cylinder(0.5 * length_m, radius_m),
        }],
        mass_kg,
        com_tool: Point3::origin(),
        friction_membrane: 0.8,
        friction_environment: 0.6,
        length_m,
        radius_m,
        marker: None,
        points_tool: cylinder_points(length_m, radius_m),
    }
}

/// A marker: a cylinder body with a conical-ish tip modelled as a capsule end at +z.
///
/// The body is `length_m` long (tip included) with radius `radius_m`; the tip is a capsule of
/// radius `tip_radius_m` reaching `tip_length_m` beyond the body.
pub fn marker(name: &str, length_m: f64, radius_m: f64, tip_length_m: f64) -> ToolModel {
    let body_len = length_m - tip_length_m;
    let body_centre = -0.5 * tip_length_m;
    let tip_radius = 0.0015;
    let tip_z = 0.5 * length_m;
    let mut tool = cylinder_tool(name, body_len, radius_m, 0.015);
    tool.kind = ToolKind::Marker;
    tool.length_m = length_m;
    tool.shapes[0].x_tool_shape = Pose3::translation(0.0, 0.0, body_centre) * y_to_z();
    tool.shapes.push(ToolShape {
        x_tool_shape: Pose3::identity(),
        shape: SharedShape::capsule(
            Point3::new(0.0, 0.0, body_centre + 0.5 * body_len - tip_radius),
            Point3::new(0.0, 0.0, tip_z - tip_radius),
            tip_radius,
        ),
    });
    tool.marker = Some(MarkerTip {
        tip_tool: Point3::new(0.0, 0.0, tip_z),
        ink_width_m: 0.003,
    });
    tool.friction_environment = 0.3;
    tool
}

/// A capsule tool (a probe with hemispherical ends): `length_m` long overall, `radius_m`.
pub fn capsule_tool(name: &str, length_m: f64, radius_m: f64, mass_kg: f64) -> ToolModel {
    let mut tool = cylinder_tool(name, length_m, radius_m, mass_kg);
    let half = 0.5 * length_m - radius_m;
    tool.shapes = vec![ToolShape {
        x_tool_shape: Pose3::identity(),
        shape: SharedShape::capsule(
            Point3::new(0.0, 0.0, -half),
            Point3::new(0.0, 0.0, half),
            radius_m,
        ),
    }];
    tool
}
