//! Closed-loop episodes on the simulated backend: the outcome of each task, the episode log,
//! and a sensor dropout mid-episode (the robot holds, the partial log stays readable, the
//! error names the cause).

use membrane_control::controller::ControllerConfig;
use membrane_control::run_loop::{Tap, TapCamera, TapWrench, run_on_rig};
use membrane_control::sim_rig::build_parts;
use membrane_control::tools::resolve_tools;
use membrane_control::{EpisodeOptions, Method, Models, Runner, TaskName};
use membrane_core::{CameraInfo, DepthCamera, DepthFrame, Robot, Side};
use membrane_scene::{GripperModel, ToolKind};
use membrane_sensors::record::McapReader;
use membrane_tasks::pivoting::PivotingTask;
use membrane_tasks::rig::SensorRig;
use membrane_tasks::task::Task;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

fn small_config() -> ControllerConfig {
    ControllerConfig {
        num_samples: 16,
        ..ControllerConfig::load_default().unwrap()
    }
}

/// A runner of `task` with the shipped models of `method` and the small config.
fn small_runner(task: TaskName, method: Method) -> Runner {
    let models = Models::load(&membrane_control::default_models_dir(), task, &[method]).unwrap();
    Runner::new(task, models, small_config())
}

fn topics(path: &std::path::Path) -> BTreeMap<String, usize> {
    let mut counts = BTreeMap::new();
    for m in McapReader::open(path).unwrap() {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
    }
    counts
}

#[test]
fn a_pivoting_episode_scores_and_logs_every_channel() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("episode.mcap");
    let runner = small_runner(TaskName::Pivoting, Method::Jacobian);
    let tool = resolve_tools("train", ToolKind::Pivot).unwrap().remove(0);
    let mut lines = 0;
    let out = runner
        .run(
            &tool,
            Method::Jacobian,
            &EpisodeOptions {
                seed: 3,
                record: Some(log.clone()),
                max_actions: Some(3),
                log_clock: None,
            },
            &mut |_| lines += 1,
        )
        .unwrap();
    assert!(
        out.actions >= 1 && out.actions <= 3,
        "{} actions",
        out.actions
    );
    assert_eq!(lines, out.actions);
    assert_eq!(out.steps.len(), out.actions);
    let p = out.pivoting.unwrap();
    // The score is the angle from the last stable estimate to the goal, the short way round.
    let d = p.goal_rad - p.achieved_rad;
    let expected_deg = d.sin().atan2(d.cos()).abs().to_degrees();
    assert!(
        (out.score - expected_deg).abs() < 1e-9,
        "score {} deg, goal {} rad, achieved {} rad",
        out.score,
        p.goal_rad,
        p.achieved_rad
    );
    for s in &out.steps {
        assert!(s.times.total_s > 0.0 && s.cost.is_finite());
        assert!(s.predicted_theta_rad.is_some());
    }
    let counts = topics(&log);
    for t in [
        "/bubble_left/depth",
        "/bubble_right/depth",
        "/bubble_left/camera_info",
        "/wrist_ft/wrench",
        "/tf",
        "/gripper/state",
        "/action",
        "/ground_truth/tool_pose",
        "/episode/info",
        "/controller/step",
    ] {
        assert!(
            counts.get(t).copied().unwrap_or(0) >= 1,
            "no {t} in the log: {counts:?}"
        );
    }
    assert_eq!(counts["/action"], out.actions);
    assert_eq!(counts["/controller/step"], out.actions);

    // Same seed, same episode.
    let again = runner
        .run(
            &tool,
            Method::Jacobian,
            &EpisodeOptions {
                seed: 3,
                record: None,
                max_actions: Some(3),
                log_clock: None,
            },
            &mut |_| {},
        )
        .unwrap();
    assert_eq!(again.score, out.score);
    assert_eq!(
        again.steps.iter().map(|s| s.action).collect::<Vec<_>>(),
        out.steps.iter().map(|s| s.action).collect::<Vec<_>>()
    );
}

#[test]
fn a_drawing_episode_leaves_ink_and_scores_it() {
    let runner = small_runner(TaskName::Drawing, Method::PseudoRandom);
    let tool = resolve_tools("train", ToolKind::Marker).unwrap().remove(0);
    let out = runner
        .run(
            &tool,
            Method::PseudoRandom,
            &EpisodeOptions {
                seed: 1,
                record: None,
                max_actions: Some(4),
                log_clock: None,
            },
            &mut |_| {},
        )
        .unwrap();
    let d = out.drawing.as_ref().unwrap();
    assert_eq!(out.actions, 4);
    assert!((0.0..=1.0).contains(&out.score));
    assert_eq!(d.tip_board_m.len(), 4);
    assert_eq!(d.ink.data.len(), d.desired.data.len());
    assert!(d.desired.count() > 0);
    // The pseudo-random policy moves forward along the line.
    assert!(out.steps.iter().all(|s| s.action[1] >= 0.0));
    assert!(d.tip_board_m[3][0] > d.tip_board_m[0][0]);
}

