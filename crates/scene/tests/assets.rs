//! The shipped assets: every tool, the gripper and the surfaces load, and tools are consistent
//! (shapes, point clouds, dimensions, the set's variety and split).

use membrane_core::math::{Point3, Vector3};
use membrane_scene::{Catalogue, GripperModel, Split, Surface, ToolKind, ToolModel};

fn catalogue() -> Catalogue {
    Catalogue::load_default().expect("shipped tools load")
}

#[test]
fn catalogue_has_8_markers_and_8_pivot_tools_split_5_3() {
    let c = catalogue();
    assert_eq!(c.tools().len(), 16);
    for kind in [ToolKind::Marker, ToolKind::Pivot] {
        assert_eq!(c.by_kind(kind).count(), 8, "{kind:?}");
        assert_eq!(c.by_split(kind, Split::Train).count(), 5, "{kind:?}");
        assert_eq!(c.by_split(kind, Split::Test).count(), 3, "{kind:?}");
    }
    let names = c.names();
    let mut sorted = names.clone();
    sorted.sort_unstable();
    sorted.dedup();
    assert_eq!(names, sorted, "names sorted and unique");
    for t in c.tools() {
        assert_eq!(c.tool(&t.name).unwrap().name, t.name);
        assert_eq!(t.marker.is_some(), t.kind == ToolKind::Marker, "{}", t.name);
    }
}

#[test]
fn unknown_tool_error_lists_known_names() {
    let c = catalogue();
    let e = c.tool("sharpie").unwrap_err().to_string();
    assert!(e.contains("unknown tool \"sharpie\""), "{e}");
    for name in c.names() {
        assert!(e.contains(name), "{e} lacks {name}");
    }
}

