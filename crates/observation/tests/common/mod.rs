//! Shared fixtures: tools built in code and rendered imprints.
#![allow(dead_code)]

use membrane_core::DeformationMap;
use membrane_core::Side;
use membrane_core::math::Pose3;
use membrane_observation::ObservationModel;
use membrane_observation::synthetic::render_deformation;
use membrane_scene::{GripperModel, ToolBuilder, ToolModel};

/// A 120 mm pivoting rod of radius `radius_m`.
pub fn cylinder(radius_m: f64) -> ToolModel {
    ToolBuilder::cylinder("cylinder", 0.12, radius_m)
        .mass_kg(0.05)
        .build()
        .unwrap()
}

/// A 120 mm bar, 16 mm across the grasp axis and `2 half_y_m` along grasp y.
pub fn boxed(half_y_m: f64) -> ToolModel {
    ToolBuilder::cuboid("box", [0.016, 2.0 * half_y_m, 0.12])
        .mass_kg(0.05)
        .build()
        .unwrap()
}

/// A 140 mm marker of radius 7.5 mm, its tip 20 mm beyond the body at +z (z = 70 mm).
pub fn marker() -> ToolModel {
    ToolBuilder::marker("marker", 0.14, 0.0075, 0.02)
        .mass_kg(0.05)
        .build()
        .unwrap()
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
