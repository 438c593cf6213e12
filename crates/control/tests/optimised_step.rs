//! The optimised control step decides what the straightforward one decides: the same episode
//! (seed, tool, method, K = 100, T = 2) planned with the kd-tree searches started from each
//! point's last neighbour and with every search from scratch sends the same actions, to
//! rounding, and predicts the same in-hand angles.

use membrane_control::controller::ControllerConfig;
use membrane_control::tools::resolve_tools;
use membrane_control::{EpisodeOptions, Method, Models, Runner, StepLine, TaskName};
use membrane_observation::ObservationSettings;
use membrane_scene::ToolKind;

fn steps(hints: bool) -> Vec<StepLine> {
    let path = membrane_scene::assets_dir().join("config/observation.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let line = "neighbour_hints = true";
    assert!(
        text.contains(line),
        "{} lost its {line} line",
        path.display()
    );
    let text = text.replace(line, &format!("neighbour_hints = {hints}"));
    let settings = ObservationSettings::from_toml_str(&text, "test").unwrap();
    let models = Models::load(
        &membrane_control::default_models_dir(),
        TaskName::Drawing,
        &[Method::BubbleDynamics],
    )
    .unwrap();
    let runner = Runner::new(
        TaskName::Drawing,
        models,
        ControllerConfig::load_default().unwrap(),
    )
    .with_observation_settings(settings);
    // The bullet marker's nib is a mesh: its closest points come from the kd-tree.
    let tool = resolve_tools("bullet_marker", ToolKind::Marker)
        .unwrap()
        .remove(0);
    let mut lines = Vec::new();
    runner
        .run(
            &tool,
            Method::BubbleDynamics,
            &EpisodeOptions {
                seed: 11,
                record: None,
                max_actions: Some(3),
                log_clock: None,
            },
            &mut |l| lines.push(l.clone()),
        )
        .unwrap();
    lines
}

#[test]
fn hinted_neighbour_searches_send_the_actions_of_searches_from_scratch() {
    let fast = steps(true);
    let plain = steps(false);
    assert_eq!(fast.len(), 3);
    assert_eq!(fast.len(), plain.len());
    for (a, b) in fast.iter().zip(&plain) {
        for (x, y) in a.action.iter().zip(&b.action) {
            assert!(
                (x - y).abs() <= 1e-9,
                "step {}: {:?} vs {:?}",
                a.step,
                a.action,
                b.action
            );
        }
        match (a.predicted_theta_rad, b.predicted_theta_rad) {
            (Some(x), Some(y)) => assert!((x - y).abs() <= 1e-9, "step {}: {x} vs {y}", a.step),
            (x, y) => assert_eq!(x.is_some(), y.is_some(), "step {}", a.step),
        }
        assert!((a.measured_theta_rad - b.measured_theta_rad).abs() <= 1e-9);
    }
}
