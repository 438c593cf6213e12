//! An episode assembled on the live simulator and again from its recording gives the same
//! membrane states: the episode API works the same way on the simulator and on a replayed log.
//!
//! The live run goes through the sensor traits with every reading recorded as it is returned
//! (a tee around each camera, the wrist sensor and the robot); the replay then drives
//! [`ReplayCamera`], [`ReplayWrench`] and [`ReplayRobot`] through the same calls.

use membrane_core::math::{Pose3, Vector3};
use membrane_core::processing::CropWindow;
use membrane_core::{
    ActionBounds, BoundedAction, CameraInfo, DepthCamera, DepthFrame, GripperAction, InHandPose,
    MembraneState, Payload, Robot, RobotLimits, Side, StateAssembler, WrenchSample, WrenchSensor,
};
use membrane_scene::{Catalogue, GripperModel};
use membrane_sensors::record::{
    Recorder, RecorderOptions, ReplayCamera, ReplayRobot, ReplayWrench, topics,
};
use membrane_sim::{InkedSurface, Oracle, SimConfig, World};
use std::fs::File;
use std::io::BufWriter;
use std::sync::{Arc, Mutex};

type SharedRecorder = Arc<Mutex<Recorder<BufWriter<File>>>>;

/// A camera whose frames are recorded as they are returned.
struct TeeCamera<C> {
    inner: C,
    side: Side,
    rec: SharedRecorder,
}

impl<C: DepthCamera> DepthCamera for TeeCamera<C> {
    fn camera_info(&self) -> &CameraInfo {
        self.inner.camera_info()
    }

    fn capture(&mut self) -> membrane_core::Result<DepthFrame> {
        let frame = self.inner.capture()?;
        self.rec
            .lock()
            .unwrap()
            .depth_frame(&topics::bubble_depth(self.side), &frame)?;
        Ok(frame)
    }
}

/// A wrist sensor whose samples are recorded as they are returned.
struct TeeWrench<W> {
    inner: W,
    rec: SharedRecorder,
}

impl<W: WrenchSensor> WrenchSensor for TeeWrench<W> {
    fn frame_id(&self) -> &str {
        self.inner.frame_id()
    }

    fn read(&mut self) -> membrane_core::Result<WrenchSample> {
        let sample = self.inner.read()?;
        self.rec
            .lock()
            .unwrap()
            .wrench(topics::WRIST_WRENCH, &sample)?;
        Ok(sample)
    }

    fn bias(&mut self) -> membrane_core::Result<()> {
        self.inner.bias()
    }
}

/// A robot that records its measured pose and width at the start and after every motion.
struct TeeRobot<R> {
    inner: R,
    rec: SharedRecorder,
    stamp_ns: u64,
}

impl<R: Robot> TeeRobot<R> {
    fn new(inner: R, rec: SharedRecorder) -> membrane_core::Result<Self> {
        let mut tee = Self {
            inner,
            rec,
            stamp_ns: 0,
        };
        tee.record()?;
        Ok(tee)
    }

    fn record(&mut self) -> membrane_core::Result<()> {
        let pose = self.inner.grasp_pose()?;
        let width = self.inner.gripper_width_m()?;
        self.stamp_ns += 1;
        let mut rec = self.rec.lock().unwrap();
        rec.transform(topics::TF, self.stamp_ns, "world", "grasp", &pose)?;
        rec.gripper_state(topics::GRIPPER_STATE, self.stamp_ns, width)
    }
}

impl<R: Robot> Robot for TeeRobot<R> {
    fn grasp_pose(&mut self) -> membrane_core::Result<Pose3> {
        self.inner.grasp_pose()
    }

    fn gripper_width_m(&mut self) -> membrane_core::Result<f64> {
        self.inner.gripper_width_m()
    }

    fn limits(&self) -> RobotLimits {
        self.inner.limits()
    }

    fn execute(
        &mut self,
        action: BoundedAction,
    ) -> membrane_core::Result<membrane_core::StepReport> {
        let report = self.inner.execute(action)?;
        self.record()?;
        Ok(report)
    }

    fn move_to(&mut self, x_world_grasp: Pose3) -> membrane_core::Result<()> {
        self.inner.move_to(x_world_grasp)?;
        self.record()
    }

    fn set_width(&mut self, width_m: f64) -> membrane_core::Result<()> {
        self.inner.set_width(width_m)?;
        self.record()
    }

    fn hold(&mut self) -> membrane_core::Result<()> {
        self.inner.hold()
    }
}

const WIDTH_M: f64 = 0.028;

fn bounds() -> ActionBounds {
    ActionBounds::new(
        GripperAction::new(0.020, -0.003, -0.003, -0.05),
        GripperAction::new(0.040, 0.003, 0.003, 0.05),
    )
    .unwrap()
}

/// The episode after the references: a start pose, a press and a few motions, a state after each.
fn episode<C: DepthCamera, W: WrenchSensor>(
    assembler: &mut StateAssembler<C, W>,
    robot: &mut dyn Robot,
    bias: bool,
    payload: Payload,
) -> membrane_core::Result<Vec<MembraneState>> {
    // The hand's weight is compensated as the last action turns the wrist; the replay
    // compensates the recorded (already biased) wrenches from the pose the live run biased at.
    if bias {
        assembler.bias_wrench_with_payload(robot, payload)?;
    } else {
        let x_world_grasp = robot.grasp_pose()?;
        assembler.compensate_payload(payload, &x_world_grasp)?;
    }
    let start = robot.grasp_pose()? * Pose3::translation(0.0, 0.0, -0.0005);
    robot.move_to(start)?;
    robot.hold()?;
    let mut states = vec![assembler.assemble(robot)?];
    let actions = [
        GripperAction::new(WIDTH_M, 0.0, 0.002, 0.0),
        GripperAction::new(WIDTH_M, 0.002, 0.001, 0.0),
        GripperAction::new(WIDTH_M, -0.002, 0.0, 0.03),
    ];
    for action in actions {
        robot.execute(bounds().clamp(action))?;
        states.push(assembler.assemble(robot)?);
    }
    robot.set_width(0.027)?;
    states.push(assembler.assemble(robot)?);
    Ok(states)
}

