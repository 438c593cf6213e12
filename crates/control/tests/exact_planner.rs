//! The planner proven apart from the learned models: with the simulator's own next state as the
//! dynamics (every sample of every horizon step played out on a copy of the world), MPPI turns
//! a tool in the hand to the pivoting goal.

use membrane_control::controller::{ControllerConfig, Measured, Planner, PlannerParts};
use membrane_control::methods::Method;
use membrane_control::sim_rig::build_rig;
use membrane_core::math::{pose_to_vector6, wrap_angle};
use membrane_core::{GripperAction, Wrench};
use membrane_dynamics::ToolCloud;
use membrane_dynamics::model::{DynamicsModel, StateKind};
use membrane_observation::{ObservationModel, ObservationSettings};
use membrane_scene::{Catalogue, GripperModel};
use membrane_sim::{Oracle, World};
use membrane_tasks::TaskName;
use membrane_tasks::pivoting::PivotingTask;
use membrane_tasks::task::{Task, estimate, surface_plane, task_state};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Tool-pose rows: `[y, z, theta | wrench (6) | grasp pose (6)]`.
const ROW: usize = 15;

/// The simulator as a dynamics model: a sample's first step starts from a copy of the world
/// as it is now, its later steps go on from its own copy.
struct ExactTurn {
    oracle: Oracle,
    copies: Vec<World>,
    last: Vec<f32>,
    wrench_now: Wrench,
}

impl DynamicsModel for ExactTurn {
    fn name(&self) -> &str {
        "exact"
    }

    fn state_kind(&self) -> StateKind {
        StateKind::ToolPose
    }

    fn set_tool(&mut self, _tool: &ToolCloud) -> membrane_dynamics::Result<()> {
        Ok(())
    }

    fn predict(
        &mut self,
        state: &[f32],
        action: &[f32],
        next_state: &mut [f32],
    ) -> membrane_dynamics::Result<()> {
        let k = action.len() / 4;
        let base = self.oracle.world().expect("world").clone();
        let restart = self.last.len() != state.len();
        if restart || self.copies.len() != k {
            self.wrench_now = base.true_wrench();
        }
        self.copies.resize(k, base.clone());
        for i in 0..k {
            let row = &state[i * ROW..(i + 1) * ROW];
            // A row that is not the last prediction of this sample starts a new sequence.
            if restart || row != &self.last[i * ROW..(i + 1) * ROW] {
                self.copies[i] = base.clone();
            }
            let a = &action[i * 4..(i + 1) * 4];
            let out = &mut next_state[i * ROW..(i + 1) * ROW];
            out.copy_from_slice(row);
            let world = &mut self.copies[i];
            let act = GripperAction::new(
                f64::from(a[0]),
                f64::from(a[1]),
                f64::from(a[2]),
                f64::from(a[3]),
            );
            // A copy whose tool fell earlier in the sequence keeps the fallen state below.
            if world.dropped() || world.execute(act).is_err() {
                continue;
            }
            let truth = world.ground_truth();
            let Some(q) = truth.in_hand else {
                // The tool fell: it has no in-hand angle, and no goal is reached from there.
                // The exact model says so with the angle farthest from every goal's (half a
                // turn away), instead of the unchanged state that made a drop look free.
                out[2] = row[2] + std::f32::consts::PI;
                continue;
            };
            out[0] = q.y_m as f32;
            out[1] = q.z_m as f32;
            out[2] = q.theta_rad as f32;
            // The measured (biased) wrench moved by the true change since now.
            let w = world.true_wrench().to_vector6() - self.wrench_now.to_vector6();
            for j in 0..6 {
                out[3 + j] = row[3 + j] + w[j] as f32;
            }
            let p = pose_to_vector6(&world.x_world_grasp());
            for j in 0..6 {
                out[9 + j] = p[j] as f32;
            }
        }
        self.last.clear();
        self.last.extend_from_slice(next_state);
        Ok(())
    }
}

