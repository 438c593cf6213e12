//! The task action spaces shipped under `assets/config/tasks/` load as validated bounds, and
//! invalid bounds in TOML are errors naming the field (they used to load and make `clamp` panic).

use membrane_core::{ActionBounds, GripperAction};
use std::path::PathBuf;

#[derive(serde::Deserialize)]
struct TaskFile {
    action_bounds: ActionBounds,
}

fn load(name: &str) -> ActionBounds {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/config/tasks")
        .join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&path).unwrap();
    toml::from_str::<TaskFile>(&text).unwrap().action_bounds
}

#[test]
fn shipped_task_bounds_are_the_papers() {
    let d = load("drawing");
    let pi = std::f64::consts::PI;
    assert_eq!(
        d.low(),
        GripperAction::new(0.010, 0.0, -0.005, d.low().dphi_rad)
    );
    assert!((d.high().dphi_rad - pi / 36.0).abs() < 1e-12);
    assert!((d.low().dphi_rad + pi / 36.0).abs() < 1e-12);
    assert_eq!(d.high().grasp_width_m, 0.040);
    assert_eq!(d.high().dy_m, 0.020);
    let p = load("pivoting");
    assert_eq!(p.low().grasp_width_m, 0.005);
    assert_eq!((p.low().dy_m, p.high().dy_m), (-0.040, 0.040));
    assert_eq!(p.high().dz_m, 0.020);
    assert!((p.high().dphi_rad - pi / 6.0).abs() < 1e-12);
}

#[test]
fn nan_or_inverted_bounds_in_toml_are_errors_naming_the_field() {
    let nan = r#"
        [action_bounds]
        low = { grasp_width_m = nan, dy_m = 0.0, dz_m = -0.005, dphi_rad = -0.1 }
        high = { grasp_width_m = 0.04, dy_m = 0.02, dz_m = 0.005, dphi_rad = 0.1 }
    "#;
    let err = toml::from_str::<TaskFile>(nan).err().unwrap().to_string();
    assert!(err.contains("action_bounds.low.grasp_width_m"), "{err}");
    let inverted = nan.replace("grasp_width_m = nan", "grasp_width_m = 0.05");
    let err = toml::from_str::<TaskFile>(&inverted)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("exceeds the high bound"), "{err}");
    let infinite = nan.replace("grasp_width_m = nan", "grasp_width_m = -inf");
    assert!(toml::from_str::<TaskFile>(&infinite).is_err());
}