/// The first difference between two states, with invalid pixels (`NaN`) equal to each other.
fn difference(a: &MembraneState, b: &MembraneState) -> Option<String> {
    let same_map = |x: &[f32], y: &[f32]| {
        x.len() == y.len()
            && x.iter()
                .zip(y)
                .all(|(p, q)| p == q || (p.is_nan() && q.is_nan()))
    };
    for side in Side::BOTH {
        let i = side.index();
        if !same_map(&a.deformation[i].data_m, &b.deformation[i].data_m) {
            return Some(format!("{side:?} full-resolution map"));
        }
        if !same_map(&a.pooled[i].data_m, &b.pooled[i].data_m) {
            return Some(format!("{side:?} pooled map"));
        }
    }
    let rest = |s: &MembraneState| {
        (
            s.wrench,
            s.x_world_grasp,
            s.grasp_width_m,
            s.stamp_ns,
            s.camera_stamps_ns,
            s.wrench_stamp_ns,
        )
    };
    (rest(a) != rest(b)).then(|| format!("{:?} vs {:?}", rest(a), rest(b)))
}

#[test]
fn states_from_a_replayed_log_equal_the_live_ones() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("episode.mcap");

    let payload = GripperModel::load_default()?.payload();
    let mut world = World::new(SimConfig::soft_bubble()?, GripperModel::load_default()?, 3)?;
    world.set_surface(Some(InkedSurface::load("table")?));
    let oracle = Oracle::new(world);
    let backend = oracle.backend();
    let rec: SharedRecorder = Arc::new(Mutex::new(Recorder::create(
        &path,
        RecorderOptions::default(),
    )?));
    for side in Side::BOTH {
        let camera = backend.camera(side)?;
        rec.lock().unwrap().camera_info(
            &topics::bubble_camera_info(side),
            0,
            camera.camera_info(),
        )?;
    }
    let cameras = [Side::Left, Side::Right].map(|side| TeeCamera {
        inner: backend.camera(side).unwrap(),
        side,
        rec: Arc::clone(&rec),
    });
    let wrench = TeeWrench {
        inner: backend.wrench_sensor(),
        rec: Arc::clone(&rec),
    };
    let mut live = StateAssembler::new(cameras, wrench, CropWindow::default());
    // The references are taken before the tool is fed; the tool is then grasped just above
    // the table so the episode's press touches it.
    live.capture_references(2)?;
    let catalogue = Catalogue::load_default()?;
    let tool = catalogue.tools()[0].clone();
    let fingertips_down =
        Pose3::translation(0.0, 0.0, 0.5) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    {
        let mut world = oracle.world()?;
        world.grasp(tool, fingertips_down, WIDTH_M, InHandPose::default())?;
        world.press_onto_surface(0.3, 0.001, 0.0005, 10)?;
    }
    let limits = RobotLimits::reach(1.0)?;
    let mut robot = TeeRobot::new(backend.robot(limits), Arc::clone(&rec))?;
    let live_states = episode(&mut live, &mut robot, true, payload)?;
    drop((live, robot));
    Arc::try_unwrap(rec)
        .map_err(|_| anyhow::anyhow!("recorder still shared"))?
        .into_inner()
        .unwrap()
        .finish()?;

    let cameras = [Side::Left, Side::Right]
        .map(|side| ReplayCamera::open(&path, &topics::bubble_depth(side)).unwrap());
    let wrench = ReplayWrench::open(&path, topics::WRIST_WRENCH)?;
    let mut replayed = StateAssembler::new(cameras, wrench, CropWindow::default());
    replayed.capture_references(2)?;
    let mut robot = ReplayRobot::open(&path, limits)?;
    // The recorded wrenches were biased live; biasing the replay again would zero them twice.
    let replayed_states = episode(&mut replayed, &mut robot, false, payload)?;

    assert_eq!(robot.commands(), 5, "move_to, three actions, set_width");
    assert_eq!(live_states.len(), replayed_states.len());
    for (i, (a, b)) in live_states.iter().zip(&replayed_states).enumerate() {
        if let Some(diff) = difference(a, b) {
            panic!("state {i} differs between live and replay: {diff}");
        }
    }
    // The episode did something: the press deformed the membranes and loaded the wrist.
    let last = live_states.last().unwrap();
    let max_deformation = last.deformation[0]
        .data_m
        .iter()
        .filter(|v| v.is_finite())
        .fold(0.0f32, |m, &v| m.max(v.abs()));
    assert!(max_deformation > 1e-3, "deformation {max_deformation} m");
    assert!(last.wrench.force_n.norm() > 0.05, "{:?}", last.wrench);
    assert!((last.grasp_width_m - 0.027).abs() < 1e-9);

    // One command past the log's end is the end of the stream.
    assert!(matches!(
        robot.execute(bounds().clamp(GripperAction::new(WIDTH_M, 0.0, 0.0, 0.0))),
        Err(membrane_core::Error::EndOfStream { .. })
    ));
    Ok(())
}
