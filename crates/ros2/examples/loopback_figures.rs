//! Figures of the live backend over Zenoh on loopback (two peer sessions in this process,
//! `tcp/127.0.0.1`):
//!
//! 1. latency from `Publisher::publish` of a 224x171 `32FC1` depth image to
//!    `DepthCamera::capture` returning it (median, p99);
//! 2. throughput of two 45 Hz camera streams and a 500 Hz wrench stream through the backend,
//!    with the process's CPU time per second of wall time;
//! 3. the time to detect a dead stream: from the last wrench published to the backend finding
//!    the stream stale (its deadline plus detection delay), and to the robot holding.
//!
//! `cargo run --release -p membrane-ros2 --example loopback_figures [-- SECONDS]`

use membrane_core::Side;
use membrane_core::{CameraInfo, DepthCamera, WrenchSensor};
use membrane_ros2::backend::Ros2Backend;
use membrane_ros2::liveliness::Qos;
use membrane_ros2::node::Node;
use membrane_ros2::session::{SessionOptions, resolve};
use membrane_ros2::{KeyMode, Ros2Config};
use membrane_sensors::record::ros2::{
    CameraInfoMsg, Header, Image, JointState, TfMessage, TransformStamped, WrenchStamped,
};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn cpu_seconds() -> f64 {
    // utime and stime (fields 14 and 15 of /proc/self/stat), in clock ticks of 1/100 s.
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit_once(')').map(|(_, s)| s).unwrap_or("");
    let f: Vec<f64> = after
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0.0))
        .collect();
    if f.len() > 13 {
        (f[11] + f[12]) / 100.0
    } else {
        f64::NAN
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

/// Arguments.
#[derive(clap::Parser)]
struct Args {
    /// Seconds of each throughput measurement.
    #[arg(default_value_t = 10.0)]
    seconds: f64,
}

fn main() -> AnyResult<()> {
    let seconds = <Args as clap::Parser>::parse().seconds;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let a = resolve(
        &Default::default(),
        None,
        &SessionOptions::peer(std::slice::from_ref(&endpoint), &[]),
    )
    .open()?;
    let b = resolve(
        &Default::default(),
        None,
        &SessionOptions::peer(&[], &[endpoint]),
    )
    .open()?;
    let config = Ros2Config::default();
    let robot_node = Node::new(a, 0, KeyMode::RmwZenoh, "/", "robot")?;
    let n = &robot_node;
    let depth = [
        n.publisher::<Image>(&config.left.depth, Qos::sensor_data())?,
        n.publisher::<Image>(&config.right.depth, Qos::sensor_data())?,
    ];
    let info = [
        n.publisher::<CameraInfoMsg>(&config.left.camera_info, Qos::sensor_data())?,
        n.publisher::<CameraInfoMsg>(&config.right.camera_info, Qos::sensor_data())?,
    ];
    let wrench = n.publisher::<WrenchStamped>(&config.wrench.topic, Qos::sensor_data())?;
    let tf = n.publisher::<TfMessage>(&config.pose.topic, Qos::default())?;
    let joints = n.publisher::<JointState>(&config.gripper.joint_states, Qos::default())?;
    let backend = Ros2Backend::new(
        Node::new(b, 0, KeyMode::RmwZenoh, "/", "membrane")?,
        config.clone(),
    )?;

    let model = CameraInfo::pico_flexx("pico_flexx_left_optical_frame");
    let pixels: Vec<f32> = (0..model.width * model.height)
        .map(|i| 0.04 + 1e-6 * (i % 1000) as f32)
        .collect();
    let frame = |stamp: u64| {
        Image::depth_32fc1(
            Header::new(stamp, model.frame_id.clone()),
            model.width as u32,
            model.height as u32,
            &pixels,
        )
    };
    let wrench_msg = WrenchStamped {
        header: Header::new(0, "ft_sensor"),
        force: [0.1, 0.2, -3.0],
        torque: [0.0; 3],
    };
    let pose = TfMessage {
        transforms: vec![TransformStamped {
            header: Header::new(0, "world"),
            child_frame_id: "grasp_frame".into(),
            translation: [0.0, 0.0, 0.5],
            rotation: [0.0, 0.0, 0.0, 1.0],
        }],
    };
    let joint = JointState {
        header: Header::new(0, ""),
        name: vec![config.gripper.joint.clone()],
        position: vec![0.02],
        ..JointState::default()
    };
    let info_msg = CameraInfoMsg::from_camera_info(0, &model);

    // Background robot state at 500 Hz (wrench, tf, joints) until told to stop the wrench.
    let wrench_on = Arc::new(AtomicBool::new(true));
    let stop = Arc::new(AtomicBool::new(false));
    let last_wrench = Arc::new(std::sync::Mutex::new(Instant::now()));
    let state = {
        let (w_on, st, last) = (
            Arc::clone(&wrench_on),
            Arc::clone(&stop),
            Arc::clone(&last_wrench),
        );
        std::thread::spawn(move || {
            let period = Duration::from_micros(2000);
            let mut next = Instant::now();
            let mut sent = 0u64;
            while !st.load(Ordering::Relaxed) {
                if w_on.load(Ordering::Relaxed) {
                    wrench.publish(&wrench_msg).unwrap();
                    *last.lock().unwrap() = Instant::now();
                    sent += 1;
                }
                tf.publish(&pose).unwrap();
                joints.publish(&joint).unwrap();
                next += period;
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                }
            }
            sent
        })
    };
    for i in &info {
        i.publish(&info_msg)?;
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    while backend.wait_ready(Duration::from_millis(50)).is_err() {
        depth[0].publish(&frame(0))?;
        depth[1].publish(&frame(0))?;
        for i in &info {
            i.publish(&info_msg)?;
        }
        if Instant::now() >= deadline {
            return Err("backend not ready".into());
        }
    }

    // 1. Latency: publish one frame, wait for capture, 300 times.
    let mut cam = backend.camera(Side::Left)?;
    while cam.capture().is_ok() {}
    let mut lat = Vec::new();
    for k in 0..300u64 {
        let msg = frame(k + 1);
        let t0 = Instant::now();
        depth[0].publish(&msg)?;
        if cam.capture().is_ok() {
            lat.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        // Keep the right camera fresh too.
        depth[1].publish(&msg)?;
        std::thread::sleep(Duration::from_millis(5));
    }
    lat.sort_by(f64::total_cmp);
    println!(
        "latency publish -> DepthCamera::capture, 224x171 32FC1 ({} kB), n = {}: median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        frame(0).data.len() / 1000,
        lat.len(),
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        lat.last().copied().unwrap_or(f64::NAN)
    );

    // 2. Throughput: 2 x 45 Hz cameras + 500 Hz wrench for `seconds`, consumed by the traits.
    let consumers_stop = Arc::new(AtomicBool::new(false));
    let mut consumers = Vec::new();
    for side in Side::BOTH {
        let mut cam = backend.camera(side)?;
        let s = Arc::clone(&consumers_stop);
        consumers.push(std::thread::spawn(move || {
            let mut n = 0u64;
            while !s.load(Ordering::Relaxed) {
                if cam.capture().is_ok() {
                    n += 1;
                }
            }
            n
        }));
    }
    let wrench_count = {
        let mut ft = backend.wrench_sensor();
        let s = Arc::clone(&consumers_stop);
        std::thread::spawn(move || {
            let mut n = 0u64;
            while !s.load(Ordering::Relaxed) {
                if ft.read().is_ok() {
                    n += 1;
                }
            }
            n
        })
    };
    let before = backend.health();
    let cpu0 = cpu_seconds();
    let t0 = Instant::now();
    let period = Duration::from_secs_f64(1.0 / 45.0);
    let mut next = t0;
    let mut published = 0u64;
    while t0.elapsed().as_secs_f64() < seconds {
        let stamp = membrane_ros2::node::unix_time_ns();
        for (d, i) in depth.iter().zip(&info) {
            d.publish(&frame(stamp))?;
            i.publish(&info_msg)?;
        }
        published += 1;
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - cpu0;
    consumers_stop.store(true, Ordering::Relaxed);
    let got: Vec<u64> = consumers.into_iter().map(|h| h.join().unwrap()).collect();
    let wrenches = wrench_count.join().unwrap();
    let after = backend.health();
    let received = |i: usize| after.streams[i].received - before.streams[i].received;
    println!(
        "throughput over {wall:.1} s: published {published} frames per camera ({:.1} Hz); backend received left {} right {} ({:.1} Hz), wrench {} ({:.1} Hz); captured left {} right {}, wrench reads {wrenches}; lost (seq gaps) left {} right {} wrench {}; process CPU {:.1}% of one core (publisher, both sessions and the backend)",
        published as f64 / wall,
        received(0),
        received(1),
        received(0) as f64 / wall,
        received(4),
        received(4) as f64 / wall,
        got[0],
        got[1],
        after.streams[0].lost,
        after.streams[1].lost,
        after.streams[4].lost,
        100.0 * cpu / wall
    );

    // 3. Dead stream detection: stop the wrench 20 times.
    let mut detect = Vec::new();
    let mut hold = Vec::new();
    let d = config.deadlines.wrench_ms as f64;
    for _ in 0..20 {
        // Fresh again, and a command so that the hold flag is cleared.
        wrench_on.store(true, Ordering::Relaxed);
        let t = Instant::now();
        while backend.health().streams[4].stale && t.elapsed() < Duration::from_secs(5) {
            depth[0].publish(&frame(1))?;
            depth[1].publish(&frame(1))?;
            std::thread::sleep(Duration::from_millis(5));
        }
        let holds0 = backend.health().holds;
        wrench_on.store(false, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(3));
        let last = *last_wrench.lock().unwrap();
        let t = Instant::now();
        let mut held_at = None;
        let mut stale_at = None;
        let mut frame_at = Instant::now();
        while t.elapsed() < Duration::from_secs(2) && (held_at.is_none() || stale_at.is_none()) {
            // Cameras stay alive: only the wrench dies.
            if frame_at.elapsed() > Duration::from_millis(20) {
                depth[0].publish(&frame(1))?;
                depth[1].publish(&frame(1))?;
                frame_at = Instant::now();
            }
            if held_at.is_none() && backend.health().holds > holds0 {
                held_at = Some(Instant::now());
            }
            if stale_at.is_none() {
                stale_at = backend
                    .stale_since(&config.wrench.topic)
                    .filter(|s| *s > last);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        if let Some(s) = stale_at {
            detect.push(s.saturating_duration_since(last).as_secs_f64() * 1e3);
        }
        if let Some(h) = held_at {
            hold.push(h.saturating_duration_since(last).as_secs_f64() * 1e3);
        }
        // Clear the hold for the next round with a fresh stream and one command.
        wrench_on.store(true, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(20));
        let mut r = backend.robot();
        let _ = membrane_core::Robot::set_width(&mut r, 0.02);
    }
    detect.sort_by(f64::total_cmp);
    hold.sort_by(f64::total_cmp);
    if !detect.is_empty() {
        println!(
            "dead stream (wrench, deadline {d} ms), n = {}: found stale {:.1} ms after its last sample (median; p99 {:.1}, i.e. {:.1} ms past the deadline)",
            detect.len(),
            percentile(&detect, 0.5),
            percentile(&detect, 0.99),
            percentile(&detect, 0.5) - d
        );
    }
    if !hold.is_empty() {
        println!(
            "  robot holding {:.1} ms after the last sample (median, n = {})",
            percentile(&hold, 0.5),
            hold.len()
        );
    }
    stop.store(true, Ordering::Relaxed);
    let sent = state.join().unwrap();
    println!(
        "wrenches published in all: {sent}; final health: {}",
        serde_json::to_string(&backend.health())?
    );
    Ok(())
}
