//! `membrane ros2 check`: a pre-flight check of every configured live stream (rates, stamps,
//! camera models, the F/T bias, the robot's pose and width) before collecting or running.

use crate::ros2_cmd::ConnectArgs;
use anyhow::{Result, bail};
use clap::Args;
use membrane_core::{DepthCamera, Side, WrenchSensor};
use membrane_output::outln;
use membrane_ros2::backend::{Health, Ros2Backend};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Arguments of `membrane ros2 check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    #[command(flatten)]
    connect: ConnectArgs,
    /// Seconds to read the streams for.
    #[arg(long, default_value_t = 3.0)]
    duration: f64,
    /// The largest accepted offset between a sample's host receive time and its sensor stamp
    /// (median over the samples), seconds.
    #[arg(long, default_value_t = 0.5)]
    max_skew_s: f64,
    /// The largest accepted mean force of the unloaded hand after the F/T bias, N.
    #[arg(long, default_value_t = 2.0)]
    max_biased_force_n: f64,
}

/// What one sensor thread saw: `(sensor stamp, host stamp)` per sample, in arrival order.
#[derive(Debug, Default)]
struct Stamps {
    samples: Vec<(u64, u64)>,
}

impl Stamps {
    fn push(&mut self, sensor_ns: u64, host_ns: u64) {
        self.samples.push((sensor_ns, host_ns));
    }

    /// Whether the sensor stamps never go backwards.
    fn monotonic(&self) -> bool {
        self.samples.windows(2).all(|w| w[1].0 >= w[0].0)
    }

    /// The median of host minus sensor stamp, seconds (`None` without samples).
    fn median_skew_s(&self) -> Option<f64> {
        let mut d: Vec<f64> = self
            .samples
            .iter()
            .map(|&(s, h)| (h as f64 - s as f64) * 1e-9)
            .collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        Some(d[d.len() / 2])
    }
}

/// A camera thread's findings.
#[derive(Debug, Default)]
struct CameraSeen {
    stamps: Stamps,
    /// Frames whose size differs from the camera model's, with the first mismatch.
    size_mismatch: Option<String>,
}

/// Runs `membrane ros2 check`.
pub fn check_cmd(args: &CheckArgs) -> Result<()> {
    if !(args.duration.is_finite() && args.duration > 0.0) {
        bail!(
            "--duration {} must be a positive number of seconds",
            args.duration
        );
    }
    let c = args.connect.open("membrane_check")?;
    let backend = Arc::new(Ros2Backend::new(Arc::clone(&c.node), c.config.clone())?);
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(args.duration);
    let mut faults: Vec<String> = Vec::new();

    let mut cameras = Vec::new();
    for side in Side::BOTH {
        let topic = match side {
            Side::Left => c.config.left.depth.clone(),
            Side::Right => c.config.right.depth.clone(),
        };
        match backend.camera(side) {
            Ok(mut cam) => cameras.push((
                topic,
                std::thread::spawn(move || {
                    let mut seen = CameraSeen::default();
                    let info = cam.camera_info().clone();
                    while Instant::now() < end {
                        if let Ok(f) = cam.capture() {
                            seen.stamps.push(f.stamp_sensor_ns, f.stamp_host_ns);
                            if (f.width, f.height) != (info.width, info.height)
                                && seen.size_mismatch.is_none()
                            {
                                seen.size_mismatch = Some(format!(
                                    "frame {}x{} against the camera model's {}x{}",
                                    f.width, f.height, info.width, info.height
                                ));
                            }
                        }
                    }
                    seen
                }),
            )),
            Err(e) => faults.push(format!("{} camera: {e}", side.name())),
        }
    }
    let wrench = {
        let mut ft = backend.wrench_sensor();
        std::thread::spawn(move || {
            let mut stamps = Stamps::default();
            let biased = ft.bias().map_err(|e| e.to_string());
            let mut force_sum_n = 0.0;
            let mut reads = 0usize;
            while Instant::now() < end {
                if let Ok(w) = ft.read() {
                    stamps.push(w.stamp_sensor_ns, w.stamp_host_ns);
                    force_sum_n += w.wrench.force_n.norm();
                    reads += 1;
                }
            }
            let mean_force_n = (reads > 0).then(|| force_sum_n / reads as f64);
            (stamps, biased, mean_force_n)
        })
    };
    // Rates over the window: the counters after the threads started, and at its end.
    let before = backend.health();
    let t0 = Instant::now();
    while Instant::now() < end {
        std::thread::sleep(Duration::from_millis(20));
    }
    let after = backend.health();
    let window_s = t0.elapsed().as_secs_f64().max(1e-3);

    let mut camera_seen = Vec::new();
    for (topic, h) in cameras {
        match h.join() {
            Ok(seen) => camera_seen.push((topic, seen)),
            Err(_) => faults.push(format!("{topic}: the reading thread panicked")),
        }
    }
    let (wrench_stamps, biased, mean_force_n) = match wrench.join() {
        Ok(v) => v,
        Err(_) => bail!("the F/T reading thread panicked"),
    };

    outln!(
        "{:<40} {:>9} {:>9} {:>9} {:>8} {:>6} {:>10} {:>9}",
        "stream",
        "rate_hz",
        "min_hz",
        "received",
        "refused",
        "lost",
        "monotonic",
        "skew_ms"
    );
    let wrench_topic = c.config.wrench.topic.clone();
    for (i, now) in after.streams.iter().enumerate() {
        let earlier = before.streams.get(i).map_or(0, |s| s.received);
        let rate_hz = now.received.saturating_sub(earlier) as f64 / window_s;
        let min_hz = 1e3 / now.deadline_ms.max(1) as f64;
        let stamps = if now.topic == wrench_topic {
            Some(&wrench_stamps)
        } else {
            camera_seen
                .iter()
                .find(|(t, _)| *t == now.topic)
                .map(|(_, s)| &s.stamps)
        };
        let stamps = stamps.filter(|s| !s.samples.is_empty());
        let monotonic = stamps.map(Stamps::monotonic);
        let skew_s = stamps.and_then(Stamps::median_skew_s);
        outln!(
            "{:<40} {:>9.1} {:>9.1} {:>9} {:>8} {:>6} {:>10} {:>9}",
            now.topic,
            rate_hz,
            min_hz,
            now.received,
            now.refused(),
            now.lost,
            monotonic.map_or("-".to_owned(), |m| if m { "yes" } else { "NO" }.to_owned()),
            skew_s.map_or("-".to_owned(), |s| format!("{:.1}", s * 1e3))
        );
        if now.received == 0 {
            faults.push(format!("{}: delivered nothing", now.topic));
        } else if rate_hz < min_hz {
            faults.push(format!(
                "{}: {rate_hz:.1} Hz, below the {min_hz:.1} Hz its {} ms deadline needs",
                now.topic, now.deadline_ms
            ));
        }
        if now.refused() > 0 {
            faults.push(format!(
                "{}: {} samples refused ({})",
                now.topic,
                now.refused(),
                now.last_fault.as_deref().unwrap_or("no reason kept")
            ));
        }
        if monotonic == Some(false) {
            faults.push(format!("{}: sensor stamps go backwards", now.topic));
        }
        if let Some(s) = skew_s
            && s.abs() > args.max_skew_s
        {
            faults.push(format!(
                "{}: its stamps are {:.3} s off the host clock (at most {} s)",
                now.topic, s, args.max_skew_s
            ));
        }
    }
    for (topic, seen) in &camera_seen {
        if let Some(m) = &seen.size_mismatch {
            faults.push(format!("{topic}: {m}"));
        }
    }
    match (&biased, mean_force_n) {
        (Err(e), _) => faults.push(format!("{wrench_topic}: biasing failed: {e}")),
        (Ok(()), Some(f)) => {
            outln!(
                "F/T after bias: mean |force| {f:.3} N (at most {})",
                args.max_biased_force_n
            );
            if f > args.max_biased_force_n {
                faults.push(format!(
                    "{wrench_topic}: {f:.2} N after the bias with the hand still (at most {} N): \
                     a loaded or drifting sensor",
                    args.max_biased_force_n
                ));
            }
        }
        (Ok(()), None) => {}
    }
    print_robot(&backend, &after);
    if !faults.is_empty() {
        bail!("{} fault(s):\n  {}", faults.len(), faults.join("\n  "));
    }
    outln!("all {} streams healthy", after.streams.len());
    Ok(())
}

/// The robot's latest measured pose and width.
fn print_robot(backend: &Ros2Backend, health: &Health) {
    let pose = backend.wait_pose(0, Duration::ZERO).map(|(p, _)| p);
    let width = backend.wait_width(0, Duration::ZERO).map(|(w, _)| w);
    match pose {
        Some(p) => {
            let t = p.translation.vector;
            let (roll, pitch, yaw) = p.rotation.euler_angles();
            outln!(
                "robot: grasp at [{:.4}, {:.4}, {:.4}] m, roll/pitch/yaw [{:.1}, {:.1}, {:.1}] deg",
                t.x,
                t.y,
                t.z,
                roll.to_degrees(),
                pitch.to_degrees(),
                yaw.to_degrees()
            );
        }
        None => outln!("robot: no pose received"),
    }
    match width {
        Some(w) => outln!("gripper: width {:.1} mm", w * 1e3),
        None => outln!("gripper: no width received"),
    }
    if health.holding {
        outln!("robot: holding");
    }
}
