//! `cargo xtask collect --backend ros2` against the simulated world of `membrane ros2
//! sim-bridge --task T` on loopback writes the file of `cargo xtask collect --backend sim` with
//! the same seed, message for message, but for the states' stamps (host time over ROS 2, the
//! world's clock in the simulator); and a ROS 2 collect killed with SIGKILL mid-block and
//! resumed writes that file too. Every wait is bounded.

use membrane_app::ros2_sim::TaskBridge;
use membrane_control::tools::resolve_tools;
use membrane_ros2::bridge::{self, BridgeRates};
use membrane_ros2::node::unix_time_ns;
use membrane_ros2::session::{SessionOptions, resolve};
use membrane_ros2::sim::TruthListener;
use membrane_ros2::{KeyMode, Node, Ros2Config};
use membrane_sensors::record::McapReader;
use membrane_sensors::record::dataset::{self, TransitionMsg};
use membrane_tasks::TaskName;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The tests of this file one at a time: a bridge's frames are read in order from a history
/// of 16 (`membrane_ros2::backend::DEPTH_HISTORY`), and a collection starved of CPU by
/// another test's bridge and simulator could fall that far behind (1.6 s at the bridge's
/// 10 Hz) and read other frames than the simulated backend.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// Upper bound of each process and of each wait.
const PATIENCE: Duration = Duration::from_secs(400);
const SEED: u64 = 3;
const SAMPLES: &str = "20";
const BLOCK: &str = "10";

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Deadlines no debug build's simulator misses (the bridge publishes nothing while it
/// computes an action), the simulated backend's own limits, a short settle time.
fn ros2_toml(domain: u32) -> String {
    ros2_toml_with(domain, 30_000, 60.0)
}

fn ros2_toml_with(domain: u32, deadline_ms: u64, down_after_s: f64) -> String {
    format!(
        "domain = {domain}\n\
         [deadlines]\n\
         depth_ms = {deadline_ms}\ncamera_info_ms = {deadline_ms}\nwrench_ms = {deadline_ms}\n\
         pose_ms = {deadline_ms}\ngripper_ms = {deadline_ms}\ndown_after_s = {down_after_s}\n\
         [command]\nsettle_timeout_s = 0.05\n\
         [limits]\n\
         workspace_min_m = [-1.0, -1.0, -1.0]\nworkspace_max_m = [1.0, 1.0, 1.0]\n\
         max_step_m = 1.0\nmax_step_rad = 3.141592653589793\n\
         width_min_m = 0.0\nwidth_max_m = 1.0\nmax_wrist_force_n = 1e9\n"
    )
}