/// Table 1's bottom row at a small size: on fixed seeds (three 40-action drawing episodes of
/// the first train marker, the shipped models and controller settings), the pseudo-random
/// policy draws less of the line than the learned membrane dynamics. (Measured with the
/// release build: 0.53 against 0.22 mean coverage; the full protocol is in docs/results.md.)
#[test]
fn pseudo_random_draws_less_of_the_line_than_the_learned_model() {
    let tool = resolve_tools("train", ToolKind::Marker).unwrap().remove(0);
    let config = ControllerConfig::load_default().unwrap();
    let mean_coverage = |method: Method| {
        let models = Models::load(
            &membrane_control::default_models_dir(),
            TaskName::Drawing,
            &[method],
        )
        .unwrap();
        let runner = Runner::new(TaskName::Drawing, models, config);
        let scores: Vec<f64> = (0..3)
            .map(|seed| {
                let options = EpisodeOptions {
                    seed,
                    record: None,
                    max_actions: Some(40),
                    log_clock: None,
                };
                runner
                    .run(&tool, method, &options, &mut |_| {})
                    .unwrap()
                    .score
            })
            .collect();
        assert!(scores.iter().all(|s| (0.0..=1.0).contains(s)), "{scores:?}");
        scores.iter().sum::<f64>() / scores.len() as f64
    };
    let learned = mean_coverage(Method::BubbleDynamics);
    let random = mean_coverage(Method::PseudoRandom);
    assert!(
        random + 0.05 < learned,
        "pseudo-random {random:.3} is not below bubble dynamics {learned:.3}"
    );
}

#[test]
fn tools_of_the_wrong_kind_and_unknown_methods_are_refused() {
    let runner = small_runner(TaskName::Drawing, Method::PseudoRandom);
    let pivot = resolve_tools("train", ToolKind::Pivot).unwrap().remove(0);
    let err = runner
        .run(
            &pivot,
            Method::PseudoRandom,
            &EpisodeOptions::default(),
            &mut |_| {},
        )
        .unwrap_err();
    assert!(format!("{err:#}").contains("needs Marker tools"), "{err:#}");
    assert!(
        Method::parse("ours")
            .unwrap_err()
            .to_string()
            .contains("bubble-dynamics")
    );
    let err = Models::load(
        std::path::Path::new("/nonexistent"),
        TaskName::Drawing,
        &[Method::BubbleDynamics],
    )
    .unwrap_err();
    assert!(
        format!("{err:#}").contains("/nonexistent/latent.safetensors"),
        "{err:#}"
    );
}

/// A camera that fails once it has delivered `after` frames.
struct Failing<C> {
    inner: C,
    left: Arc<AtomicUsize>,
}

impl<C: DepthCamera> DepthCamera for Failing<C> {
    fn camera_info(&self) -> &CameraInfo {
        self.inner.camera_info()
    }

    fn capture(&mut self) -> membrane_core::Result<DepthFrame> {
        if self.left.fetch_sub(1, Ordering::SeqCst) == 0 {
            self.left.store(0, Ordering::SeqCst);
            return Err(membrane_core::Error::Timeout {
                device: "bubble_left".into(),
                waiting_for: "depth frame".into(),
                after_ms: 500,
            });
        }
        self.inner.capture()
    }
}

/// A robot that counts `hold` calls.
struct Counting<R> {
    inner: R,
    holds: Arc<AtomicUsize>,
}

impl<R: Robot> Robot for Counting<R> {
    fn grasp_pose(&mut self) -> membrane_core::Result<membrane_core::math::Pose3> {
        self.inner.grasp_pose()
    }
    fn gripper_width_m(&mut self) -> membrane_core::Result<f64> {
        self.inner.gripper_width_m()
    }
    fn limits(&self) -> membrane_core::RobotLimits {
        self.inner.limits()
    }
    fn execute(
        &mut self,
        action: membrane_core::BoundedAction,
    ) -> membrane_core::Result<membrane_core::StepReport> {
        self.inner.execute(action)
    }
    fn move_to(&mut self, x: membrane_core::math::Pose3) -> membrane_core::Result<()> {
        self.inner.move_to(x)
    }
    fn set_width(&mut self, w: f64) -> membrane_core::Result<()> {
        self.inner.set_width(w)
    }
    fn hold(&mut self) -> membrane_core::Result<()> {
        self.holds.fetch_add(1, Ordering::SeqCst);
        self.inner.hold()
    }
}

