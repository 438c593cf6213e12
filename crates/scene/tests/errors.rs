//! Bad URDFs give errors that name the file, the element (with its line) and the accepted names.

use std::path::Path;

use membrane_scene::{Catalogue, Error, Surface, ToolModel};

const GOOD: &str = r#"<?xml version="1.0"?>
<robot name="pen" xmlns:membrane="https://example.invalid/membrane/urdf/1">
  <membrane:tool kind="marker" split="train" friction_membrane="0.6" friction_environment="0.3"
                 length="0.12" grasp_radius="0.006"/>
  <membrane:marker tip="0 0 0.06" ink_width="0.002"/>
  <link name="pen">
    <inertial><mass value="0.012"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-7"/></inertial>
    <collision><geometry><cylinder radius="0.006" length="0.12"/></geometry></collision>
  </link>
</robot>
"#;

fn load(dir: &Path, name: &str, text: &str) -> Result<ToolModel, Error> {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    ToolModel::from_urdf_with_assets(&path, dir, 16, 0)
}

/// Loads `text` as `name` and checks the error message contains every fragment.
fn expect_err(dir: &Path, name: &str, text: &str, fragments: &[&str]) {
    let e = load(dir, name, text).expect_err(name).to_string();
    assert!(
        e.contains(name),
        "{name}: error does not name the file: {e}"
    );
    for f in fragments {
        assert!(e.contains(f), "{name}: error lacks {f:?}: {e}");
    }
}

#[test]
fn the_reference_file_loads() {
    let dir = tempfile::tempdir().unwrap();
    let t = load(dir.path(), "good.urdf", GOOD).unwrap();
    assert_eq!(t.name, "pen");
    assert_eq!(t.points_tool.len(), 16);
}

#[test]
fn extension_errors_name_element_line_and_choices() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    expect_err(
        d,
        "kind.urdf",
        &GOOD.replace("kind=\"marker\"", "kind=\"pen\""),
        &[
            ":3: <membrane:tool>",
            "kind=\"pen\" is not one of: marker, pivot",
        ],
    );
    expect_err(
        d,
        "split.urdf",
        &GOOD.replace("split=\"train\"", "split=\"val\""),
        &["<membrane:tool>", "not one of: train, test"],
    );
    expect_err(
        d,
        "typo_element.urdf",
        &GOOD.replace("membrane:marker", "membrane:markr"),
        &[
            ":5: <membrane:markr>",
            "unknown extension element; known elements: membrane:tool, membrane:marker",
        ],
    );
    expect_err(
        d,
        "typo_attr.urdf",
        &GOOD.replace("ink_width=", "inkwidth="),
        &[
            "<membrane:marker>",
            "unknown attribute \"inkwidth\"; known attributes: tip, ink_width",
        ],
    );
    expect_err(
        d,
        "friction.urdf",
        &GOOD.replace("friction_membrane=\"0.6\"", "friction_membrane=\"-0.2\""),
        &["friction_membrane=-0.2 is out of range (0, 3]"],
    );
    expect_err(
        d,
        "nan.urdf",
        &GOOD.replace("length=\"0.12\"", "length=\"NaN\""),
        &["length=\"NaN\" is not a finite number"],
    );
    expect_err(
        d,
        "tip.urdf",
        &GOOD.replace("tip=\"0 0 0.06\"", "tip=\"0 0.06\""),
        &["<membrane:marker>", "tip=\"0 0.06\" is not three numbers"],
    );
    expect_err(
        d,
        "no_tip.urdf",
        &GOOD.replace(
            "<membrane:marker tip=\"0 0 0.06\" ink_width=\"0.002\"/>",
            "",
        ),
        &["<membrane:tool>", "a marker needs a <membrane:marker"],
    );
    expect_err(
        d,
        "pivot_tip.urdf",
        &GOOD.replace("kind=\"marker\"", "kind=\"pivot\""),
        &["<membrane:marker>", "only tools of kind \"marker\""],
    );
    let tool_el =
        &GOOD[GOOD.find("<membrane:tool").unwrap()..GOOD.find("<membrane:marker").unwrap()];
    expect_err(
        d,
        "no_tool.urdf",
        &GOOD.replace(tool_el, ""),
        &[":2: <membrane:tool>", "missing element"],
    );
    expect_err(
        d,
        "two_tips.urdf",
        &GOOD.replace(
            "<link",
            "<membrane:marker tip=\"0 0 0\" ink_width=\"0.001\"/>\n  <link",
        ),
        &[":6: <membrane:marker>", "duplicate element"],
    );
    // The prefix bound to another namespace: the extension is not ours, so it is missing.
    expect_err(
        d,
        "namespace.urdf",
        &GOOD.replace("urdf/1\"", "urdf/2\""),
        &[
            "<membrane:tool>",
            "missing element",
            membrane_scene::MEMBRANE_NS,
        ],
    );
    expect_err(
        d,
        "nested.urdf",
        &GOOD.replace("<collision>", "<membrane:tool kind=\"marker\"/><collision>"),
        &["<membrane:tool>", "must be children of <robot>"],
    );
}

