//! Surface point clouds: uniform by area over the union of a tool's shapes.

use std::path::Path;

use membrane_core::math::Point3;
use membrane_scene::{Mesh, ToolModel};

const NS: &str = membrane_scene::MEMBRANE_NS;

/// Writes a one-link pivot tool with these collision elements and loads it.
fn tool(dir: &Path, name: &str, collisions: &str, n: usize) -> ToolModel {
    let path = dir.join(format!("{name}.urdf"));
    std::fs::write(
        &path,
        format!(
            r#"<robot name="{name}" xmlns:membrane="{NS}">
  <membrane:tool kind="pivot" split="train" friction_membrane="0.5" friction_environment="0.5"
                 length="0.1" grasp_radius="0.01"/>
  <link name="l">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-6"/></inertial>
    {collisions}
  </link>
</robot>"#
        ),
    )
    .unwrap();
    ToolModel::from_urdf_with_assets(&path, dir, n, 11).unwrap()
}

fn fraction(points: &[Point3], pred: impl Fn(&Point3) -> bool) -> f64 {
    points.iter().filter(|p| pred(p)).count() as f64 / points.len() as f64
}

const N: usize = 4000;
/// Four standard deviations of a fraction near 0.5 estimated from N samples.
const TOL: f64 = 4.0 * 0.5 / 63.2;

#[test]
fn disjoint_spheres_get_points_by_area() {
    let dir = tempfile::tempdir().unwrap();
    let t = tool(
        dir.path(),
        "two_balls",
        r#"<collision><origin xyz="0 0 -0.03"/><geometry><sphere radius="0.01"/></geometry></collision>
           <collision><origin xyz="0 0 0.03"/><geometry><sphere radius="0.02"/></geometry></collision>"#,
        N,
    );
    let small = fraction(&t.points_tool, |p| p.z < 0.0);
    assert!(
        (small - 0.2).abs() < TOL,
        "small sphere got {small}, area share 0.2"
    );
    assert!((t.shapes_area_m2().unwrap() - 4.0 * std::f64::consts::PI * 5e-4).abs() < 1e-12);
}

#[test]
fn cylinder_caps_and_side_by_area() {
    let dir = tempfile::tempdir().unwrap();
    let (r, l) = (0.01, 0.08);
    let t = tool(
        dir.path(),
        "rod",
        &format!(
            r#"<collision><origin rpy="0.3 0 0"/><geometry><cylinder radius="{r}" length="{l}"/></geometry></collision>"#
        ),
        N,
    );
    // Back in the cylinder's own frame (tilted about x by 0.3 rad), caps are at |z| = l/2.
    let x_tool_cyl =
        membrane_core::math::Pose3::new(nalgebra::Vector3::zeros(), nalgebra::Vector3::x() * 0.3);
    let caps = fraction(&t.points_tool, |p| {
        ((x_tool_cyl.inverse() * p).z.abs() - l / 2.0).abs() < 1e-9
    });
    let expected = r / (r + l);
    assert!(
        (caps - expected).abs() < TOL,
        "caps got {caps}, area share {expected}"
    );
}

