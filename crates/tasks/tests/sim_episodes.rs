//! The tasks driven through the simulator: the drop detector on real sensor noise, the
//! in-hand angle's range, and what a held tool's labels say.

use membrane_core::math::Pose3;
use membrane_core::{GripperAction, InHandPose, RobotLimits, Side};
use membrane_observation::{ObservationModel, ObservationSettings};
use membrane_scene::{Catalogue, GripperModel, ToolModel};
use membrane_sim::{Oracle, SimCamera, SimConfig, SimRobot, SimWrenchSensor, World};
use membrane_tasks::collect::{CollectTask, block_seed, collect_block};
use membrane_tasks::drawing::DrawingTask;
use membrane_tasks::pivoting::PivotingTask;
use membrane_tasks::rig::{Feeder, Label, Labeller, SensorRig};
use membrane_tasks::task::Task;

/// Feeds tools in the simulator (as `cargo xtask collect` does).
struct SimFeeder {
    oracle: Oracle,
}

fn sim_err(e: membrane_sim::Error) -> membrane_tasks::Error {
    membrane_tasks::Error::Hardware(e.into())
}

impl Feeder for SimFeeder {
    fn release(&mut self) -> membrane_tasks::Result<()> {
        self.oracle.world().map_err(sim_err)?.release();
        Ok(())
    }

    fn feed(&mut self, tool: &ToolModel, width_m: f64, q: [f64; 3]) -> membrane_tasks::Result<()> {
        let mut w = self.oracle.world().map_err(sim_err)?;
        let mut x = w.x_world_grasp();
        x.translation.vector.z += 0.3;
        w.teleport(x);
        w.grasp(tool.clone(), x, width_m, InHandPose::new(q[0], q[1], q[2]))
            .map_err(sim_err)?;
        w.execute(GripperAction::new(width_m, 0.0, 0.0, 0.0))
            .map_err(sim_err)?;
        Ok(())
    }

    fn move_to(&mut self, x_world_grasp: &Pose3) -> membrane_tasks::Result<()> {
        self.oracle
            .world()
            .map_err(sim_err)?
            .teleport(*x_world_grasp);
        Ok(())
    }
}

struct SimLabeller {
    oracle: Oracle,
}

impl Labeller for SimLabeller {
    fn label(&mut self) -> Option<Label> {
        let g = self.oracle.world().ok()?.ground_truth();
        Some(Label {
            in_hand: g.in_hand.map(|q| [q.y_m, q.z_m, q.theta_rad]),
            grip_n: g.grip_n,
            dropped: g.dropped,
            env_contact: g.env_contact_world.is_some(),
            converged: g.converged,
            ..Label::default()
        })
    }
}

type Rig = SensorRig<SimCamera, SimWrenchSensor, SimRobot, SimFeeder>;

fn rig(task: &impl Task, seed: u64) -> (Rig, SimLabeller, Oracle) {
    let mut world = World::new(
        SimConfig::soft_bubble().unwrap(),
        GripperModel::load_default().unwrap(),
        seed,
    )
    .unwrap();
    world.set_surface(Some(membrane_sim::Surface::from_scene(
        task.surface().clone(),
    )));
    let oracle = Oracle::new(world);
    let backend = oracle.backend();
    let rig = SensorRig::new(
        [
            backend.camera(Side::Left).unwrap(),
            backend.camera(Side::Right).unwrap(),
        ],
        backend.wrench_sensor(),
        backend.robot(RobotLimits::reach(1.0).unwrap()),
        SimFeeder {
            oracle: oracle.clone(),
        },
        task.action_bounds(),
    );
    (
        rig,
        SimLabeller {
            oracle: oracle.clone(),
        },
        oracle,
    )
}

fn observer(tool: &ToolModel) -> ObservationModel {
    let settings = ObservationSettings::load_default().unwrap();
    ObservationModel::with_nominal_rest(
        tool,
        GripperModel::load_default().unwrap(),
        settings.config_for(&tool.name),
    )
    .unwrap()
}

