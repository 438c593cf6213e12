//! `membrane ros2 ...`: the live ROS 2 backend's commands (`topics`, `record`, `sim-bridge`).
//! The protocol, topics and options are described in `docs/ros2.md`.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use membrane_core::Side;
use membrane_core::{DepthCamera, WrenchSensor};
use membrane_output::outln;
use membrane_ros2::backend::Ros2Backend;
use membrane_ros2::bridge::{self, BridgeRates};
use membrane_ros2::keyexpr::{self, KeyMode};
use membrane_ros2::liveliness::{ADMIN_SPACE, Entity, EntityKind};
use membrane_sensors::record::{Recorder, RecorderOptions, topics};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Arguments of `membrane ros2`.
#[derive(Debug, Args)]
pub struct Ros2Args {
    #[command(subcommand)]
    command: Ros2Command,
}

#[derive(Debug, Subcommand)]
enum Ros2Command {
    /// List what is live on the Zenoh network: topics, types, publishers, subscribers, rates.
    Topics(TopicsArgs),
    /// Read every configured stream for a few seconds and report rates, stamps, camera
    /// models, the F/T bias and the robot's pose and width; exits non-zero naming the faults.
    Check(crate::ros2_check::CheckArgs),
    /// Record the configured live topics into an MCAP dataset file.
    Record(RecordArgs),
    /// Publish the simulated world on the backend's topics and obey its commands.
    SimBridge(SimBridgeArgs),
}

pub use membrane_app::connect::ConnectArgs;

#[derive(Debug, Args)]
struct TopicsArgs {
    #[command(flatten)]
    connect: ConnectArgs,
    /// Listen this many seconds (also stops on Ctrl-C; default 2).
    #[arg(long)]
    duration: Option<f64>,
}

#[derive(Debug, Args)]
struct RecordArgs {
    #[command(flatten)]
    connect: ConnectArgs,
    /// Stop after this many seconds (also on Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Output MCAP file.
    #[arg(long)]
    out: PathBuf,
    /// A configured topic that may stay silent for the whole recording (repeatable); without
    /// it, a configured stream that delivered nothing fails the command (after the file is
    /// written with what the other streams delivered).
    #[arg(long, value_name = "TOPIC")]
    allow_missing: Vec<String>,
}

#[derive(Debug, Args)]
struct SimBridgeArgs {
    #[command(flatten)]
    connect: ConnectArgs,
    /// Stop after this many seconds (also on Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Serve the world of this task's episode (the task's surface, the hand empty, the tool
    /// fed by the episode over /membrane/sim/feeder), as `membrane run --backend sim` builds
    /// it with the same --seed; without it, a tool grasped above the table.
    #[arg(long)]
    task: Option<membrane_tasks::TaskName>,
    /// Simulator preset (soft-bubble, gelslim; without --task only: a task's world is the
    /// simulated backend's, soft-bubble).
    #[arg(long, default_value = "soft-bubble")]
    preset: String,
    /// The tool: with --task as `cargo xtask collect --tools` spells it (default `train`; the
    /// feeder feeds any of them, the episode of `membrane run` is the first one's), else a
    /// catalogue name (default bullet_marker).
    #[arg(long)]
    tool: Option<String>,
    /// Seed of the simulator (with --task: the episode's seed, as `membrane run --seed`).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Depth frames per second per camera.
    #[arg(long, default_value_t = 45.0)]
    camera_hz: f64,
    /// Wrench and robot-state samples per second.
    #[arg(long, default_value_t = 500.0)]
    state_hz: f64,
}

/// The end of a `--duration`.
fn deadline(duration: Option<f64>) -> Result<Option<Instant>> {
    match duration {
        None => Ok(None),
        Some(s) if s.is_finite() && s >= 0.0 => {
            Ok(Some(Instant::now() + Duration::from_secs_f64(s)))
        }
        Some(s) => bail!("--duration {s} must be a non-negative number of seconds"),
    }
}

/// Set by Ctrl-C.
fn interrupt_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    ctrlc::set_handler(move || s.store(true, Ordering::Relaxed))
        .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

fn running(stop: &AtomicBool, deadline: Option<Instant>) -> bool {
    !stop.load(Ordering::Relaxed) && deadline.is_none_or(|d| Instant::now() < d)
}

/// Runs a `membrane ros2` command.
pub fn run(args: &Ros2Args) -> Result<()> {
    match &args.command {
        Ros2Command::Topics(a) => topics_cmd(a),
        Ros2Command::Check(a) => crate::ros2_check::check_cmd(a),
        Ros2Command::Record(a) => record_cmd(a),
        Ros2Command::SimBridge(a) => sim_bridge_cmd(a),
    }
}