#[test]
fn box_and_equal_mesh_cube_agree() {
    let dir = tempfile::tempdir().unwrap();
    // A 2 x 4 x 6 cm box as a primitive and as an OBJ mesh: same face shares.
    let h = [0.01, 0.02, 0.03];
    let corners: Vec<Point3> = (0..8)
        .map(|i| {
            Point3::new(
                if i & 1 == 0 { -h[0] } else { h[0] },
                if i & 2 == 0 { -h[1] } else { h[1] },
                if i & 4 == 0 { -h[2] } else { h[2] },
            )
        })
        .collect();
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let triangles = quads
        .iter()
        .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        .collect();
    let mesh = Mesh {
        vertices: corners,
        triangles,
    };
    assert!(mesh.signed_volume() > 0.0);
    std::fs::write(dir.path().join("cube.obj"), mesh.to_obj("cube")).unwrap();
    let prim = tool(
        dir.path(),
        "prim",
        r#"<collision><geometry><box size="0.02 0.04 0.06"/></geometry></collision>"#,
        N,
    );
    let meshed = tool(
        dir.path(),
        "meshed",
        r#"<collision><geometry><mesh filename="cube.obj"/></geometry></collision>"#,
        N,
    );
    // Area shares of the faces normal to x, y, z: 24, 12, 8 (of 44).
    for t in [&prim, &meshed] {
        let on = |axis: usize| fraction(&t.points_tool, |p| (p[axis].abs() - h[axis]).abs() < 1e-9);
        for (axis, share) in [(0, 24.0 / 44.0), (1, 12.0 / 44.0), (2, 8.0 / 44.0)] {
            let got = on(axis);
            assert!(
                (got - share).abs() < TOL,
                "{}: axis {axis} got {got}, area share {share}",
                t.name
            );
        }
        assert!((t.shapes_area_m2().unwrap() - 2.0 * (8e-4 + 24e-4 + 12e-4)).abs() < 1e-9);
    }
}

#[test]
fn overlapping_parts_keep_only_the_outer_surface() {
    let dir = tempfile::tempdir().unwrap();
    // A capsule (URDF 1.2-style geometry) through a box: no point inside the other part.
    let t = tool(
        dir.path(),
        "mixed",
        r#"<collision><geometry><capsule radius="0.008" length="0.08"/></geometry></collision>
           <collision><origin xyz="0 0 0.02"/><geometry><box size="0.03 0.01 0.02"/></geometry></collision>"#,
        2000,
    );
    assert_eq!(t.points_tool.len(), 2000);
    for p in &t.points_tool {
        let (d, _) = t.distance_to_surface_m(p);
        assert!(d < 1e-6);
        for s in &t.shapes {
            let q = s.x_tool_shape.inverse_transform_point(p);
            let depth = (s.shape.project_local_point(&q, false).point - q).norm();
            assert!(
                !s.shape.contains_local_point(&q) || depth < 1e-6,
                "{p} buried"
            );
        }
    }
    // The capsule's hemispherical ends are covered.
    assert!(t.points_tool.iter().any(|p| p.z > 0.045));
    assert!(t.points_tool.iter().any(|p| p.z < -0.045));
}

mod property {
    use membrane_core::math::{Pose3, Vector3};
    use membrane_scene::{Primitive, ToolBuilder};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Points sampled from any primitive in any pose lie on its surface.
        #[test]
        fn samples_lie_on_any_primitive(
            kind in 0usize..4,
            a in 0.002f64..0.05,
            b in 0.002f64..0.05,
            c in 0.002f64..0.05,
            rot in prop::array::uniform3(-3.0f64..3.0),
            seed in any::<u64>(),
        ) {
            let primitive = match kind {
                0 => Primitive::Sphere { radius_m: a },
                1 => Primitive::Box { size_m: [2.0 * a, 2.0 * b, 2.0 * c] },
                2 => Primitive::Cylinder { radius_m: b, length_m: 2.0 * a },
                _ => Primitive::Capsule { radius_m: b, length_m: 2.0 * a },
            };
            let pose = Pose3::new(Vector3::new(c, -a, b), Vector3::from(rot));
            // The grasp radius is given: a shape off the axis need not cross it.
            let tool = ToolBuilder::new("prop")
                .shape(pose, primitive)
                .grasp_radius_m(0.01)
                .points(64, seed)
                .build()
                .unwrap();
            prop_assert_eq!(tool.points_tool.len(), 64);
            for p in &tool.points_tool {
                prop_assert!(tool.distance_to_surface_m(p).0 < 1e-9);
            }
            // The same seed gives the same points.
            prop_assert_eq!(&tool.sample_surface_points(64, seed).unwrap(), &tool.points_tool);
        }
    }
}
