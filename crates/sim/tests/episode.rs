//! Episodes through the backend: the state assembler on the simulator, `World::reset`
//! reproducibility, the robot's limits and the ink mask's board coordinates.

use membrane_core::math::{Pose3, Vector3};
use membrane_core::processing::CropWindow;
use membrane_core::state::{CROP_HEIGHT, CROP_WIDTH, POOLED_HEIGHT, POOLED_WIDTH};
use membrane_core::{
    ActionBounds, GripperAction, InHandPose, MembraneState, Robot, RobotLimits, Side,
    StateAssembler,
};
use membrane_scene::{GripperModel, ToolBuilder};
use membrane_sim::{InkMask, Oracle, SimCamera, SimConfig, SimWrenchSensor, World};
use std::f64::consts::PI;

fn bounds() -> ActionBounds {
    ActionBounds::new(
        GripperAction::new(0.010, -0.005, -0.005, -0.1),
        GripperAction::new(0.040, 0.005, 0.005, 0.1),
    )
    .unwrap()
}

fn start_pose() -> Pose3 {
    Pose3::translation(0.0, 0.0, 0.3) * Pose3::rotation(Vector3::x() * PI)
}

type Assembler = StateAssembler<SimCamera, SimWrenchSensor>;

fn assembler(oracle: &Oracle) -> Assembler {
    let backend = oracle.backend();
    StateAssembler::new(
        [
            backend.camera(Side::Left).unwrap(),
            backend.camera(Side::Right).unwrap(),
        ],
        backend.wrench_sensor(),
        CropWindow::default(),
    )
}

/// One short episode: references with the gripper open, a grasp, the bias, three actions.
fn episode(oracle: &Oracle, seed: u64) -> Vec<MembraneState> {
    oracle.reset(seed).unwrap();
    let mut robot = oracle.backend().robot(RobotLimits::reach(1.0).unwrap());
    let mut asm = assembler(oracle);
    robot.move_to(start_pose()).unwrap();
    asm.capture_references(2).unwrap();
    {
        let mut world = oracle.world().unwrap();
        let x = world.x_world_grasp();
        world
            .grasp(
                ToolBuilder::cylinder("marker", 0.12, 0.007)
                    .mass_kg(0.015)
                    .build()
                    .unwrap(),
                x,
                0.025,
                InHandPose::new(0.0, 0.005, 0.1),
            )
            .unwrap();
    }
    asm.bias_wrench().unwrap();
    let mut states = vec![asm.assemble(&mut robot).unwrap()];
    for a in [
        GripperAction::new(0.024, 0.002, 0.0, 0.05),
        GripperAction::new(0.023, 0.0, -0.002, -0.05),
    ] {
        robot.execute(bounds().clamp(a)).unwrap();
        states.push(asm.assemble(&mut robot).unwrap());
    }
    states
}

#[test]
fn assembler_yields_full_and_pooled_maps_of_the_grasp() {
    let world = World::new(
        SimConfig::soft_bubble().unwrap(),
        GripperModel::load_default().unwrap(),
        3,
    )
    .unwrap();
    let oracle = Oracle::new(world);
    let states = episode(&oracle, 1);
    let s = &states[0];
    for side in Side::BOTH {
        let full = &s.deformation[side.index()];
        let pooled = &s.pooled[side.index()];
        assert_eq!((full.width, full.height), (CROP_WIDTH, CROP_HEIGHT));
        assert_eq!((pooled.width, pooled.height), (POOLED_WIDTH, POOLED_HEIGHT));
        // The grasped marker presses each membrane inward by millimetres.
        let max = full.max().unwrap();
        assert!(max > 1e-3 && max < 0.02, "{side}: {max}");
    }
    assert!(s.stamp_ns >= s.wrench_stamp_ns && s.stamp_ns >= s.camera_stamps_ns[0]);
    assert!((s.grasp_width_m - 0.025).abs() < 1e-12);
    let truth = oracle.ground_truth().unwrap();
    assert!((states[2].grasp_width_m - 0.023).abs() < 1e-12);
    assert!(!truth.dropped);
}

#[test]
fn episodes_are_the_same_whatever_ran_before() {
    let fresh = Oracle::new(
        World::new(
            SimConfig::soft_bubble().unwrap(),
            GripperModel::load_default().unwrap(),
            99,
        )
        .unwrap(),
    );
    let a = episode(&fresh, 5);
    let used = Oracle::new(
        World::new(
            SimConfig::soft_bubble().unwrap(),
            GripperModel::load_default().unwrap(),
            7,
        )
        .unwrap(),
    );
    let other = episode(&used, 6);
    // States hold NaN (invalid pixels), so compare their exact text (Debug prints every float
    // in its shortest round-trip form, NaN as NaN).
    let text = |states: &[MembraneState]| format!("{states:?}");
    assert_ne!(
        text(&other),
        text(&a),
        "a different seed gives a different episode"
    );
    {
        // More history: extra frames, F/T reads and a release.
        let mut w = used.world().unwrap();
        w.render_both();
        w.read_ft();
        w.release();
    }
    let b = episode(&used, 5);
    assert!(
        text(&a) == text(&b),
        "episode 5 differs after other episodes ran"
    );
}

