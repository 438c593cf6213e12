//! The tasks driven through the simulated rig of [`membrane_control::sim_rig`]: the drop detector on real sensor noise, the
//! in-hand angle's range, and what a held tool's labels say.

use membrane_control::sim_rig::{SimLabeller, SimRig, build_rig};
use membrane_core::math::{Pose3, Vector3};
use membrane_observation::{ObservationModel, ObservationSettings};
use membrane_scene::{Catalogue, GripperModel, ToolModel};
use membrane_sim::{Oracle, SimConfig};
use membrane_tasks::AnyTask;
use membrane_tasks::collect::{BlockOutcome, block_seed, collect_block};
use membrane_tasks::drawing::DrawingTask;
use membrane_tasks::pivoting::PivotingTask;
use membrane_tasks::rig::{Feeder, Label, Labeller};
use membrane_tasks::task::Task;

/// The simulated rig of `task` (the one `cargo xtask collect` and the episodes build).
fn rig(task: &impl Task, seed: u64) -> (SimRig, SimLabeller, Oracle) {
    rig_on(task.surface(), task.action_bounds(), seed)
}

/// The simulated rig on `surface` with the action space `bounds`.
fn rig_on(
    surface: &membrane_scene::Surface,
    bounds: membrane_core::ActionBounds,
    seed: u64,
) -> (SimRig, SimLabeller, Oracle) {
    build_rig(
        surface,
        bounds,
        &GripperModel::load_default().unwrap(),
        seed,
    )
    .unwrap()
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

/// One collection block of `n` samples of `tool` on `task`'s simulated rig (the rig's and the
/// block's seed `seed`), with the simulator's labels passed through `labels`.
fn block<L: Labeller>(
    task: &AnyTask,
    tool: &ToolModel,
    seed: u64,
    n: usize,
    labels: impl FnOnce(SimLabeller) -> L,
) -> membrane_tasks::Result<BlockOutcome> {
    let observer = observer(tool);
    let (mut rig, labeller, _) = rig_on(task.surface(), task.action_bounds(), seed);
    let mut labeller = labels(labeller);
    collect_block(
        task,
        &mut rig,
        &mut labeller,
        tool,
        &observer,
        seed,
        n,
        &mut |_| {},
    )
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
    let out = block(&AnyTask::Pivoting(task.clone()), &tool, 4, 20, |l| l).unwrap();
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
    let seed = block_seed(0, &tool.name, 0);
    let out = block(&AnyTask::Drawing(task.clone()), &tool, seed, 3, |l| l).unwrap();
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

#[test]
fn the_wrist_reads_the_tools_weight_where_the_feeder_moved_the_hand() {
    // The feeding station holds the hand fingers up; the drawing start moves it fingers down
    // and biases the wrist sensor there. The wrist must then carry the hand's and the tool's
    // weight downwards: a move that kept the station's equilibrium read the tool's weight
    // reversed, and every later force of the episode 2 m g low.
    let task = DrawingTask::load_default().unwrap();
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("jumbo_marker")
        .unwrap()
        .clone();
    let (mut rig, _, oracle) = rig(&task, 3);
    rig.feeder().release().unwrap();
    rig.feeder().feed(&tool, 0.02, [0.0, 0.0, 0.0]).unwrap();
    let rotation = task.grasp_rotation(&task.evaluation_line());
    let above = task.board_to_world([0.0, 0.0]).coords + Vector3::z() * 0.2;
    rig.feeder()
        .move_to(&Pose3::from_parts(above.into(), rotation))
        .unwrap();
    let world = oracle.world().unwrap();
    let x_world_ft = world.x_world_grasp() * world.gripper().x_grasp_ft;
    let force_z_n = (x_world_ft.rotation * world.true_wrench().force_n).z;
    let hand_kg = SimConfig::soft_bubble().unwrap().ft.hand_mass_kg;
    let want_n = -(hand_kg + tool.mass_kg) * membrane_core::GRAVITY_M_PER_S2;
    assert!(
        (force_z_n - want_n).abs() < 0.02,
        "the wrist carries {force_z_n:.3} N along world z, the hand and the tool weigh {want_n:.3} N"
    );
}

#[test]
fn a_pivoting_block_with_a_thin_heavy_urdf_tool_finishes_with_every_kept_action_complete() {
    // An 8 mm steel bar from outside the catalogue: the task's widths below about 14 mm do not
    // touch it, so collection draws them from the widths that grip it (each membrane 2 mm in:
    // 20 mm and up). Every kept transition ran to its command on a held tool.
    let task = PivotingTask::load_default().unwrap();
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/steel_bar_8mm.urdf");
    let tool = ToolModel::from_urdf(&path, membrane_scene::tool::DEFAULT_POINTS, 0).unwrap();
    let seed = block_seed(0, &tool.name, 0);
    let out = block(&AnyTask::Pivoting(task.clone()), &tool, seed, 15, |l| l).unwrap();
    assert_eq!(out.samples.len(), 15, "discarded {:?}", out.discarded);
    for s in &out.samples {
        let l = s.t1.label.unwrap();
        assert!(
            l.converged && !l.dropped && l.in_hand.is_some(),
            "episode {} step {}: converged {} dropped {}",
            s.episode,
            s.step,
            l.converged,
            l.dropped
        );
        assert!(s.action.grasp_width_m >= 0.020 - 1e-9, "{:?}", s.action);
    }
}

/// The simulator's labels, every action reported stopped short of its command.
struct NeverConverged(SimLabeller);

impl Labeller for NeverConverged {
    fn label(&mut self) -> Option<Label> {
        self.0.label().map(|l| Label {
            converged: false,
            ..l
        })
    }
}

#[test]
fn drawing_keeps_no_stopped_short_action_and_a_block_of_empty_episodes_is_an_error() {
    // Every action reported stopped short: each episode ends at its first action with nothing
    // kept, and after 50 such episodes in a row the block gives up naming the tool and why
    // (it used to loop for as long as the world kept stopping the first action).
    let task = DrawingTask::load_default().unwrap();
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("bullet_marker")
        .unwrap()
        .clone();
    let err = block(&AnyTask::Drawing(task.clone()), &tool, 3, 5, NeverConverged)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("51 drawing episodes in a row kept no sample")
            && err.contains("bullet_marker")
            && err.contains("stopped_short"),
        "{err}"
    );
}

#[test]
fn random_pivoting_sequences_complete_every_action_on_every_pivoting_tool() {
    // One block of collection's random sequences (8 sequences of 5 actions) per pivoting tool,
    // on a block where the search without its restarts stopped at least one action short (31
    // stopped short over these tools' 40 blocks of run seed 11 then, 10 with the restarts:
    // docs/simulator.md, "Where the search stalls"). Every action of every sequence now reaches
    // an equilibrium; sequences the robot's force limit stops are discarded as such.
    let task = AnyTask::Pivoting(PivotingTask::load_default().unwrap());
    let catalogue = Catalogue::load_default().unwrap();
    let blocks = [
        ("brush", 0),
        ("rod_aluminium", 1),
        ("rod_hex_wood", 3),
        ("screwdriver", 0),
        ("spatula_metal", 1),
        ("spatula_silicone", 3),
        ("spatula_wood", 3),
        ("wrench", 0),
    ];
    let pivoting: Vec<_> = catalogue
        .by_kind(membrane_scene::ToolKind::Pivot)
        .map(|t| t.name.clone())
        .collect();
    assert_eq!(
        pivoting.len(),
        blocks.len(),
        "a block for every pivoting tool: {pivoting:?}"
    );
    for (name, b) in blocks {
        let tool = catalogue.tool(name).unwrap();
        let out = block(&task, tool, block_seed(11, name, b), 40, |l| l).unwrap();
        assert_eq!(out.samples.len(), 40, "{name}: {:?}", out.discarded);
        assert_eq!(
            out.discarded.get(membrane_tasks::collect::STOPPED_SHORT),
            None,
            "{name} block {b}: {:?}",
            out.discarded
        );
        assert!(
            out.samples.iter().all(|s| s.t1.label.unwrap().converged),
            "{name}"
        );
    }
}

#[test]
fn drawing_collection_draws_widths_that_grip_the_marker_and_every_action_completes() {
    // hex_marker's blocks 6 and 9 of run seed 0. Sampled over the paper's whole width range
    // (10-40 mm), two and three of their episodes ended at an action the world stopped short
    // (checked when the floor was chosen): a marker held by 0.6-5 N, pushed along the board,
    // sliding and turning through the fingers (docs/simulator.md). Drawn from the widths that
    // press each membrane 4 mm in, both blocks keep every episode to its end.
    let task = DrawingTask::load_default().unwrap();
    let cfg = task.config().collect;
    assert_eq!(cfg.min_squeeze_m, 0.004);
    let tool = Catalogue::load_default()
        .unwrap()
        .tool("hex_marker")
        .unwrap()
        .clone();
    let gripper = GripperModel::load_default().unwrap();
    let bounds = task.config().action_bounds;
    let floor_m =
        membrane_tasks::config::gripping_bounds(&bounds, &tool, &gripper, cfg.min_squeeze_m)
            .unwrap()
            .low()
            .grasp_width_m;
    assert!(floor_m > bounds.low().grasp_width_m + 1e-3, "{floor_m}");
    for k in [6, 9] {
        let seed = block_seed(0, &tool.name, k);
        let out = block(&AnyTask::Drawing(task.clone()), &tool, seed, 40, |l| l).unwrap();
        assert_eq!(out.samples.len(), 40);
        assert!(out.discarded.is_empty(), "block {k}: {:?}", out.discarded);
        for s in &out.samples {
            assert!(s.t1.label.unwrap().converged);
            assert!(
                s.action.grasp_width_m >= floor_m - 1e-9,
                "block {k} episode {} step {}: width {} m under the floor {floor_m} m",
                s.episode,
                s.step,
                s.action.grasp_width_m
            );
        }
    }
}