#[test]
fn a_camera_dropout_mid_episode_holds_the_robot_and_keeps_the_partial_log() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("partial.mcap");
    let runner = small_runner(TaskName::Pivoting, Method::Jacobian);
    let tool = resolve_tools("train", ToolKind::Pivot).unwrap().remove(0);
    let task = PivotingTask::load_default().unwrap();
    let gripper = GripperModel::load_default().unwrap();
    let (parts, oracle) = build_parts(task.surface(), &gripper, 5).unwrap();
    let tap = Arc::new(Mutex::new(Tap::default()));
    // References (2 frames), the free-air observation, the placed observation, the press
    // steps (at most 12): the left camera fails within the first actions.
    let left = Arc::new(AtomicUsize::new(17));
    let holds = Arc::new(AtomicUsize::new(0));
    let [l, r] = parts.cameras;
    let mut rig = SensorRig::new(
        [
            TapCamera::new(
                Failing {
                    inner: l,
                    left: left.clone(),
                },
                Side::Left,
                tap.clone(),
            ),
            TapCamera::new(
                Failing {
                    inner: r,
                    left: Arc::new(AtomicUsize::new(usize::MAX)),
                },
                Side::Right,
                tap.clone(),
            ),
        ],
        TapWrench::new(parts.wrench, tap.clone()),
        Counting {
            inner: parts.robot,
            holds: holds.clone(),
        },
        parts.feeder,
        task.action_bounds(),
    );
    let options = EpisodeOptions {
        seed: 5,
        record: Some(log.clone()),
        max_actions: Some(200),
        log_clock: None,
    };
    let err = run_on_rig(
        &runner,
        &mut rig,
        Some(&oracle),
        tap,
        &tool,
        Method::Jacobian,
        &options,
        &mut |_| {},
    )
    .unwrap_err();
    let text = format!("{err:#}");
    assert!(text.contains("bubble_left: no depth frame"), "{text}");
    assert!(
        holds.load(Ordering::SeqCst) >= 1,
        "the robot was not told to hold"
    );
    let counts = topics(&log);
    assert!(
        counts.get("/episode/info").copied() == Some(1),
        "{counts:?}"
    );
    assert!(
        counts.get("/bubble_left/depth").copied().unwrap_or(0) >= 1,
        "{counts:?}"
    );
}

#[test]
fn the_predicted_warm_start_follows_a_flat_handle_the_membranes_cannot_see_turn() {
    // spatula_wood, evaluation seed 101, trial 0 (`cargo xtask eval-pivoting --seed 101`), the
    // shipped models and settings. The handle's 22 mm face is wider than the membrane's patch,
    // so a turn within its own plane leaves the imprint as it was. Warm-started from the
    // previous estimate, the registration stays there and the estimate ends the two actions
    // 73 deg off the truth; warm-started from the angle the planner predicted, it reads the
    // turn (1.2 deg). (Pins the shipped models: after a retraining, find such a trial again,
    // docs/control.md "The predicted warm start".)
    const SEED: u64 = 5346481983129887020;
    let tool = resolve_tools("spatula_wood", ToolKind::Pivot)
        .unwrap()
        .remove(0);
    let shipped = ControllerConfig::load_default().unwrap();
    assert!(shipped.for_task(TaskName::Pivoting).predicted_warm_start);
    assert!(!shipped.for_task(TaskName::Drawing).predicted_warm_start);
    let mut previous = shipped;
    previous.tasks.pivoting = Some(membrane_control::controller::ControllerOverride {
        predicted_warm_start: Some(false),
        ..shipped.tasks.pivoting.unwrap()
    });
    let worst_deg = |config: ControllerConfig| {
        let method = Method::BubbleDynamics;
        let models = Models::load(
            &membrane_control::default_models_dir(),
            TaskName::Pivoting,
            &[method],
        )
        .unwrap();
        let out = Runner::new(TaskName::Pivoting, models, config)
            .run(
                &tool,
                method,
                &EpisodeOptions {
                    seed: SEED,
                    record: None,
                    max_actions: Some(2),
                    log_clock: None,
                },
                &mut |_| {},
            )
            .unwrap();
        out.steps
            .iter()
            .map(|s| {
                let d = s.measured_theta_rad - s.true_theta_rad.unwrap();
                d.sin().atan2(d.cos()).abs().to_degrees()
            })
            .fold(0.0, f64::max)
    };
    let (with, without) = (worst_deg(shipped), worst_deg(previous));
    assert!(
        with < 5.0,
        "predicted warm start: {with:.1} deg off the truth"
    );
    assert!(without > 45.0, "previous warm start: {without:.1} deg off");
}
