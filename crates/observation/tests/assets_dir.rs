//! `MEMBRANE_ASSETS` reaches every asset the crates load: the simulator presets, the
//! observation settings, the gripper, the surfaces and the tools are read from the directory it
//! names, none is compiled in.
//!
//! The test copies the shipped assets to a temporary directory, changes one value in each kind
//! of file, and runs itself again in a child process with `MEMBRANE_ASSETS` pointing there (the
//! variable is read when an asset loads, so it cannot be changed inside this process safely).

use std::path::Path;
use std::process::Command;

use membrane_observation::ObservationSettings;
use membrane_scene::{Catalogue, GripperModel, Surface};
use membrane_sim::SimConfig;

/// Set in the child: the child checks the changed values instead of spawning.
const CHILD: &str = "MEMBRANE_ASSETS_TEST_CHILD";
const TEST: &str = "every_asset_is_read_from_membrane_assets";

/// (file under the assets directory, text in it, replacement).
const EDITS: [(&str, &str, &str); 5] = [
    (
        "config/sim/soft-bubble.toml",
        "tension_n_per_m = 77.0",
        "tension_n_per_m = 78.5",
    ),
    (
        "config/observation.toml",
        "min_deformation_m = 0.003",
        "min_deformation_m = 0.0035",
    ),
    (
        "urdf/gripper.urdf",
        "apex_height=\"0.025\"",
        "apex_height=\"0.026\"",
    ),
    (
        "urdf/surfaces/whiteboard.urdf",
        "friction=\"0.30\"",
        "friction=\"0.35\"",
    ),
    (
        "urdf/tools/brush.urdf",
        "friction_membrane=\"0.75\"",
        "friction_membrane=\"0.65\"",
    ),
];

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// The values the edits set, read through the crates' default loaders.
fn check_edited_values() {
    let sim = SimConfig::soft_bubble().unwrap();
    assert_eq!(sim.membrane.tension_n_per_m, 78.5);
    let settings = ObservationSettings::load_default().unwrap();
    assert_eq!(settings.default_config().imprint.min_deformation_m, 0.0035);
    let gripper = GripperModel::load_default().unwrap();
    assert_eq!(gripper.bubble.apex_height_m, 0.026);
    assert_eq!(Surface::load("whiteboard").unwrap().friction, 0.35);
    let sim_board = membrane_sim::InkedSurface::load("whiteboard").unwrap();
    assert_eq!(sim_board.scene.friction, 0.35);
    let catalogue = Catalogue::load_default().unwrap();
    assert_eq!(catalogue.tool("brush").unwrap().friction_membrane, 0.65);
}

#[test]
fn every_asset_is_read_from_membrane_assets() {
    if std::env::var_os(CHILD).is_some() {
        check_edited_values();
        return;
    }
    let shipped = membrane_scene::assets_dir();
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&shipped, dir.path());
    for (file, from, to) in EDITS {
        let path = dir.path().join(file);
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.matches(from).count(), 1, "{file}: {from}");
        std::fs::write(&path, text.replace(from, to)).unwrap();
    }
    let out = Command::new(std::env::current_exe().unwrap())
        .args([TEST, "--exact", "--test-threads=1", "--nocapture"])
        .env("MEMBRANE_ASSETS", dir.path())
        .env(CHILD, "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("1 passed"),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // In this process the assets are the unedited ones.
    let sim = SimConfig::preset_in(&shipped, "soft-bubble").unwrap();
    assert_ne!(sim.membrane.tension_n_per_m, 78.5);
}