/// The task's world served in this process on a listening session at `endpoint`.
struct Bridge {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Bridge {
    fn start(task: TaskName, tools: &str, endpoint: &str, config: &Ros2Config) -> Self {
        let tools = resolve_tools(tools, task.tool_kind()).unwrap();
        // The bridge's own seed does not matter: the collection asks for each block's world.
        let (devices, _oracle) = TaskBridge {
            task,
            tools,
            seed: 99,
        }
        .build()
        .unwrap();
        let session = resolve(
            &Default::default(),
            None,
            &SessionOptions::peer(&[endpoint.to_owned()], &[]),
        )
        .open()
        .unwrap();
        let node = Node::new(
            session,
            config.domain.unwrap(),
            KeyMode::RmwZenoh,
            "/",
            "sim_bridge",
        )
        .unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let (s, config) = (Arc::clone(&stop), config.clone());
        let thread = std::thread::spawn(move || {
            let rates = BridgeRates {
                camera_hz: 10.0,
                state_hz: 100.0,
            };
            let stats = bridge::run(&node, &config, devices, rates, Some(PATIENCE), &s).unwrap();
            eprintln!("bridge: {stats:?}");
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }

    /// Stops the bridge: every stream goes silent.
    fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The bridge's ground truth, read by a third session connected to it.
fn truth_listener(endpoint: &str, domain: u32) -> (Arc<Node>, TruthListener) {
    let session = resolve(
        &Default::default(),
        None,
        &SessionOptions::peer(&[], &[endpoint.to_owned()]),
    )
    .open()
    .unwrap();
    let node = Node::new(session, domain, KeyMode::RmwZenoh, "/", "watcher").unwrap();
    let truth = TruthListener::new(&node).unwrap();
    (node, truth)
}

/// Waits until the bridge has executed `n` more feeder requests than now (the collection is
/// inside a new block once it has asked for its world, released and fed).
fn wait_feeder_requests(truth: &TruthListener, n: u64) {
    let end = Instant::now() + PATIENCE;
    let base = loop {
        if let Some(t) = truth.latest() {
            break t.feeder_done;
        }
        assert!(Instant::now() < end, "no ground truth from the bridge");
        std::thread::sleep(Duration::from_millis(20));
    };
    while truth.latest().map_or(0, |t| t.feeder_done) < base + n {
        assert!(Instant::now() < end, "the collection made no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Blocks of a file read to its end; panics when the file is cut (not finished).
fn finished_blocks(path: &Path) -> usize {
    McapReader::open(path)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == dataset::BLOCK_END)
        .count()
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn xtask() -> Command {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
}

fn report(what: &str, out: &Output) -> String {
    format!(
        "{what}: {}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Runs `cmd` to its end, killed after [`PATIENCE`].
fn run_bounded(mut cmd: Command) -> Output {
    wait_bounded(
        cmd.stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

/// `cargo xtask collect` of `task` with `tools`, 20 samples in blocks of 10.
fn collect(task: &str, tools: &str, out: &Path) -> Command {
    let mut cmd = xtask();
    cmd.args(["collect", "--task", task, "--tools", tools, "--quiet"]);
    cmd.args([
        "--samples",
        SAMPLES,
        "--block-samples",
        BLOCK,
        "--threads",
        "1",
    ]);
    cmd.args(["--seed", &SEED.to_string(), "--out", out.to_str().unwrap()]);
    cmd
}

/// The simulated collection the ROS 2 one is compared with: its robot's force limit lifted out
/// of reach, as over ROS 2 (the bridge's arm has none; the backend's binds at other moments).
fn sim_collect(task: &str, tools: &str, out: &Path) -> Command {
    let mut cmd = collect(task, tools, out);
    cmd.args(["--max-force-n", "1e9"]);
    cmd
}

/// Over ROS 2, with a force limit the simulated backend does not have lifted out of reach (as
/// the TOML's deadlines and limits are).
fn over_ros2(cmd: &mut Command, endpoint: &str, config: &Path) {
    cmd.args([
        "--backend",
        "ros2",
        "--connect",
        endpoint,
        "--max-force-n",
        "1e9",
    ]);
    cmd.args(["--ros2-config", config.to_str().unwrap()]);
}

/// What is taken out of a transition before the exact comparison: the states' stamps
/// (`stamp_ns`, host time over ROS 2) and wrenches (`wrench_ft`, compared to [`WRENCH_TOL`]).
type Taken = ([u64; 2], [[f64; 6]; 2]);

/// Every message of a dataset file: topic, log time, publish time, data; a transition's data
/// with its stamps and wrenches taken out and returned beside it.
type Messages = Vec<(String, u64, u64, Vec<u8>, Option<Taken>)>;

/// How far a wrench over ROS 2 may lie from the simulated one (N, N m): the bias is
/// subtracted after the noise is added on the ROS 2 side (the bridge publishes the raw sensor)
/// and before it in the simulator, which rounds the last bits differently (1e-15 measured).
const WRENCH_TOL: f64 = 1e-12;

fn messages(path: &Path) -> Messages {
    // A killed run's file ends in a partial chunk: what comes before it.
    McapReader::open(path)
        .unwrap()
        .map_while(|m| m.ok())
        .map(|m| {
            let (data, stamps) = if m.channel.topic == dataset::TRANSITION {
                let mut t: TransitionMsg = serde_json::from_slice(&m.data).unwrap();
                let taken = (
                    [t.t.stamp_ns, t.t1.stamp_ns],
                    [t.t.wrench_ft, t.t1.wrench_ft],
                );
                t.t.stamp_ns = 0;
                t.t1.stamp_ns = 0;
                t.t.wrench_ft = [0.0; 6];
                t.t1.wrench_ft = [0.0; 6];
                (serde_json::to_vec(&t).unwrap(), Some(taken))
            } else {
                (m.data.clone(), None)
            };
            (
                m.channel.topic.clone(),
                m.log_time_ns,
                m.publish_time_ns,
                data,
                stamps,
            )
        })
        .collect()
}

/// The messages with the stamps left out.
fn unstamped(m: &Messages) -> Vec<(String, u64, u64, Vec<u8>)> {
    m.iter()
        .map(|(t, l, p, d, _)| (t.clone(), *l, *p, without_hidden(t, d)))
        .collect()
}

/// A ground-truth message without its labels' `hidden` mechanics state, which the simulated
/// backend records and the sim bridge's truth message does not carry (docs/formats.md); other
/// messages as they are.
fn without_hidden(topic: &str, data: &[u8]) -> Vec<u8> {
    if topic != dataset::GROUND_TRUTH {
        return data.to_vec();
    }
    let mut v: serde_json::Value = serde_json::from_slice(data).unwrap();
    for k in ["t", "t1"] {
        if let Some(label) = v.get_mut(k).and_then(|l| l.as_object_mut()) {
            label.remove("hidden");
        }
    }
    serde_json::to_vec(&v).unwrap()
}

/// The fields in which two JSON messages differ, `path: a != b`.
fn json_diff(a: &[u8], b: &[u8]) -> String {
    fn walk(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
        match (a, b) {
            (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
                for (k, v) in x {
                    match y.get(k) {
                        Some(w) => walk(&format!("{path}.{k}"), v, w, out),
                        None => out.push(format!("{path}.{k}: only in the first")),
                    }
                }
            }
            _ if a != b => {
                let t = |v: &serde_json::Value| v.to_string().chars().take(120).collect::<String>();
                out.push(format!("{path}: {} != {}", t(a), t(b)));
            }
            _ => {}
        }
    }
    let (a, b): (serde_json::Value, serde_json::Value) = (
        serde_json::from_slice(a).unwrap_or_default(),
        serde_json::from_slice(b).unwrap_or_default(),
    );
    let mut out = Vec::new();
    walk("", &a, &b, &mut out);
    out.join("\n  ")
}

fn count(m: &Messages, topic: &str) -> usize {
    m.iter().filter(|x| x.0 == topic).count()
}

/// The ROS 2 file equals the simulated one but for the states' stamps, which are host times
/// within `[from_ns, to_ns]`.
fn assert_same_but_stamps(ros2: &Messages, sim: &Messages, from_ns: u64, to_ns: u64) {
    assert_eq!(count(sim, dataset::TRANSITION), 20);
    assert_eq!(count(sim, dataset::GROUND_TRUTH), 20);
    assert_eq!(count(sim, dataset::BLOCK_END), 2);
    let trailers = |m: &Messages| -> Vec<String> {
        m.iter()
            .filter(|x| x.0 == dataset::BLOCK_END)
            .map(|x| String::from_utf8_lossy(&x.3).into_owned())
            .collect()
    };
    assert_eq!(
        trailers(ros2),
        trailers(sim),
        "the block trailers differ (ros2, then sim)"
    );
    for (i, (a, b)) in unstamped(ros2).iter().zip(unstamped(sim)).enumerate() {
        if *a != b {
            panic!("message {i} ({}) differs: {}", a.0, json_diff(&a.3, &b.3));
        }
    }
    let mut worst = 0.0f64;
    for (a, b) in ros2.iter().zip(sim) {
        let (Some((stamps, wa)), Some((_, wb))) = (&a.4, &b.4) else {
            continue;
        };
        for s in stamps {
            assert!(
                (from_ns..=to_ns).contains(s),
                "stamp {s} outside the run {from_ns}..{to_ns}"
            );
        }
        for (x, y) in wa.iter().flatten().zip(wb.iter().flatten()) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst <= WRENCH_TOL, "wrenches differ by up to {worst:e}");
    eprintln!("largest wrench difference {worst:e}");
}

fn the_ros2_collect_is_the_simulated_one(task: TaskName, tools: &str, domain: u32) {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let config_path = dir.path().join("ros2.toml");
    std::fs::write(&config_path, ros2_toml(domain)).unwrap();
    let config: Ros2Config = toml::from_str(&ros2_toml(domain)).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _bridge = Bridge::start(task, tools, &endpoint, &config);
    let (sim_file, ros2_file) = (dir.path().join("sim.mcap"), dir.path().join("ros2.mcap"));
    let name = task.as_str();
    let sim = run_bounded(sim_collect(name, tools, &sim_file));
    assert!(
        sim.status.success(),
        "{}",
        report("collect --backend sim", &sim)
    );
    let from_ns = unix_time_ns();
    let mut cmd = collect(name, tools, &ros2_file);
    over_ros2(&mut cmd, &endpoint, &config_path);
    let live = run_bounded(cmd);
    let to_ns = unix_time_ns();
    assert!(
        live.status.success(),
        "{}",
        report("collect --backend ros2", &live)
    );
    let stderr = String::from_utf8_lossy(&live.stderr);
    eprintln!("{}", report("collect --backend ros2", &live));
    assert!(stderr.contains("a sim bridge answers"), "{stderr}");
    let sim = messages(&sim_file);
    assert_same_but_stamps(&messages(&ros2_file), &sim, from_ns, to_ns);
    // The summary of either file is the same but for the timing fields.
    let summary = |p: &Path| -> serde_json::Value {
        let mut name = p.file_name().unwrap().to_os_string();
        name.push(".summary.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.with_file_name(name)).unwrap())
                .unwrap();
        for k in [
            "file",
            "wall_time_s",
            "cpu_time_s",
            "rate_samples_per_s",
            "threads",
        ] {
            v[k] = serde_json::Value::Null;
        }
        v
    };
    assert_eq!(summary(&ros2_file), summary(&sim_file));
    assert_eq!(summary(&sim_file)["ground_truth"], true);

    if task != TaskName::Pivoting {
        return;
    }
    // Killed (SIGKILL) while its second block runs, then resumed: the same file.
    let killed = dir.path().join("killed.mcap");
    let (_node, truth) = truth_listener(&endpoint, domain);
    let mut cmd = collect(name, tools, &killed);
    over_ros2(&mut cmd, &endpoint, &config_path);
    let from_ns = unix_time_ns();
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let end = Instant::now() + PATIENCE;
    while finished_blocks_so_far(&killed) < 1 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the collect ended before its kill"
        );
        assert!(Instant::now() < end, "no block written");
        std::thread::sleep(Duration::from_millis(100));
    }
    // Into the second block (its world asked for, the hand released and fed), then SIGKILL.
    wait_feeder_requests(&truth, 3);
    assert!(
        child.try_wait().unwrap().is_none(),
        "the collect ended before its kill"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    let before = messages(&killed);
    assert_eq!(
        count(&before, dataset::BLOCK_END),
        1,
        "killed after one block"
    );
    let mut cmd = collect(name, tools, &killed);
    over_ros2(&mut cmd, &endpoint, &config_path);
    cmd.arg("--resume");
    let resumed = run_bounded(cmd);
    let to_ns = unix_time_ns();
    assert!(
        resumed.status.success(),
        "{}",
        report("collect --resume", &resumed)
    );
    assert_same_but_stamps(&messages(&killed), &sim, from_ns, to_ns);
    // The first block is kept as it was written before the kill, stamps included.
    let after = messages(&killed);
    let first = before.len().min(
        after
            .iter()
            .position(|m| m.0 == dataset::BLOCK_END)
            .unwrap()
            + 1,
    );
    assert_eq!(after[..first], before[..first]);
}

/// Ctrl-C (SIGINT) and a stream down in the middle of the second block: each ends the run
/// non-zero with the robot told to hold, the file finished with the first block only; a
/// resume against a fresh bridge then writes the simulated file.
#[test]
fn ctrl_c_and_a_stream_down_end_the_run_keeping_what_was_written() {
    let _serial = serial();
    let (task, tools, domain) = (TaskName::Pivoting, "brush,spatula_wood", 33);
    let dir = tempfile::tempdir().unwrap();
    let config_path = dir.path().join("ros2.toml");
    // Streams down 1 s after a 5 s deadline (a debug build's simulator computes an action
    // well within it).
    std::fs::write(&config_path, ros2_toml_with(domain, 5_000, 1.0)).unwrap();
    let config: Ros2Config = toml::from_str(&ros2_toml_with(domain, 5_000, 1.0)).unwrap();
    let name = task.as_str();
    let (sim_file, file) = (dir.path().join("sim.mcap"), dir.path().join("live.mcap"));
    let sim = run_bounded(sim_collect(name, tools, &sim_file));
    assert!(
        sim.status.success(),
        "{}",
        report("collect --backend sim", &sim)
    );
    let sim = messages(&sim_file);

    // Ctrl-C once the second block has begun.
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let bridge = Bridge::start(task, tools, &endpoint, &config);
    let (_node, truth) = truth_listener(&endpoint, domain);
    let mut cmd = collect(name, tools, &file);
    over_ros2(&mut cmd, &endpoint, &config_path);
    let child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let end = Instant::now() + PATIENCE;
    while finished_blocks_so_far(&file) < 1 {
        assert!(Instant::now() < end, "no block written");
        std::thread::sleep(Duration::from_millis(50));
    }
    wait_feeder_requests(&truth, 3);
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = wait_bounded(child);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("interrupted (Ctrl-C)") && stderr.contains("the robot holds"),
        "{stderr}"
    );
    assert!(stderr.contains("resume with --resume"), "{stderr}");
    assert_eq!(finished_blocks(&file), 1, "{stderr}");

    // Resumed, and the bridge (every stream) stops inside the second block.
    let mut cmd = collect(name, tools, &file);
    over_ros2(&mut cmd, &endpoint, &config_path);
    cmd.arg("--resume");
    let child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_feeder_requests(&truth, 3);
    bridge.stop();
    let out = wait_bounded(child);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("stream down") && stderr.contains("the robot holds"),
        "{stderr}"
    );
    assert_eq!(finished_blocks(&file), 1, "{stderr}");
    let kept = unstamped(&messages(&file));
    assert!(
        kept == unstamped(&sim)[..kept.len()],
        "the first block is not the simulated one"
    );

    // A fresh bridge: the resumed file is the simulated one.
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _bridge = Bridge::start(task, tools, &endpoint, &config);
    let from_ns = 0;
    let mut cmd = collect(name, tools, &file);
    over_ros2(&mut cmd, &endpoint, &config_path);
    cmd.arg("--resume");
    let resumed = run_bounded(cmd);
    assert!(
        resumed.status.success(),
        "{}",
        report("collect --resume", &resumed)
    );
    assert_same_but_stamps(&messages(&file), &sim, from_ns, unix_time_ns());
}

/// Blocks in a file being written (what is readable of it so far).
fn finished_blocks_so_far(path: &Path) -> usize {
    let Ok(reader) = McapReader::open(path) else {
        return 0;
    };
    reader
        .map_while(|m| m.ok())
        .filter(|m| m.channel.topic == dataset::BLOCK_END)
        .count()
}

/// Waits for a child to end, killed after [`PATIENCE`]; its stderr.
fn wait_bounded(child: std::process::Child) -> Output {
    membrane_test_support::wait_bounded(child, PATIENCE)
}

#[test]
fn a_drawing_collect_over_the_sim_bridge_is_the_simulated_one() {
    the_ros2_collect_is_the_simulated_one(TaskName::Drawing, "hex_marker,sharpie_fine", 31);
}

#[test]
fn a_pivoting_collect_over_the_sim_bridge_is_the_simulated_one_and_resumes_after_sigkill() {
    the_ros2_collect_is_the_simulated_one(TaskName::Pivoting, "brush,spatula_wood", 32);
}

/// The summary beside a dataset file.
fn summary_of(path: &Path) -> serde_json::Value {
    let mut name = path.file_name().unwrap().to_os_string();
    name.push(".summary.json");
    serde_json::from_str(&std::fs::read_to_string(path.with_file_name(name)).unwrap()).unwrap()
}

#[test]
fn the_force_limit_ends_a_sequence_unrecorded_and_the_collect_goes_on() {
    let _serial = serial();
    let (task, tools, domain) = (TaskName::Pivoting, "brush,spatula_wood", 34);
    let dir = tempfile::tempdir().unwrap();
    let config_path = dir.path().join("ros2.toml");
    std::fs::write(&config_path, ros2_toml(domain)).unwrap();
    let config: Ros2Config = toml::from_str(&ros2_toml(domain)).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _bridge = Bridge::start(task, tools, &endpoint, &config);
    // Pivoting presses the tool into the table: 30 N on the biased wrist stops a few of the
    // run's sequences (the simulated backend, without a limit, records them all).
    let limit = 30.0;
    let ros2_file = dir.path().join("ros2.mcap");
    let mut cmd = collect(task.as_str(), tools, &ros2_file);
    cmd.args([
        "--backend",
        "ros2",
        "--connect",
        &endpoint,
        "--max-force-n",
        &format!("{limit}"),
        "--ros2-config",
        config_path.to_str().unwrap(),
    ]);
    let live = run_bounded(cmd);
    assert!(
        live.status.success(),
        "{}",
        report("collect --backend ros2", &live)
    );
    // Each sequence that pressed harder was discarded (an execution failure: the robot held),
    // and the run filled its blocks with others.
    let summary = summary_of(&ros2_file);
    assert_eq!(
        count(&messages(&ros2_file), dataset::TRANSITION),
        SAMPLES.parse::<usize>().unwrap()
    );
    assert!(
        summary["discarded"]["execution_failed"]
            .as_u64()
            .unwrap_or(0)
            >= 1,
        "{summary}"
    );
}

#[test]
fn a_command_the_robot_limits_change_ends_the_sequence_unrecorded() {
    let _serial = serial();
    let (task, tools, domain) = (TaskName::Pivoting, "brush,spatula_wood", 35);
    let dir = tempfile::tempdir().unwrap();
    // Steps of at most 0.1 mm: every pivoting action is clamped by the robot's limits.
    let toml_text = ros2_toml(domain).replace("max_step_m = 1.0", "max_step_m = 0.0001");
    assert_ne!(toml_text, ros2_toml(domain));
    let config_path = dir.path().join("ros2.toml");
    std::fs::write(&config_path, &toml_text).unwrap();
    let config: Ros2Config = toml::from_str(&toml_text).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let _bridge = Bridge::start(task, tools, &endpoint, &config);
    let out = dir.path().join("ros2.mcap");
    let mut cmd = collect(task.as_str(), tools, &out);
    over_ros2(&mut cmd, &endpoint, &config_path);
    let live = run_bounded(cmd);
    let stderr = String::from_utf8_lossy(&live.stderr);
    // No sequence completes: each ends unrecorded, and the block gives up naming why.
    assert!(
        !live.status.success(),
        "{}",
        report("collect --backend ros2", &live)
    );
    assert!(
        stderr.contains("sequences in a row were discarded")
            && stderr.contains("the robot's limits changed the command"),
        "{stderr}"
    );
    assert_eq!(finished_blocks(&out), 0);
}
