//! Shared fixtures: tools built in code and rendered imprints.
#![allow(dead_code)]

use membrane_core::DeformationMap;
use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, Vector3};
use membrane_observation::ObservationModel;
use membrane_observation::synthetic::render_deformation;
use membrane_scene::{GripperModel, Split, ToolKind, ToolModel, ToolShape};
use parry3d_f64::shape::SharedShape;

/// parry's cylinders, capsules and cones run along their local y; this turns y onto tool z.
pub fn y_to_z() -> Pose3 {
    Pose3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2)
}

pub fn tool(name: &str, shapes: Vec<ToolShape>, radius_m: f64) -> ToolModel {
    ToolModel {
        name: name.to_owned(),
        kind: ToolKind::Pivot,
        split: Split::Train,
        shapes,
        mass_kg: 0.05,
        com_tool: Point3::origin(),
        friction_membrane: 0.8,
        friction_environment: 0.4,
        length_m: 0.12,
        radius_m,
        marker: None,
        points_tool: Vec::new(),
    }
}

pub fn cylinder(radius_m: f64) -> ToolModel {
    tool(
        "cylinder",
        vec![ToolShape {
            x_tool_shape: y_to_z(),
            shape: SharedShape::cylinder(0.06, radius_m),
        }],
        radius_m,
    )
}

pub fn boxed(half_y_m: f64) -> ToolModel {
    tool(
        "box",
        vec![ToolShape {
            x_tool_shape: Pose3::identity(),
            shape: SharedShape::cuboid(0.008, half_y_m, 0.06),
        }],
        0.008,
    )
}

/// A cylinder body with a cone tip, the working end at +z.
pub fn marker() -> ToolModel {
    tool(
        "marker",
        vec![
            ToolShape {
                x_tool_shape: y_to_z(),
                shape: SharedShape::cylinder(0.05, 0.0075),
            },
            ToolShape {
                x_tool_shape: Pose3::translation(0.0, 0.0, 0.06) * y_to_z(),
                shape: SharedShape::cone(0.01, 0.0075),
            },
        ],
        0.0075,
    )
}

pub fn render(
    model: &ObservationModel,
    tool: &ToolModel,
    x_grasp_tool: &Pose3,
    width_m: f64,
) -> [DeformationMap; 2] {
    let g: &GripperModel = model.gripper();
    Side::BOTH.map(|s| {
        render_deformation(
            &model.extractor().rest()[s.index()],
            tool,
            x_grasp_tool,
            &g.x_grasp_camera(s, width_m),
        )
    })
}