#[test]
fn standard_urdf_errors_name_the_element() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    expect_err(
        d,
        "xml.urdf",
        &GOOD.replace("</link>", ""),
        &["malformed xml", "at 10:1"],
    );
    expect_err(
        d,
        "undeclared.urdf",
        &GOOD.replace(
            " xmlns:membrane=\"https://example.invalid/membrane/urdf/1\"",
            "",
        ),
        &["malformed xml", "membrane"],
    );
    expect_err(
        d,
        "root.urdf",
        "<model name=\"x\"/>",
        &["<model>", "the root element must be <robot>"],
    );
    expect_err(
        d,
        "mass.urdf",
        &GOOD.replace("<mass value=\"0.012\"/>", "<mass value=\"0\"/>"),
        &["<link name=\"pen\">", "mass"],
    );
    expect_err(
        d,
        "no_collision.urdf",
        &GOOD.replace(
            "<collision><geometry><cylinder radius=\"0.006\" length=\"0.12\"/></geometry></collision>",
            "",
        ),
        &["<link name=\"pen\">", "no <collision>"],
    );
    expect_err(
        d,
        "radius.urdf",
        &GOOD.replace("radius=\"0.006\" length", "radius=\"-0.006\" length"),
        &["cylinder", "radius"],
    );
    expect_err(
        d,
        "link.urdf",
        &GOOD.replace(
            "length=\"0.12\" grasp",
            "link=\"body\" length=\"0.12\" grasp",
        ),
        &["no link \"body\"; links: pen"],
    );
}

#[test]
fn mesh_errors_name_the_mesh_element() {
    let d = tempfile::tempdir().unwrap();
    let d = d.path();
    let with_mesh = |file: &str| {
        GOOD.replace(
            "<cylinder radius=\"0.006\" length=\"0.12\"/>",
            &format!("<mesh filename=\"{file}\"/>"),
        )
    };
    expect_err(
        d,
        "missing_mesh.urdf",
        &with_mesh("package://membrane/meshes/nope.obj"),
        &[
            ":8: <mesh filename=\"package://membrane/meshes/nope.obj\">",
            "nope.obj: cannot read",
        ],
    );
    // A tetrahedron wound inwards.
    std::fs::write(
        d.join("inside_out.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 4 2\nf 1 3 4\nf 2 4 3\n",
    )
    .unwrap();
    expect_err(
        d,
        "inverted.urdf",
        &with_mesh("inside_out.obj"),
        &[
            "<mesh filename=\"inside_out.obj\">",
            "closed with outward-facing",
        ],
    );
}

#[test]
fn catalogue_errors() {
    let d = tempfile::tempdir().unwrap();
    let e = Catalogue::load(d.path(), d.path(), 8, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no tool URDF"), "{e}");
    std::fs::write(d.path().join("a.urdf"), GOOD).unwrap();
    std::fs::write(d.path().join("b.urdf"), GOOD).unwrap();
    let e = Catalogue::load(d.path(), d.path(), 8, 0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("b.urdf") && e.contains("duplicate tool name \"pen\""),
        "{e}"
    );
    std::fs::write(
        d.path().join("b.urdf"),
        GOOD.replace("kind=\"marker\"", "kind=\"x\""),
    )
    .unwrap();
    let e = Catalogue::load(d.path(), d.path(), 8, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("b.urdf") && e.contains("not one of"), "{e}");
    std::fs::remove_file(d.path().join("b.urdf")).unwrap();
    let c = Catalogue::load(d.path(), d.path(), 8, 0).unwrap();
    let e = c.tool("marker").unwrap_err();
    assert!(
        matches!(&e, Error::UnknownTool { name, known } if name == "marker" && known == "pen"),
        "{e}"
    );
}

#[test]
fn surface_errors() {
    let d = tempfile::tempdir().unwrap();
    let board =
        std::fs::read_to_string(membrane_scene::assets_dir().join("urdf/surfaces/whiteboard.urdf"))
            .unwrap();
    let path = d.path().join("board.urdf");
    std::fs::write(
        &path,
        board.replace("link=\"whiteboard\"", "link=\"board\""),
    )
    .unwrap();
    let e = Surface::from_urdf(&path).unwrap_err().to_string();
    assert!(
        e.contains("board.urdf") && e.contains("no link \"board\"; links: world, whiteboard"),
        "{e}"
    );
    std::fs::write(
        &path,
        board.replace("<membrane:surface", "<membrane:surfac"),
    )
    .unwrap();
    let e = Surface::from_urdf(&path).unwrap_err().to_string();
    assert!(
        e.contains("<membrane:surfac>") && e.contains("known elements"),
        "{e}"
    );
    std::fs::write(
        &path,
        board.replace(
            "<collision>\n      <geometry><box size=\"0.86 0.56 0.012\"/>",
            "<collision>\n      <geometry><sphere radius=\"0.1\"/>",
        ),
    )
    .unwrap();
    let e = Surface::from_urdf(&path).unwrap_err().to_string();
    assert!(e.contains("must be a <box>"), "{e}");
}