#[test]
fn robot_limits_bind_in_addition_to_the_task_bounds() {
    let oracle = Oracle::new(
        World::new(
            SimConfig::soft_bubble().unwrap(),
            GripperModel::load_default().unwrap(),
            1,
        )
        .unwrap(),
    );
    let limits = RobotLimits::new(
        Vector3::new(-1.0, -1.0, 0.25),
        Vector3::new(1.0, 1.0, 1.0),
        0.003,
        0.05,
        [0.0, 0.03],
    )
    .unwrap();
    let mut robot = oracle.backend().robot(limits);
    assert!(robot.move_to(Pose3::translation(0.0, 0.0, 0.1)).is_err());
    robot.move_to(start_pose()).unwrap();
    let before = robot.grasp_pose().unwrap();
    // The task allows 5 mm; the robot's step limit is 3 mm; no tool, so the grasp tracks.
    robot
        .execute(bounds().clamp(GripperAction::new(0.04, 0.005, 0.0, 0.1)))
        .unwrap();
    let after = robot.grasp_pose().unwrap();
    let moved = (after.translation.vector - before.translation.vector).norm();
    assert!((moved - 0.003).abs() < 1e-9, "{moved}");
    assert!((robot.gripper_width_m().unwrap() - 0.03).abs() < 1e-12);
    robot.set_width(0.01).unwrap();
    assert!((robot.gripper_width_m().unwrap() - 0.01).abs() < 1e-12);
    robot.hold().unwrap();
}

#[test]
fn ink_mask_is_addressed_in_board_metres() {
    let mask = InkMask::new([0.2, 0.1], 0.001);
    assert_eq!(mask.pixel_at(-0.1, -0.05), Some((0, 0)));
    assert_eq!(mask.pixel_at(0.0995, 0.0495), Some((199, 99)));
    assert_eq!(mask.pixel_at(0.1, 0.0), None);
    assert_eq!(mask.pixel_at(f64::NAN, 0.0), None);
    let (x, y) = mask.pixel_centre_m(0, 0);
    assert!((x + 0.0995).abs() < 1e-12 && (y + 0.0495).abs() < 1e-12);
    assert_eq!(mask.inked_at(0.0, 0.0), Some(false));
}

#[test]
fn the_hands_weight_is_compensated_as_the_wrist_turns() {
    // An empty hand in free air, the sensor zeroed, then the wrist turned by 0.5 rad about the
    // grasp axis: uncompensated, the 1.2 kg hand's weight shows as m g sin(0.5) = 5.6 N; with
    // the gripper URDF's payload it is gone but for the sensor's noise and drift.
    let world = World::new(
        SimConfig::soft_bubble().unwrap(),
        GripperModel::load_default().unwrap(),
        3,
    )
    .unwrap();
    let oracle = Oracle::new(world);
    let mut robot = oracle.backend().robot(RobotLimits::reach(1.0).unwrap());
    robot.move_to(start_pose()).unwrap();
    let gripper = GripperModel::load_default().unwrap();
    let mut plain = assembler(&oracle);
    let mut compensated = assembler(&oracle);
    for asm in [&mut plain, &mut compensated] {
        asm.capture_references(1).unwrap();
    }
    plain.bias_wrench().unwrap();
    compensated
        .bias_wrench_with_payload(&mut robot, gripper.payload())
        .unwrap();
    let at_bias = compensated.assemble(&mut robot).unwrap().wrench;
    assert!(at_bias.force_n.norm() < 0.2, "{at_bias:?}");
    for _ in 0..5 {
        robot
            .execute(bounds().clamp(GripperAction::new(0.02, 0.0, 0.0, 0.1)))
            .unwrap();
    }
    let raw = plain.assemble(&mut robot).unwrap().wrench;
    let expected_n = gripper.hand_mass_kg * 9.81 * 0.5f64.sin();
    assert!(
        (raw.force_n.norm() - expected_n).abs() < 0.1 * expected_n,
        "{raw:?} against {expected_n} N"
    );
    let w = compensated.assemble(&mut robot).unwrap().wrench;
    assert!(w.force_n.norm() < 0.2, "{w:?}");
    assert!(w.torque_nm.norm() < 0.02, "{w:?}");
    assert!(
        raw.torque_nm.norm() > 10.0 * w.torque_nm.norm(),
        "{raw:?} {w:?}"
    );
}
