//! A short episode through the live backend against the sim bridge on loopback gives the same
//! motion as the simulated backend with the same seed: the same robot commands (the task's
//! bounds, then the robot's limits, are applied on the backend side), the same commanded and
//! measured grasp poses and the same contact, up to transport timing (the test waits for the
//! bridge to have executed each command before it compares).
//!
//! `membrane run --backend ros2` itself comes with the controller; this drives the `Robot`,
//! `DepthCamera` and `WrenchSensor` traits directly.

use membrane_app::ros2_sim::{BridgeWorld, bridge_devices};
use membrane_core::math::Pose3;
use membrane_core::{ActionBounds, DepthCamera, GripperAction, Robot, Side, WrenchSensor};
use membrane_ros2::backend::Ros2Backend;
use membrane_ros2::bridge::{self, BridgeRates};
use membrane_ros2::session::{SessionOptions, resolve};
use membrane_ros2::{KeyMode, Node, Ros2Config};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const PATIENCE: Duration = Duration::from_secs(60);
const SEED: u64 = 3;
/// The commands agree to rounding (1e-9); in contact the measured pose is an equilibrium that
/// the simulator solves to its tolerance from those commands (micrometres apart).
const MEASURED_TOL: f64 = 1e-5;

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + PATIENCE;
    while !f() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The drawing task's action box.
fn bounds() -> ActionBounds {
    let d = std::f64::consts::PI / 36.0;
    ActionBounds::new(
        GripperAction::new(0.010, 0.0, -0.005, -d),
        GripperAction::new(0.040, 0.020, 0.005, d),
    )
    .unwrap()
}

/// Forward and down onto the table (4 mm below the tool at the start), the last beyond the
/// bounds (clamped to dz 5 mm, dphi pi/36) and beyond the per-step limit of 5 mm.
fn actions() -> Vec<GripperAction> {
    vec![
        GripperAction::new(0.028, 0.003, 0.002, 0.0),
        GripperAction::new(0.028, 0.0, 0.002, 0.03),
        GripperAction::new(0.026, 0.002, 0.002, 0.0),
        GripperAction::new(0.026, 0.004, 0.009, -0.2),
    ]
}

/// Deadlines that a debug build's simulator (blocking the bridge while it computes an action)
/// cannot miss; a per-step limit that binds on the last action.
fn config() -> Ros2Config {
    let mut c = Ros2Config {
        domain: Some(21),
        ..Ros2Config::default()
    };
    let d = &mut c.deadlines;
    (
        d.depth_ms,
        d.camera_info_ms,
        d.wrench_ms,
        d.pose_ms,
        d.gripper_ms,
    ) = (30_000, 30_000, 30_000, 30_000, 30_000);
    d.down_after_s = 60.0;
    c.limits.max_step_m = 0.005;
    c.command.settle_timeout_s = 0.2;
    c
}

struct Step {
    command: Pose3,
    measured: Pose3,
    width_m: f64,
    env_force_n: f64,
}

fn close(a: &Pose3, b: &Pose3, tol: f64) -> bool {
    (a.translation.vector - b.translation.vector).norm() <= tol
        && a.rotation.angle_to(&b.rotation) <= tol
}

#[test]
fn an_episode_through_the_bridge_matches_the_simulated_backend() {
    let world = BridgeWorld {
        seed: SEED,
        ..BridgeWorld::default()
    };
    let limits = config().limits.robot_limits().unwrap();

    // The simulated backend, directly.
    let direct = world.build().unwrap();
    let mut robot = direct.backend().robot(limits);
    let start = direct.ground_truth().unwrap();
    let mut expected = Vec::new();
    for a in actions() {
        robot.execute(bounds().clamp(a)).unwrap();
        let g = direct.ground_truth().unwrap();
        expected.push(Step {
            command: g.x_world_grasp_command,
            measured: g.x_world_grasp,
            width_m: robot.gripper_width_m().unwrap(),
            env_force_n: g.env_force_world_n.norm(),
        });
    }
    assert!(
        expected.last().unwrap().env_force_n > 0.0,
        "the episode reaches the table"
    );

    // The same world behind the bridge, the live backend on the other side of loopback.
    let served = world.build().unwrap();
    assert_eq!(
        served.ground_truth().unwrap().x_world_grasp,
        start.x_world_grasp
    );
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let a = resolve(
        &Default::default(),
        None,
        &SessionOptions::peer(std::slice::from_ref(&endpoint), &[]),
    )
    .open()
    .unwrap();
    let b = resolve(
        &Default::default(),
        None,
        &SessionOptions::peer(&[], &[endpoint]),
    )
    .open()
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let bridge = {
        let (devices, stop) = (bridge_devices(&served).unwrap(), Arc::clone(&stop));
        let node = Node::new(a, 21, KeyMode::RmwZenoh, "/", "sim_bridge").unwrap();
        let rates = BridgeRates {
            camera_hz: 10.0,
            state_hz: 100.0,
        };
        std::thread::spawn(move || {
            bridge::run(&node, &config(), devices, rates, Some(PATIENCE), &stop)
        })
    };
    let node = Node::new(b, 21, KeyMode::RmwZenoh, "/", "membrane").unwrap();
    let backend = Ros2Backend::new(node, config()).unwrap();
    backend.wait_ready(PATIENCE).unwrap();
    let mut robot = backend.robot();
    assert_eq!(robot.limits(), limits);
    let mut left = backend.camera(Side::Left).unwrap();
    let mut ft = backend.wrench_sensor();
    let mut prev = start.x_world_grasp_command;
    for (i, (a, want)) in actions().into_iter().zip(&expected).enumerate() {
        robot.execute(bounds().clamp(a)).unwrap();
        // Transport timing: the bridge may still be computing the action.
        wait_until("the bridge executing the command", || {
            served.ground_truth().unwrap().x_world_grasp_command != prev
        });
        let g = served.ground_truth().unwrap();
        prev = g.x_world_grasp_command;
        assert!(
            close(&g.x_world_grasp_command, &want.command, 1e-9),
            "step {i}: commanded {:?} vs {:?}",
            g.x_world_grasp_command,
            want.command
        );
        assert!(
            close(&g.x_world_grasp, &want.measured, MEASURED_TOL),
            "step {i}: measured {:?} vs {:?}",
            g.x_world_grasp,
            want.measured
        );
        let force_err = (g.env_force_world_n.norm() - want.env_force_n).abs();
        assert!(
            force_err <= 1e-3 * (1.0 + want.env_force_n),
            "step {i}: contact force {} vs {} N",
            g.env_force_world_n.norm(),
            want.env_force_n
        );
        // The backend measures what the bridge's world reports.
        wait_until("the measured pose over ROS 2", || {
            robot
                .grasp_pose()
                .is_ok_and(|p| close(&p, &g.x_world_grasp, 1e-9))
        });
        wait_until("the measured width over ROS 2", || {
            robot
                .gripper_width_m()
                .is_ok_and(|w| (w - want.width_m).abs() < 1e-9)
        });
        let frame = left.capture().unwrap();
        assert_eq!((frame.width, frame.height), (224, 171));
        assert!(
            ft.read()
                .unwrap()
                .wrench
                .force_n
                .iter()
                .all(|f| f.is_finite())
        );
    }
    let health = backend.health();
    assert!(health.clamped_commands >= 1, "{health:?}");
    assert!(health.down.is_empty(), "{health:?}");
    stop.store(true, Ordering::Relaxed);
    let stats = bridge.join().unwrap().unwrap();
    assert_eq!(stats.commands, actions().len() as u64, "{stats:?}");
    assert_eq!(stats.device_errors, 0, "{stats:?}");
}
