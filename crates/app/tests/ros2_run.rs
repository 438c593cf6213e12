//! `membrane run --backend ros2` against `membrane ros2 sim-bridge --task` on loopback plays
//! the episode of `membrane run --backend sim` with the same seed, drawing and pivoting (the
//! same feeding, the same actions, every printed figure and the score alike), scored on the
//! bridge's ground truth; and a stream that stays down ends an episode with an error naming
//! it, the robot told to hold and the partial log saved. Every wait is bounded.

use membrane_app::ros2_rig::{RigOptions, connect_rig};
use membrane_app::ros2_sim::TaskBridge;
use membrane_control::run_loop::{Tap, run_on_rig};
use membrane_control::tools::resolve_tools;
use membrane_control::{ControllerConfig, EpisodeOptions, Method, Models, Runner, TaskName};
use membrane_core::clock::MonotonicClock;
use membrane_ros2::bridge::{self, BridgeRates};
use membrane_ros2::node::unix_time_ns;
use membrane_ros2::session::{SessionOptions, resolve};
use membrane_ros2::{KeyMode, Node, Ros2Config};
use membrane_sensors::record::McapReader;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Upper bound of each process and of each wait.
const PATIENCE: Duration = Duration::from_secs(300);
const SEED: u64 = 4;

fn membrane() -> Command {
    Command::new(env!("CARGO_BIN_EXE_membrane"))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn report(what: &str, out: &Output) -> String {
    format!(
        "{what}: {}\n--- stdout\n{}--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Runs `cmd` to its end, killed after [`PATIENCE`].
fn run_bounded(mut cmd: Command) -> Output {
    let child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    membrane_test_support::wait_bounded(child, PATIENCE)
}

/// Kills the bridge when the test ends, however it ends.
struct Bridge(Child);

impl Drop for Bridge {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Deadlines no debug build's simulator misses (the bridge publishes nothing while it
/// computes an action), limits that are the simulated backend's own (`RobotLimits::reach(1.0)`),
/// and a short settle time: the rig waits for the bridge's acknowledgement instead.
fn ros2_toml(domain: u32, deadline_ms: u64, down_after_s: f64) -> String {
    format!(
        "domain = {domain}\n\
         [deadlines]\n\
         depth_ms = {deadline_ms}\ncamera_info_ms = {deadline_ms}\nwrench_ms = {deadline_ms}\n\
         pose_ms = {deadline_ms}\ngripper_ms = {deadline_ms}\ndown_after_s = {down_after_s}\n\
         [command]\nsettle_timeout_s = 0.05\n\
         [limits]\n\
         workspace_min_m = [-1.0, -1.0, -1.0]\nworkspace_max_m = [1.0, 1.0, 1.0]\n\
         max_step_m = 1.0\nmax_step_rad = 3.141592653589793\n\
         width_min_m = 0.0\nwidth_max_m = 1.0\n"
    )
}

/// The shipped controller settings with fewer samples (a debug build plans in seconds).
fn controller_toml() -> String {
    let path = membrane_scene::assets_dir().join("config/controller.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("num_samples = 100"), "{}", path.display());
    text.replace("num_samples = 100", "num_samples = 16")
}

/// The actions `[width mm, dy mm, dz mm, dphi deg]` of the step lines, and the score line.
fn parse(stdout: &str) -> (Vec<[f64; 4]>, String) {
    let mut actions = Vec::new();
    for line in stdout.lines().filter(|l| l.starts_with("step ")) {
        let a = line.split("a [").nth(1).and_then(|r| r.split(']').next());
        let v: Vec<f64> = a
            .unwrap_or("")
            .split_whitespace()
            .filter_map(|t| t.parse().ok())
            .collect();
        assert_eq!(v.len(), 4, "{line}");
        actions.push([v[0], v[1], v[2], v[3]]);
    }
    let score = stdout
        .lines()
        .find(|l| l.starts_with("score: "))
        .unwrap_or("")
        .to_owned();
    (actions, score)
}

fn coverage(score: &str) -> f64 {
    score
        .strip_prefix("score: coverage ")
        .and_then(|r| r.split(',').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no coverage in {score:?}"))
}

#[test]
fn run_over_the_sim_bridge_plays_the_simulated_episode() {
    plays_the_simulated_episode("drawing", 23);
}

#[test]
fn a_pivoting_episode_over_the_sim_bridge_is_the_simulated_one() {
    plays_the_simulated_episode("pivoting", 24);
}

fn plays_the_simulated_episode(task: &str, domain: u32) {
    let dir = tempfile::tempdir().unwrap();
    let ros2 = dir.path().join("ros2.toml");
    std::fs::write(&ros2, ros2_toml(domain, 30_000, 60.0)).unwrap();
    let controller = dir.path().join("controller.toml");
    std::fs::write(&controller, controller_toml()).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let live_log = dir.path().join("live.mcap");
    let seed = SEED.to_string();
    let common = |cmd: &mut Command| {
        cmd.args(["--task", task, "--seed", &seed]);
    };

    let mut bridge = membrane();
    bridge.args(["ros2", "sim-bridge", "--listen", &endpoint]);
    bridge.args(["--ros2-config", ros2.to_str().unwrap()]);
    bridge.args([
        "--camera-hz",
        "20",
        "--state-hz",
        "100",
        "--duration",
        "600",
    ]);
    common(&mut bridge);
    let mut bridge = Bridge(
        bridge
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // The session line comes once the bridge's world is built and its session listens.
    let mut stderr = BufReader::new(bridge.0.stderr.take().unwrap());
    let mut seen = String::new();
    loop {
        let mut line = String::new();
        assert!(stderr.read_line(&mut line).unwrap() > 0, "bridge: {seen}");
        seen.push_str(&line);
        if line.starts_with("zenoh: ") {
            assert!(line.contains(&endpoint), "{line}");
            break;
        }
    }
    std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));

    let episode = |backend: &str| {
        let mut cmd = membrane();
        cmd.args(["run", "--backend", backend, "--max-actions", "2"]);
        cmd.args(["--config", controller.to_str().unwrap()]);
        common(&mut cmd);
        if backend == "ros2" {
            cmd.args(["--connect", &endpoint]);
            cmd.args(["--ros2-config", ros2.to_str().unwrap()]);
            cmd.args(["--record", live_log.to_str().unwrap()]);
        }
        run_bounded(cmd)
    };
    let live_from_ns = unix_time_ns();
    let live = episode("ros2");
    let live_to_ns = unix_time_ns();
    assert!(
        live.status.success(),
        "{}",
        report("run --backend ros2", &live)
    );
    // The live log is on the host clock throughout (the sensors' stamps and the records
    // without one alike), within the wall-clock span of the run.
    assert_on_one_clock(&live_log, live_from_ns, live_to_ns);
    let sim = episode("sim");
    assert!(
        sim.status.success(),
        "{}",
        report("run --backend sim", &sim)
    );
    let (live_stdout, sim_stdout) = (
        String::from_utf8_lossy(&live.stdout),
        String::from_utf8_lossy(&sim.stdout),
    );
    let both = format!("--- ros2\n{live_stdout}--- sim\n{sim_stdout}");
    assert!(
        live_stdout.contains("scored on the sim bridge's ground truth"),
        "{both}"
    );
    let live_stderr = String::from_utf8_lossy(&live.stderr);
    assert!(
        live_stderr.contains("a sim bridge answers") && !live_stderr.contains("warning"),
        "{}",
        report("run --backend ros2", &live)
    );
    let (live_actions, live_score) = parse(&live_stdout);
    let (sim_actions, sim_score) = parse(&sim_stdout);
    assert_eq!(live_actions.len(), sim_actions.len(), "{both}");
    assert!(!sim_actions.is_empty(), "{both}");
    // The same episode up to transport timing: the bridge's `k`-th frame and wrench after
    // each command are the simulated backend's `k`-th reads of that state (the noise is keyed
    // on the world's state), read in order, and poses cross the transport bit for bit
    // (docs/ros2.md).
    assert_eq!(live_actions, sim_actions, "{both}");
    // Every printed figure of the steps (cost, predicted and measured angle, force, action)
    // and of the score; only the clocks differ.
    let untimed = |stdout: &str| -> Vec<String> {
        stdout
            .lines()
            .filter(|l| l.starts_with("step ") || l.starts_with("score: "))
            .map(|l| {
                let l = l.split("  plan ").next().unwrap_or(l);
                l.rsplit_once(", ").map_or(l, |(head, _)| head).to_owned()
            })
            .collect()
    };
    assert_eq!(untimed(&live_stdout), untimed(&sim_stdout), "{both}");
    if task == "drawing" {
        for a in &sim_actions {
            assert!(
                (10.0..=40.0).contains(&a[0]) && (0.0..=20.0).contains(&a[1]),
                "{a:?}\n{both}"
            );
        }
        let c_live = coverage(&live_score);
        assert!((0.0..=1.0).contains(&c_live), "{both}");
    } else {
        assert!(live_score.starts_with("score: angle error "), "{both}");
    }
    let ended = |s: &str| {
        s.split("ended: ")
            .nth(1)
            .map(|r| r.split(',').next().map(str::to_owned))
    };
    assert_eq!(ended(&live_score), ended(&sim_score), "{both}");
    drop(bridge);
}

/// Every message of the log at `path` has its log and publish time within the wall-clock span
/// `[from_ns, to_ns]` of the episode that wrote it (one clock for the whole file).
fn assert_on_one_clock(path: &std::path::Path, from_ns: u64, to_ns: u64) {
    let mut n = 0;
    for m in McapReader::open(path).unwrap() {
        let m = m.unwrap();
        for (what, t) in [("log", m.log_time_ns), ("publish", m.publish_time_ns)] {
            assert!(
                (from_ns..=to_ns).contains(&t),
                "{} message {n}: {what} time {t} ns outside the episode's span {from_ns}..{to_ns} ns",
                m.channel.topic
            );
        }
        n += 1;
    }
    assert!(n > 0, "{}: no messages", path.display());
}

/// Two peers on loopback, the second connected to the first.
fn two_sessions() -> (zenoh::Session, zenoh::Session) {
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
    (a, b)
}

#[test]
fn a_stream_that_stays_down_ends_the_episode_with_its_log() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("episode.mcap");
    let config: Ros2Config = toml::from_str(&ros2_toml(24, 5_000, 1.0)).unwrap();
    let task = TaskName::Pivoting;
    let tool = resolve_tools("train", task.tool_kind()).unwrap().remove(0);
    let (devices, _oracle) = TaskBridge {
        task,
        tools: vec![tool.clone()],
        seed: SEED,
    }
    .build()
    .unwrap();
    // Before the bridge exists: every stamp of the episode is later.
    let started_unix_ns = unix_time_ns();
    let (a, b) = two_sessions();
    let stop = Arc::new(AtomicBool::new(false));
    let bridge = {
        let (stop, config) = (Arc::clone(&stop), config.clone());
        let node = Node::new(a, 24, KeyMode::RmwZenoh, "/", "sim_bridge").unwrap();
        std::thread::spawn(move || {
            let rates = BridgeRates {
                camera_hz: 20.0,
                state_hz: 100.0,
            };
            bridge::run(&node, &config, devices, rates, Some(PATIENCE), &stop)
        })
    };
    let node = Node::new(b, 24, KeyMode::RmwZenoh, "/", "membrane").unwrap();
    let tap = Arc::new(Mutex::new(Tap::default()));
    let mut r = connect_rig(node, config, task, tap.clone(), &RigOptions::default()).unwrap();
    assert!(r.truth.is_some(), "the bridge's ground truth");
    let models = Models::load(
        &membrane_control::default_models_dir(),
        task,
        &[Method::Jacobian],
    )
    .unwrap();
    let runner = Runner::new(
        task,
        models,
        ControllerConfig {
            num_samples: 16,
            ..ControllerConfig::load_default().unwrap()
        },
    );
    let options = EpisodeOptions {
        seed: SEED,
        record: Some(log.clone()),
        max_actions: Some(50),
        // A live backend: the sensors are on the host clock, and so is the rest of the log.
        log_clock: Some(Arc::new(MonotonicClock::new())),
    };
    // The bridge (every stream) stops after the first step.
    let mut steps = 0;
    let mut stopped_at = None;
    let started = Instant::now();
    let truth = r
        .truth
        .as_ref()
        .map(|t| t as &dyn membrane_control::run_loop::EpisodeTruth);
    let err = run_on_rig(
        &runner,
        &mut r.rig,
        truth,
        tap,
        &tool,
        Method::Jacobian,
        &options,
        &mut |_| {
            steps += 1;
            stop.store(true, Ordering::Relaxed);
            stopped_at.get_or_insert_with(Instant::now);
        },
    )
    .unwrap_err();
    let text = format!("{err:#}");
    if let Some(t) = stopped_at {
        // Deadline 5 s, down after 1 s more: the figure docs/ros2.md reports.
        eprintln!(
            "the episode ended {:.2} s after the bridge stopped: {text}",
            t.elapsed().as_secs_f64()
        );
    }
    assert!(started.elapsed() < PATIENCE);
    assert_eq!(steps, 1, "{text}");
    // Every stream stopped at once; the error names those past the down deadline when the
    // step looked (the cameras, at 30 Hz, can cross it a few milliseconds before the F/T
    // stream), and the F/T stream is down a moment later at the latest.
    assert!(text.contains("stream down"), "{text}");
    assert!(
        text.contains("/netft_data") || text.contains("/pico_flexx_left/image_depth"),
        "{text}"
    );
    let waited = Instant::now();
    let mut health = r.backend.health();
    while !health.down.iter().any(|t| t == "/netft_data")
        && waited.elapsed() < Duration::from_secs(2)
    {
        std::thread::sleep(Duration::from_millis(20));
        health = r.backend.health();
    }
    assert!(health.down.iter().any(|t| t == "/netft_data"), "{health:?}");
    assert!(
        health.holds >= 1,
        "the robot was not told to hold: {health:?}"
    );
    let ended_unix_ns = unix_time_ns();
    let stats = bridge.join().unwrap().unwrap();
    assert!(stats.feeder_requests >= 3, "{stats:?}");
    assert_on_one_clock(&log, started_unix_ns, ended_unix_ns);
    let mut counts = std::collections::BTreeMap::new();
    for m in McapReader::open(&log).unwrap() {
        *counts
            .entry(m.unwrap().channel.topic.clone())
            .or_insert(0usize) += 1;
    }
    assert_eq!(counts.get("/episode/info").copied(), Some(1), "{counts:?}");
    assert_eq!(
        counts.get("/controller/step").copied(),
        Some(1),
        "{counts:?}"
    );
    assert!(
        counts.get("/bubble_left/depth").copied().unwrap_or(0) >= 1,
        "{counts:?}"
    );
}