#[test]
fn tools_vary_like_real_ones() {
    let c = catalogue();
    for t in c.tools() {
        assert!((0.10..=0.20).contains(&t.length_m), "{}: length", t.name);
        assert!((0.010..=0.150).contains(&t.mass_kg), "{}: mass", t.name);
        assert!(
            (0.4..=1.0).contains(&t.friction_membrane),
            "{}: friction",
            t.name
        );
        assert!(t.friction_environment > 0.0 && t.friction_environment <= 1.0);
    }
    let markers: Vec<&ToolModel> = c.by_kind(ToolKind::Marker).collect();
    for m in &markers {
        let d = 2.0 * m.radius_m;
        assert!((0.010..=0.025).contains(&d), "{}: diameter {d}", m.name);
    }
    let spread = |f: &dyn Fn(&ToolModel) -> f64| {
        let v: Vec<f64> = markers.iter().map(|t| f(t)).collect();
        v.iter().cloned().fold(f64::MIN, f64::max) / v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(spread(&|t| t.radius_m) > 2.0, "marker diameters vary");
    assert!(spread(&|t| t.mass_kg) > 3.0, "marker masses vary");
    assert!(
        spread(&|t| t.friction_membrane) > 1.8,
        "marker frictions vary"
    );
    assert!(
        spread(&|t| t.marker.unwrap().ink_width_m) > 5.0,
        "tip widths vary"
    );
    // Exactly one fine-tipped marker (ink under 1 mm), and it is a test tool.
    let fine: Vec<_> = markers
        .iter()
        .filter(|m| m.marker.unwrap().ink_width_m < 0.001)
        .collect();
    assert_eq!(fine.len(), 1);
    assert_eq!(fine[0].split, Split::Test);
    // Several shape kinds across the set.
    let mut kinds = std::collections::BTreeSet::new();
    for t in c.tools() {
        for s in &t.shapes {
            kinds.insert(format!("{:?}", s.shape.shape_type()));
        }
    }
    for k in ["Ball", "Cuboid", "Cylinder", "TriMesh"] {
        assert!(kinds.contains(k), "{kinds:?} lacks {k}");
    }
}

#[test]
fn tool_frames_follow_the_convention() {
    for t in catalogue().tools() {
        let (lo, hi) = t.aabb_tool();
        // Mid-length origin, z along the axis: the shapes span [-L/2, L/2] in z.
        assert!((lo.z + t.length_m / 2.0).abs() < 1e-6, "{}: {lo}", t.name);
        assert!((hi.z - t.length_m / 2.0).abs() < 1e-6, "{}: {hi}", t.name);
        // Symmetric about the axis; radius_m is the half width along x (the grasp axis).
        assert!((lo.x + hi.x).abs() < 1e-6 && (lo.y + hi.y).abs() < 1e-6);
        let at_origin = t.distance_to_surface_m(&Point3::new(t.radius_m, 0.0, 0.0));
        assert!(at_origin.0 < 1e-3, "{}: grasp section radius", t.name);
        // The centre of mass is inside the tool.
        assert!(t.distance_to_surface_m(&t.com_tool).1, "{}: com", t.name);
        if let Some(m) = t.marker {
            // The tip is the working end of the axis and lies on the surface.
            assert!((m.tip_tool - Point3::new(0.0, 0.0, t.length_m / 2.0)).norm() < 1e-9);
            assert!(t.distance_to_surface_m(&m.tip_tool).0 < 1e-6, "{}", t.name);
        }
    }
}

#[test]
fn point_clouds_lie_on_the_surface_and_not_inside() {
    for t in catalogue().tools() {
        assert_eq!(t.points_tool.len(), membrane_scene::tool::DEFAULT_POINTS);
        for p in &t.points_tool {
            let (d, _) = t.distance_to_surface_m(p);
            assert!(d < 1e-6, "{}: point {p} is {d} m off the surface", t.name);
            // Not buried inside another part of the tool.
            for s in &t.shapes {
                let q = s.x_tool_shape.inverse_transform_point(p);
                let proj = s.shape.project_local_point(&q, false);
                assert!(
                    !s.shape.contains_local_point(&q) || (proj.point - q).norm() < 1e-6,
                    "{}: {p} inside a part",
                    t.name
                );
            }
        }
        // Both ends of the tool are covered.
        let zmax = t.points_tool.iter().map(|p| p.z).fold(f64::MIN, f64::max);
        let zmin = t.points_tool.iter().map(|p| p.z).fold(f64::MAX, f64::min);
        assert!(
            zmax > 0.4 * t.length_m && zmin < -0.4 * t.length_m,
            "{}",
            t.name
        );
    }
}

#[test]
fn point_clouds_are_seeded() {
    let dir = membrane_scene::assets_dir();
    let path = dir.join("urdf/tools/brush.urdf");
    let a = ToolModel::from_urdf(&path, 200, 7).unwrap();
    let b = ToolModel::from_urdf(&path, 200, 7).unwrap();
    let c = ToolModel::from_urdf(&path, 200, 8).unwrap();
    assert_eq!(a.points_tool, b.points_tool);
    assert_ne!(a.points_tool, c.points_tool);
    assert_eq!(a.points_tool.len(), 200);
    let cat_a = Catalogue::load(&dir.join("urdf/tools"), &dir, 64, 3).unwrap();
    let cat_b = Catalogue::load(&dir.join("urdf/tools"), &dir, 64, 3).unwrap();
    for (x, y) in cat_a.tools().iter().zip(cat_b.tools()) {
        assert_eq!(x.points_tool, y.points_tool);
    }
    // Tools get different seeds from the same catalogue seed.
    assert_ne!(
        cat_a.tool("rod_aluminium").unwrap().points_tool[..4],
        cat_a.tool("spatula_metal").unwrap().points_tool[..4]
    );
}

#[test]
fn mass_and_inertia_are_physical() {
    for t in catalogue().tools() {
        assert!(t.mass_kg > 0.0);
        // A long thin tool: its inertia about the axis is far below that about a transverse
        // axis; check the URDF values through a slender-rod bound, I_xx <= m L^2 / 12 + m r^2.
        let path = membrane_scene::assets_dir().join(format!("urdf/tools/{}.urdf", t.name));
        let robot = urdf_rs::read_file(&path).unwrap();
        let i = &robot.links[0].inertial.inertia;
        let bound = t.mass_kg * (t.length_m.powi(2) / 12.0 + 0.03_f64.powi(2));
        assert!(i.ixx > 0.0 && i.ixx < bound, "{}: ixx {}", t.name, i.ixx);
        assert!(i.izz > 0.0 && i.izz < i.ixx, "{}: izz {}", t.name, i.izz);
        assert!(
            i.ixx + i.iyy >= i.izz && i.iyy + i.izz >= i.ixx,
            "{}",
            t.name
        );
    }
}

#[test]
fn gripper_and_surfaces_load() {
    let g = GripperModel::load_default().unwrap();
    assert!((g.x_grasp_ft.translation.vector - Vector3::new(0.0, 0.0, -0.12)).norm() < 1e-12);
    assert!((g.bubble.camera_depth_m - 0.08).abs() < 1e-12);
    let board = Surface::load("whiteboard").unwrap();
    assert_eq!(board.extent_m, [0.86, 0.56]);
    assert!((board.normal_world - Vector3::z()).norm() < 1e-12);
    assert!(board.x_world_surface.translation.vector.norm() < 1e-12);
    assert!(board.friction > 0.0);
    let table = Surface::load("table").unwrap();
    assert!(table.extent_m[0] >= 1.0 && table.extent_m[1] >= 0.6);
    // The top face is the plane z = 0: heights are signed distances along +z.
    assert!((table.height_m(&Point3::new(0.1, 0.2, 0.05)) - 0.05).abs() < 1e-12);
    assert!((table.height_m(&Point3::new(-0.3, 0.1, -0.02)) + 0.02).abs() < 1e-12);
    assert_eq!(table.extent_m, [1.2, 0.8]);
    assert_eq!(table.friction, 0.5);
    assert_eq!(board.friction, 0.3);
    assert!(table.contains_projection(&Point3::new(0.5, 0.3, 1.0)));
    assert!(!table.contains_projection(&Point3::new(0.7, 0.0, 0.0)));
    let marker = catalogue().tool("expo_chisel").unwrap().clone();
    let mu = board.friction_with(&marker);
    assert!(
        (mu - (0.3 * marker.friction_environment).sqrt()).abs() < 1e-15,
        "{mu}"
    );
    let e = Surface::load("floor").unwrap_err().to_string();
    assert!(e.contains("floor.urdf") && e.contains("cannot read"), "{e}");
}

#[test]
fn the_asset_catalogue_doc_lists_every_tool() {
    let doc = std::fs::read_to_string(membrane_scene::assets_dir().join("../docs/assets.md"))
        .expect("docs/assets.md");
    for t in catalogue().tools() {
        let row = doc
            .lines()
            .find(|l| l.starts_with(&format!("| `{}` |", t.name)))
            .unwrap_or_else(|| panic!("docs/assets.md has no row for {}", t.name));
        let kind = if t.kind == ToolKind::Marker {
            "marker"
        } else {
            "pivot"
        };
        let split = if t.split == Split::Train {
            "train"
        } else {
            "test"
        };
        assert!(row.contains(&format!("| {kind} | {split} |")), "{row}");
        assert!(
            row.contains(&format!("| {} |", t.mass_kg * 1000.0)),
            "{row}: mass"
        );
    }
}

#[test]
fn augmentation_tools_are_varied_pivot_train_tools_outside_the_catalogue() {
    let augment = Catalogue::load_augment().expect("augmentation tools load");
    let c = catalogue();
    assert_eq!(augment.tools().len(), 32);
    let mut sections = std::collections::BTreeSet::new();
    let mut heads = 0;
    for t in augment.tools() {
        assert_eq!(t.kind, ToolKind::Pivot, "{}", t.name);
        assert_eq!(t.split, Split::Train, "{}", t.name);
        assert!(
            c.tool(&t.name).is_err(),
            "{} is also a catalogue tool",
            t.name
        );
        assert!((0.15..=0.23).contains(&t.length_m), "{}: length", t.name);
        assert!((0.025..=0.12).contains(&t.mass_kg), "{}: mass", t.name);
        // The tool-frame convention of docs/formats.md, as for the catalogue.
        let (lo, hi) = t.aabb_tool();
        assert!((lo.z + t.length_m / 2.0).abs() < 1e-6, "{}: {lo}", t.name);
        assert!((hi.z - t.length_m / 2.0).abs() < 1e-6, "{}: {hi}", t.name);
        let at_origin = t.distance_to_surface_m(&Point3::new(t.radius_m, 0.0, 0.0));
        assert!(at_origin.0 < 1e-6, "{}: grasp section radius", t.name);
        assert!(t.distance_to_surface_m(&t.com_tool).1, "{}: com", t.name);
        sections.insert(format!("{:?}", t.shapes[0].shape.shape_type()));
        heads += usize::from(t.shapes.len() > 1);
    }
    // Round and flat handles, with and without a head.
    assert!(
        sections.contains("Cylinder") && sections.contains("Cuboid"),
        "{sections:?}"
    );
    assert!((1..32).contains(&heads), "{heads} of 32 tools have a head");
}