#[test]
fn mppi_with_the_simulator_as_its_model_turns_the_tool_to_the_goal() {
    // A train tool and a test tool, each from its own seed's feed and goal.
    for (name, seed) in [("brush", 11), ("screwdriver", 12)] {
        turns_to_the_goal(name, seed);
    }
}

/// Runs at most 15 planned actions on `name`; the true in-hand angle must come within 4 deg
/// of the goal.
fn turns_to_the_goal(name: &str, seed: u64) {
    let task = PivotingTask::load_default().unwrap();
    let gripper = GripperModel::load_default().unwrap();
    let catalogue = Catalogue::load_default().unwrap();
    let tool = catalogue.tool(name).unwrap().clone();
    let settings = ObservationSettings::load_default().unwrap();
    let observer =
        ObservationModel::with_nominal_rest(&tool, gripper.clone(), settings.config_for(name))
            .unwrap();
    let (mut rig, _labeller, oracle) =
        build_rig(task.surface(), task.action_bounds(), &gripper, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let feed = task.sample_feed_angle(&mut rng);
    let goal = task.sample_goal_angle(&mut rng);
    let (mut episode, mut observed, mut est) = task
        .start_with(&mut rig, &tool, &observer, feed, goal, None, seed)
        .unwrap();
    let plane = surface_plane(task.surface()).unwrap();
    let truth_theta = |o: &Oracle| o.ground_truth().unwrap().in_hand.unwrap().theta_rad;
    let start_err = wrap_angle(goal - truth_theta(&oracle)).abs().to_degrees();

    let mut config = ControllerConfig::load_default()
        .unwrap()
        .for_task(TaskName::Pivoting);
    config.num_samples = 48;
    config.horizon = 2;
    let mut planner = Planner::new(PlannerParts {
        method: Method::ObjectPose,
        dynamics: Some(Box::new(ExactTurn {
            oracle: oracle.clone(),
            copies: Vec::new(),
            last: Vec::new(),
            wrench_now: Wrench::default(),
        })),
        codec: None,
        observer: &observer,
        cost: task.cost(&tool, &gripper).unwrap(),
        plane_world: plane,
        // The paper's whole width range: the shipped grip floor keeps the learned models'
        // plans within the widths their data hold, which an exact model does not need.
        bounds: task.action_bounds(),
        points_tool: &tool.points_tool,
        tool_name: &tool.name,
        config,
        seed,
    })
    .unwrap();

    let mut goals = Vec::new();
    let mut errors = Vec::new();
    for step in 0..15u64 {
        let xs = task_state(&observed, &est);
        task.goals(&episode, &xs, config.horizon, &mut goals);
        // The planner's goal is the true goal: the exact model predicts true poses.
        let measured = Measured {
            pooled: [&observed.pooled[0], &observed.pooled[1]],
            wrench_ft: observed.state.wrench,
            x_world_grasp: observed.state.x_world_grasp,
            grasp_width_m: observed.state.grasp_width_m,
            estimate: &est,
        };
        let plan = planner.plan(&measured, &goals).unwrap();
        rig.execute(plan.action).unwrap();
        observed = rig.observe().unwrap();
        if let Ok(e) = estimate(&observer, &observed, &plane, Some(&est.x_grasp_tool), step) {
            est = e;
        }
        let err = wrap_angle(goal - truth_theta(&oracle)).abs().to_degrees();
        errors.push(err);
        if err <= 4.0 {
            break;
        }
        let _ = task.update(&mut episode, &observed, None, step as usize + 1);
    }
    let last = *errors.last().unwrap();
    eprintln!("{name}: start {start_err:.1} deg from the goal, then {errors:.1?}");
    assert!(
        start_err > 20.0,
        "the goal is a real turn: {start_err:.1} deg"
    );
    assert!(
        last <= 4.0,
        "{name}: start {start_err:.1} deg from the goal, then {errors:.1?}"
    );
}