#[derive(Default)]
struct TopicRow {
    types: std::collections::BTreeSet<String>,
    publishers: usize,
    subscribers: usize,
    samples: u64,
}

fn topics_cmd(args: &TopicsArgs) -> Result<()> {
    let c = args.connect.open("membrane_topics")?;
    let seconds = args.duration.unwrap_or(2.0);
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--duration {seconds} must be positive");
    }
    let domain = c.node.domain();
    let session = c.node.session();
    let counts: Arc<Mutex<BTreeMap<String, (String, u64)>>> = Arc::default();
    let k = Arc::clone(&counts);
    let mode = c.node.key_mode();
    let data_key = match mode {
        KeyMode::RmwZenoh => format!("{domain}/**"),
        KeyMode::Ros2Dds => "**".to_owned(),
    };
    let _sub = session
        .declare_subscriber(data_key.clone())
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let (topic, ty) = match keyexpr::parse_topic_key(key) {
                Some(t) => (t.topic, t.ros_type),
                None => (format!("/{key}"), "?".to_owned()),
            };
            let mut m = k.lock().unwrap_or_else(|e| e.into_inner());
            let e = m.entry(topic).or_insert((ty, 0));
            e.1 += 1;
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to {data_key}: {e}"))?;
    let stop = interrupt_flag()?;
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    while running(&stop, Some(end)) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let elapsed = start.elapsed().as_secs_f64();
    let mut rows: BTreeMap<String, TopicRow> = BTreeMap::new();
    if mode == KeyMode::RmwZenoh {
        let token_key = format!("{ADMIN_SPACE}/{domain}/**");
        let replies = session
            .liveliness()
            .get(token_key.clone())
            .timeout(Duration::from_secs(2))
            .wait()
            .map_err(|e| anyhow::anyhow!("querying {token_key}: {e}"))?;
        for reply in replies.iter() {
            let Ok(sample) = reply.into_result() else {
                continue;
            };
            let Ok(entity) = Entity::parse(sample.key_expr().as_str()) else {
                continue;
            };
            if entity.node_name == c.node.name() {
                continue;
            }
            if let Some(t) = entity.topic {
                let row = rows.entry(t.name).or_default();
                row.types.insert(t.ros_type);
                match entity.kind {
                    EntityKind::Publisher => row.publishers += 1,
                    EntityKind::Subscription => row.subscribers += 1,
                    _ => {}
                }
            }
        }
    }
    for (topic, (ty, n)) in counts.lock().unwrap_or_else(|e| e.into_inner()).iter() {
        let row = rows.entry(topic.clone()).or_default();
        row.types.insert(ty.clone());
        row.samples = *n;
    }
    outln!(
        "{:<48} {:<38} {:>4} {:>4} {:>9}",
        "topic",
        "type",
        "pub",
        "sub",
        "rate_hz"
    );
    for (topic, row) in &rows {
        let types: Vec<&str> = row
            .types
            .iter()
            .map(String::as_str)
            .filter(|t| *t != "?")
            .collect();
        outln!(
            "{:<48} {:<38} {:>4} {:>4} {:>9.1}",
            topic,
            if types.is_empty() {
                "?".to_owned()
            } else {
                types.join(",")
            },
            row.publishers,
            row.subscribers,
            row.samples as f64 / elapsed
        );
    }
    Ok(())
}

enum Rec {
    Frame(Side, membrane_core::DepthFrame),
    Wrench(membrane_core::WrenchSample),
    Pose(u64, membrane_core::math::Pose3),
}