#[test]
fn an_empty_hand_reads_as_dropped_despite_the_sensor_noise() {
    // After the tool has left the hand the membranes are at rest: what the cameras see is
    // noise, largest in the pooled windows at the footprint's rim, which hold few valid pixels.
    let task = PivotingTask::load_default().unwrap();
    let drop_m = task.config().episode.drop_deformation_m;
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("rod_aluminium")
        .unwrap()
        .clone();
    for seed in 0..6 {
        let (mut rig, _, oracle) = rig(&task, seed);
        rig.feeder().release().unwrap();
        rig.capture_references(task.config().start.reference_frames)
            .unwrap();
        let width = 0.03;
        rig.feeder().feed(&tool, width, [0.0, 0.0, 0.0]).unwrap();
        let held = rig.observe().unwrap();
        assert!(
            held.imprint_depth_m() > drop_m,
            "seed {seed}: a held tool reads {} m",
            held.imprint_depth_m()
        );
        // The tool leaves the hand (as a world drop does: the membranes relax).
        oracle.world().unwrap().release();
        for frame in 0..3 {
            let empty = rig.observe().unwrap();
            assert!(
                empty.imprint_depth_m() < drop_m,
                "seed {seed}, frame {frame}: an empty hand reads {} m (largest pooled {} m)",
                empty.imprint_depth_m(),
                empty.max_pooled_deformation_m()
            );
        }
    }
}

#[test]
fn a_pivoting_block_keeps_no_sample_whose_tool_has_dropped() {
    let task = PivotingTask::load_default().unwrap();
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("rod_aluminium")
        .unwrap()
        .clone();
    let observer = observer(&tool);
    let (mut rig, mut labeller, _) = rig(&task, 4);
    let out = collect_block(
        CollectTask::Pivoting(&task),
        &mut rig,
        &mut labeller,
        &tool,
        &observer,
        4,
        20,
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(out.samples.len(), 20);
    for s in &out.samples {
        for (what, l) in [("t", s.t.label.unwrap()), ("t1", s.t1.label.unwrap())] {
            assert!(
                !l.dropped && l.in_hand.is_some(),
                "episode {} step {}: {what} has dropped",
                s.episode,
                s.step
            );
            let theta = l.in_hand.unwrap()[2];
            assert!(
                theta.abs() <= std::f64::consts::PI,
                "in-hand angle {theta} rad"
            );
        }
    }
}

#[test]
fn a_marker_pushed_out_of_the_grasp_is_dropped_not_held_with_no_grip() {
    // The first drawing block of sharpie_fine (run seed 0), fed with the 4 mm squeeze the
    // task had: the marker, pressed into the board, slides 62 mm up through the grasp in the
    // second action until the membranes no longer touch it. That state was reported as held
    // with zero grip (the drop came one action later, and three more samples of the empty
    // hand were kept).
    let shipped = DrawingTask::load_default().unwrap();
    let mut config = shipped.config().clone();
    config.start.squeeze_m = 0.004;
    let task = DrawingTask::new(config, shipped.surface().clone());
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("sharpie_fine")
        .unwrap()
        .clone();
    let observer = observer(&tool);
    let seed = block_seed(0, &tool.name, 0);
    let (mut rig, mut labeller, _) = rig(&task, seed);
    let out = collect_block(
        CollectTask::Drawing(&task),
        &mut rig,
        &mut labeller,
        &tool,
        &observer,
        seed,
        3,
        &mut |_| {},
    )
    .unwrap();
    let min_grip = SimConfig::soft_bubble().unwrap().grasp.min_grip_n;
    let mut dropped_at = None;
    for (i, s) in out.samples.iter().enumerate() {
        let l = s.t1.label.unwrap();
        if l.in_hand.is_some() {
            assert!(
                l.grip_n[0] + l.grip_n[1] >= min_grip,
                "sample {i}: held with a grip of {:?} N",
                l.grip_n
            );
        }
        if l.dropped {
            dropped_at.get_or_insert(i);
        }
    }
    // The episode ends at the drop: no sample of an empty hand follows it.
    if let Some(i) = dropped_at {
        assert!(
            out.samples[i + 1..]
                .iter()
                .all(|s| s.episode != out.samples[i].episode),
            "samples after the drop: {:?}",
            out.ends
        );
    }
}
