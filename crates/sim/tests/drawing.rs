//! Every marker can be dragged on the whiteboard: the catalogue's (URDF, mesh parts) and any
//! tool URDF written to the format, including tips that are nothing but a triangle mesh.

use membrane_core::math::{Matrix3, Point3, Pose3, UnitQuat, Vector3};
use membrane_core::{GripperAction, InHandPose};
use membrane_scene::{Catalogue, GripperModel, ToolKind, ToolModel};
use membrane_sim::geometry::support_point;
use membrane_sim::mechanics::SOLVER_TOLERANCE_N;
use membrane_sim::world::ink_width_m;
use membrane_sim::{InkedSurface, SimConfig, World};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The drawing start protocol of `drawing_naive` (each membrane squeezed 4 mm, marker
/// perpendicular to the board, tip 3 mm above it, pressed to 1.5 N), then `actions` drags of
/// 10 mm along the board and `dz_m` into it. Returns the world and how far the tip moved along
/// the board.
fn drag(tool: &ToolModel, actions: usize, dz_m: f64) -> (World, f64) {
    let gripper = GripperModel::load_default().unwrap();
    let mut world = World::new(SimConfig::soft_bubble().unwrap(), gripper.clone(), 11).unwrap();
    let board = InkedSurface::load("whiteboard").unwrap();
    let x_ws = *board.x_world_surface();
    world.set_surface(Some(board));
    let tip = tool.marker.expect("a marker").tip_tool;
    let n_w = x_ws.rotation * Vector3::z();
    let y = x_ws.rotation * Vector3::x();
    let z = -n_w;
    let rot = UnitQuat::from_matrix(&Matrix3::from_columns(&[y.cross(&z), y, z]));
    let radius = support_point(tool, &Pose3::identity(), &Vector3::x()).x;
    let gap = 2.0 * radius - 2.0 * 0.004;
    let width =
        ((gap - gripper.apex_gap_at_zero_width_m) / gripper.apex_gap_per_width).clamp(0.010, 0.040);
    let above = x_ws * Point3::new(-0.2, 0.0, 0.0) + n_w * 0.05;
    let x_world_grasp = Pose3::from_parts((above.coords - rot * tip.coords).into(), rot);
    world
        .grasp(tool.clone(), x_world_grasp, width, InHandPose::default())
        .unwrap_or_else(|e| panic!("{}: {e}", tool.name));
    world
        .press_onto_surface(1.5, 0.003, 0.001, 12)
        .unwrap_or_else(|e| panic!("{}: {e}", tool.name));
    let tip_x = |w: &World| {
        let x = w.ground_truth().x_world_tool.expect("held");
        x_ws.inverse_transform_point(&(x * tip)).x
    };
    let start = tip_x(&world);
    for i in 0..actions {
        let r = world
            .execute(GripperAction::new(width, 0.010, dz_m, 0.0))
            .unwrap();
        assert!(
            !r.failed && !r.dropped,
            "{}: drag {i} failed ({r:?})",
            tool.name
        );
        assert!(r.worst_residual_n < SOLVER_TOLERANCE_N, "{}", tool.name);
    }
    let moved = tip_x(&world) - start;
    (world, moved)
}

fn assert_draws(tool: &ToolModel) {
    let (world, moved) = drag(tool, 6, 0.001);
    let gt = world.ground_truth();
    assert!(!gt.dropped, "{} dropped", tool.name);
    assert!(
        gt.env_contact_world.is_some(),
        "{}: the tip left the board",
        tool.name
    );
    // The hand moved 60 mm; the tip, sticking while the marker turns in the hand, then
    // sliding, follows at least a sixth of it.
    assert!(moved > 0.010, "{}: the tip moved {moved} m", tool.name);
    let ink = world.ink_mask().unwrap().count();
    assert!(ink > 0, "{}: no ink on the board", tool.name);
    // No penetration of the board beyond the penalty contact's compression (a few N over
    // 1e5 N/m: well under 0.1 mm).
    let x_ws = *world.surface().unwrap().x_world_surface();
    let lowest = tool
        .points_tool
        .iter()
        .map(|p| {
            x_ws.inverse_transform_point(&(gt.x_world_tool.unwrap() * p))
                .z
        })
        .fold(f64::INFINITY, f64::min);
    assert!(lowest > -1e-4, "{}: {lowest} m into the board", tool.name);
}

#[test]
fn every_catalogue_marker_can_be_dragged_and_inks() {
    let catalogue = Catalogue::load_default().unwrap();
    let markers: Vec<_> = catalogue
        .tools()
        .iter()
        .filter(|t| t.kind == ToolKind::Marker)
        .collect();
    assert!(markers.len() >= 8);
    for tool in markers {
        assert_draws(tool);
    }
}

/// A closed, outward-facing (counter-clockwise seen from outside) frustum along z from radius
/// `r0` at `z0` to `r1` at `z1` with `n` sides, as a Wavefront OBJ; `r1 = 0` makes a cone
/// with an apex vertex.
fn frustum_obj(r0: f64, z0: f64, r1: f64, z1: f64, n: usize) -> String {
    let mut s = String::new();
    let ring = |s: &mut String, r: f64, z: f64| {
        for i in 0..n {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            writeln!(s, "v {} {} {}", r * a.cos(), r * a.sin(), z).unwrap();
        }
    };
    ring(&mut s, r0, z0);
    let apex = r1 == 0.0;
    if apex {
        writeln!(s, "v 0 0 {z1}").unwrap();
    } else {
        ring(&mut s, r1, z1);
    }
    writeln!(s, "v 0 0 {z0}").unwrap();
    let bottom = if apex { n + 2 } else { 2 * n + 1 };
    for i in 0..n {
        let (a, b) = (i + 1, (i + 1) % n + 1);
        if apex {
            writeln!(s, "f {a} {b} {}", n + 1).unwrap();
        } else {
            let (c, d) = (n + a, n + b);
            writeln!(s, "f {a} {b} {d}").unwrap();
            writeln!(s, "f {a} {d} {c}").unwrap();
        }
        writeln!(s, "f {b} {a} {bottom}").unwrap();
    }
    if !apex {
        writeln!(s, "v 0 0 {z1}").unwrap();
        let top = 2 * n + 2;
        for i in 0..n {
            let (a, b) = (n + i + 1, n + (i + 1) % n + 1);
            writeln!(s, "f {a} {b} {top}").unwrap();
        }
    }
    s
}

/// A marker URDF with a cylinder barrel and a tip that is only the mesh `tip_obj`.
fn mesh_tipped_marker(dir: &Path, name: &str, tip_obj: &str, tip_z: f64) -> PathBuf {
    std::fs::write(dir.join(format!("{name}.obj")), tip_obj).unwrap();
    let urdf = format!(
        r#"<?xml version="1.0"?>
<robot name="{name}" xmlns:membrane="https://example.invalid/membrane/urdf/1">
  <membrane:tool kind="marker" split="test" friction_membrane="0.6" friction_environment="0.2"
                 length="{len}" grasp_radius="0.007"/>
  <membrane:marker tip="0 0 {tip_z}" ink_width="0.003"/>
  <link name="{name}">
    <inertial><origin xyz="0 0 -0.005"/><mass value="0.015"/>
      <inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="4e-7"/></inertial>
    <collision><origin xyz="0 0 -0.0075"/>
      <geometry><cylinder radius="0.007" length="0.115"/></geometry></collision>
    <collision><origin xyz="0 0 0"/>
      <geometry><mesh filename="{name}.obj"/></geometry></collision>
  </link>
</robot>
"#,
        len = 2.0 * tip_z,
    );
    let path = dir.join(format!("{name}.urdf"));
    std::fs::write(&path, urdf).unwrap();
    path
}

#[test]
fn markers_with_polyhedral_tips_from_any_urdf_can_be_dragged() {
    let dir = std::env::temp_dir().join(format!("membrane-sim-mesh-tips-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A flat-ended, 8-sided frustum (the lowest face a polygon: the support vertex jumps as
    // the marker turns) and a 6-sided cone (one apex vertex).
    let tips = [
        (
            "flat_octagon_tip",
            frustum_obj(0.007, 0.05, 0.002, 0.065, 8),
            0.065,
        ),
        (
            "hex_cone_tip",
            frustum_obj(0.007, 0.05, 0.0, 0.066, 6),
            0.066,
        ),
    ];
    for (name, obj, tip_z) in tips {
        let urdf = mesh_tipped_marker(&dir, name, &obj, tip_z);
        let tool = ToolModel::from_urdf(&urdf, membrane_scene::tool::DEFAULT_POINTS, 5)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            tool.shapes.iter().any(|s| s.shape.as_trimesh().is_some()),
            "{name}: the tip is a mesh"
        );
        assert_draws(&tool);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_marker_turning_in_the_hand_lifts_its_tip_off_the_board() {
    // Dragged at a constant hand height, the marker turns in the compliant grasp (the board's
    // friction holds the tip back): the tip, a rigid point of the tool, rises towards the hand
    // as cos(theta) shrinks, so the board force falls although the hand never moved up. A
    // controller that assumes a rigid grasp does not see it.
    let tool = membrane_scene::ToolBuilder::marker("m", 0.13, 0.007, 0.01)
        .mass_kg(0.015)
        .build()
        .unwrap();
    let (world0, _) = drag(&tool, 0, 0.0);
    let f0 = world0.ground_truth().env_force_world_n.norm();
    let theta0 = world0.ground_truth().in_hand.unwrap().theta_rad;
    let (world, _) = drag(&tool, 4, 0.0);
    let gt = world.ground_truth();
    let theta = gt.in_hand.unwrap().theta_rad;
    let f = gt.env_force_world_n.norm();
    assert!(
        (theta - theta0).abs() > 10f64.to_radians(),
        "{theta0} -> {theta} rad"
    );
    assert!(f < 0.7 * f0, "board force {f0} -> {f} N");
}

#[test]
fn ink_widens_as_the_felt_splays_and_never_stops_for_more_force() {
    let w0 = 0.003;
    // Up to the nominal force, the nominal width; beyond, the Hertz contact's growth.
    assert_eq!(ink_width_m(w0, 0.3, 2.0), w0);
    assert_eq!(ink_width_m(w0, 2.0, 2.0), w0);
    assert!((ink_width_m(w0, 16.0, 2.0) - 2.0 * w0).abs() < 1e-12);
    let mut last = 0.0;
    for i in 1..50 {
        let w = ink_width_m(w0, 0.5 * i as f64, 2.0);
        assert!(w >= last && w > 0.0);
        last = w;
    }
    // The presets draw the nominal width at the drawing task's goal force.
    let config = SimConfig::soft_bubble().unwrap();
    assert_eq!(config.environment.ink_nominal_force_n, 2.0);
    assert!(config.environment.ink_force_threshold_n < config.environment.ink_nominal_force_n);
}