fn record_cmd(args: &RecordArgs) -> Result<()> {
    let c = args.connect.open("membrane_record")?;
    let deadline = deadline(args.duration)?;
    let stop = interrupt_flag()?;
    let backend = Arc::new(Ros2Backend::new(Arc::clone(&c.node), c.config.clone())?);
    let configured: Vec<String> = backend
        .health()
        .streams
        .into_iter()
        .map(|s| s.topic)
        .collect();
    if let Some(t) = args
        .allow_missing
        .iter()
        .find(|t| !configured.iter().any(|c| c == *t))
    {
        bail!(
            "--allow-missing {t}: not a configured stream (configured: {})",
            configured.join(", ")
        );
    }
    let mut rec = Recorder::create(&args.out, RecorderOptions::default())
        .with_context(|| format!("creating {}", args.out.display()))?;
    let (tx, rx) = mpsc::sync_channel::<Rec>(256);
    let mut threads = Vec::new();
    for side in Side::BOTH {
        let name = side.name();
        let mut cam = match backend.camera(side) {
            Ok(cam) => cam,
            Err(e) => {
                eprintln!("record: {name} camera skipped: {e}");
                continue;
            }
        };
        rec.camera_info(
            &topics::bubble_camera_info(side),
            membrane_ros2::node::unix_time_ns(),
            cam.camera_info(),
        )?;
        let (tx, stop) = (tx.clone(), Arc::clone(&stop));
        threads.push(std::thread::spawn(move || {
            while running(&stop, deadline) {
                if let Ok(f) = cam.capture()
                    && tx.send(Rec::Frame(side, f)).is_err()
                {
                    break;
                }
            }
        }));
    }
    {
        let mut ft = backend.wrench_sensor();
        let (tx, stop) = (tx.clone(), Arc::clone(&stop));
        threads.push(std::thread::spawn(move || {
            while running(&stop, deadline) {
                if let Ok(w) = ft.read()
                    && tx.send(Rec::Wrench(w)).is_err()
                {
                    break;
                }
            }
        }));
    }
    {
        let (b, tx, stop) = (Arc::clone(&backend), tx.clone(), Arc::clone(&stop));
        threads.push(std::thread::spawn(move || {
            let mut taken = 0;
            while running(&stop, deadline) {
                if let Some((pose, n)) = b.wait_pose(taken, Duration::from_millis(100)) {
                    taken = n;
                    let stamp = membrane_ros2::node::unix_time_ns();
                    if tx.send(Rec::Pose(stamp, pose)).is_err() {
                        break;
                    }
                }
            }
        }));
    }
    drop(tx);
    let (parent, child) = (
        c.config.pose.parent_frame.clone(),
        c.config.pose.child_frame.clone(),
    );
    // The channel closes when every producer has stopped (deadline or Ctrl-C).
    for item in rx {
        match item {
            Rec::Frame(side, f) => rec.depth_frame(&topics::bubble_depth(side), &f)?,
            Rec::Wrench(w) => rec.wrench(topics::WRIST_WRENCH, &w)?,
            Rec::Pose(stamp, p) => rec.transform(topics::TF, stamp, &parent, &child, &p)?,
        }
    }
    for t in threads {
        let _ = t.join();
    }
    let n = rec.message_count();
    rec.finish()?;
    let health = backend.health();
    outln!("recorded {n} messages into {}", args.out.display());
    outln!("{}", serde_json::to_string_pretty(&health)?);
    let silent = silent_streams(&health, &args.allow_missing);
    if !silent.is_empty() {
        bail!(
            "{} configured stream(s) delivered nothing for the whole recording: {} (the file \
             {} holds what the others delivered; check the topic names in the ROS 2 config, \
             or pass --allow-missing TOPIC to record without one on purpose)",
            silent.len(),
            silent.join(", "),
            args.out.display()
        );
    }
    Ok(())
}

/// The configured streams of `health` that delivered no value, but those in `allowed`.
fn silent_streams(health: &membrane_ros2::backend::Health, allowed: &[String]) -> Vec<String> {
    health
        .streams
        .iter()
        .filter(|s| s.received == 0 && !allowed.contains(&s.topic))
        .map(|s| s.topic.clone())
        .collect()
}

fn sim_bridge_cmd(args: &SimBridgeArgs) -> Result<()> {
    let devices = match args.task {
        Some(task) => {
            let spec = args.tool.as_deref().unwrap_or("train");
            let tools = membrane_control::tools::resolve_tools(spec, task.tool_kind())?;
            let names: Vec<&str> = tools.iter().map(|t| t.name.as_str()).collect();
            eprintln!(
                "sim-bridge: the {task} world of seed {}, {} to be fed",
                args.seed,
                names.join(", ")
            );
            membrane_app::ros2_sim::TaskBridge {
                task,
                tools,
                seed: args.seed,
            }
            .build()?
            .0
        }
        None => {
            let oracle = membrane_app::ros2_sim::BridgeWorld {
                preset: args.preset.clone(),
                tool: args
                    .tool
                    .clone()
                    .unwrap_or_else(|| "bullet_marker".to_owned()),
                seed: args.seed,
                ..Default::default()
            }
            .build()?;
            membrane_app::ros2_sim::bridge_devices(&oracle)?
        }
    };
    let c = args.connect.open("membrane_sim_bridge")?;
    let deadline = deadline(args.duration)?;
    let stop = interrupt_flag()?;
    let rates = BridgeRates {
        camera_hz: args.camera_hz,
        state_hz: args.state_hz,
    };
    let duration = deadline.map(|d| d.saturating_duration_since(Instant::now()));
    let stats = bridge::run(&c.node, &c.config, devices, rates, duration, &stop)?;
    outln!("{}", serde_json::to_string(&stats)?);
    Ok(())
}
