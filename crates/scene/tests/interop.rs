//! Every shipped URDF passes `check_urdf` (urdfdom) and loads in Python's `yourdfpy` with its
//! meshes, and those tools see the same geometry and camera frames as this crate.
//!
//! The tools are installed by `.ci/setup`; the tests run with `MEMBRANE_INTEROP=1` (see
//! `membrane_test_support::interop`) and say they were skipped otherwise.

use std::path::PathBuf;
use std::process::Command;

use membrane_core::Side;
use membrane_scene::{Catalogue, GripperModel};
use membrane_test_support::{Tool, interop};

fn urdf_files() -> Vec<PathBuf> {
    let root = membrane_scene::assets_dir().join("urdf");
    let mut out = Vec::new();
    let mut dirs = vec![root];
    while let Some(dir) = dirs.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "urdf") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

#[test]
fn every_urdf_passes_check_urdf() {
    let check_urdf = Tool::Program {
        name: "check_urdf",
        probe_arg: "--help",
    };
    if !interop("every_urdf_passes_check_urdf", &[check_urdf]).unwrap() {
        return;
    }
    let files = urdf_files();
    assert!(files.len() >= 19, "{files:?}");
    for f in files {
        let out = Command::new("check_urdf").arg(&f).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        // urdfdom reports some errors (unknown geometry) without failing: read its stderr too.
        assert!(
            out.status.success() && stdout.contains("Successfully Parsed") && stderr.is_empty(),
            "{}:\n{stdout}\n{stderr}",
            f.display()
        );
    }
}

const YOURDFPY: &str = r#"
import json, sys, yourdfpy
for f in sys.argv[2:]:
    u = yourdfpy.URDF.load(f, build_collision_scene_graph=True, load_collision_meshes=True)
    rec = {"file": f, "name": u.robot.name,
           "collisions": sum(len(l.collisions) for l in u.robot.links),
           "bounds": u.collision_scene.bounds.tolist()}
    if u.robot.name == "soft_bubble_gripper":
        u.update_cfg({"left_finger_joint": float(sys.argv[1])})
        rec["x_grasp_cam"] = {
            side: u.get_transform("pico_flexx_%s_optical_frame" % side, "grasp_frame").tolist()
            for side in ("left", "right")}
    print(json.dumps(rec))
"#;

#[test]
fn every_urdf_loads_in_yourdfpy_with_the_same_geometry() {
    let test = "every_urdf_loads_in_yourdfpy_with_the_same_geometry";
    if !interop(test, &[Tool::PythonModule("yourdfpy")]).unwrap() {
        return;
    }
    let gripper = GripperModel::load_default().unwrap();
    let width = 0.015;
    let files = urdf_files();
    let out = Command::new("python3")
        .arg("-c")
        .arg(YOURDFPY)
        .arg(gripper.finger_joint_m(width).to_string())
        .args(&files)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // yourdfpy logs problems (unresolved meshes, bad comments) as warnings without failing.
    assert!(stderr.trim().is_empty(), "yourdfpy warned:\n{stderr}");
    let catalogue = Catalogue::load_default().unwrap();
    let mut tools_seen = 0;
    let mut gripper_seen = false;
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let rec: serde_json::Value = serde_json::from_str(line).unwrap();
        let name = rec["name"].as_str().unwrap();
        if let Ok(tool) = catalogue.tool(name) {
            tools_seen += 1;
            assert_eq!(
                rec["collisions"].as_u64().unwrap() as usize,
                tool.shapes.len()
            );
            let (lo, hi) = tool.aabb_tool();
            for (k, v) in [lo, hi].iter().enumerate() {
                for axis in 0..3 {
                    let py = rec["bounds"][k][axis].as_f64().unwrap();
                    assert!(
                        (py - v[axis]).abs() < 1e-6,
                        "{name}: bounds {py} vs {}",
                        v[axis]
                    );
                }
            }
        }
        if name == "soft_bubble_gripper" {
            gripper_seen = true;
            for side in Side::BOTH {
                let key = if side == Side::Left { "left" } else { "right" };
                let m = &rec["x_grasp_cam"][key];
                let ours = gripper.x_grasp_camera(side, width).to_homogeneous();
                for r in 0..4 {
                    for c in 0..4 {
                        let py = m[r][c].as_f64().unwrap();
                        assert!((py - ours[(r, c)]).abs() < 1e-9, "{key} camera [{r}][{c}]");
                    }
                }
            }
        }
    }
    assert_eq!(tools_seen, 16);
    assert!(gripper_seen);
}
