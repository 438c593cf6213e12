//! The simulated backend as a task sees it: the sensors and arm of a simulated world behind
//! the hardware traits, a feeder that places tools in the hand, and the ground-truth labeller.
//! Data collection and the closed-loop episodes build their rigs here.

use membrane_core::math::Pose3;
use membrane_core::{GripperAction, InHandPose, Side};
use membrane_scene::{GripperModel, ToolModel};
use membrane_sim::{Oracle, SimCamera, SimConfig, SimRobot, SimWrenchSensor, World};
use membrane_tasks::rig::{Feeder, HiddenLabel, Label, Labeller, SensorRig};

/// The simulator's feeder: places tools in the hand and moves it through free space.
pub struct SimFeeder {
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
        // The feeding station: 0.3 m above where the hand is, clear of the surfaces.
        let mut x = w.x_world_grasp();
        x.translation.vector.z += 0.3;
        w.teleport(x);
        w.grasp(tool.clone(), x, width_m, InHandPose::new(q[0], q[1], q[2]))
            .map_err(sim_err)?;
        // Settle under gravity where it is.
        w.execute(GripperAction::new(width_m, 0.0, 0.0, 0.0))
            .map_err(sim_err)?;
        if w.dropped() {
            return Err(membrane_tasks::Error::Episode {
                reason: "the fed tool fell out of the hand".into(),
            });
        }
        Ok(())
    }

    fn move_to(&mut self, x_world_grasp: &Pose3) -> membrane_tasks::Result<()> {
        let mut w = self.oracle.world().map_err(sim_err)?;
        w.teleport(*x_world_grasp);
        // Settle where the hand arrived, as a robot's move does: a teleport keeps the grasp's
        // last equilibrium, solved at the feeding station with the hand pointing up, so the
        // wrist would read the tool's weight reversed (the start biases the sensor here, and
        // every later force read 2 m g low: 0.9 N for a 45 g marker; docs/control.md).
        let width = w.width_m();
        w.execute(GripperAction::new(width, 0.0, 0.0, 0.0))
            .map_err(sim_err)?;
        if w.dropped() {
            return Err(membrane_tasks::Error::Episode {
                reason: "the tool fell out of the hand on the move".into(),
            });
        }
        Ok(())
    }
}

/// Ground truth from the simulator.
pub struct SimLabeller {
    oracle: Oracle,
}

impl Labeller for SimLabeller {
    fn label(&mut self) -> Option<Label> {
        let w = self.oracle.world().ok()?;
        let g = w.ground_truth();
        Some(Label {
            in_hand: g.in_hand.map(|q| [q.y_m, q.z_m, q.theta_rad]),
            grip_n: g.grip_n,
            patch_area_m2: [g.contact[0].patch_area_m2, g.contact[1].patch_area_m2],
            env_force_world_n: [
                g.env_force_world_n.x,
                g.env_force_world_n.y,
                g.env_force_world_n.z,
            ],
            env_contact: g.env_contact_world.is_some(),
            slip_translation: g.slip_translation,
            slip_rotation: g.slip_rotation,
            env_sliding: g.env_sliding,
            dropped: g.dropped,
            converged: g.converged,
            hidden: g.hidden.map(|h| HiddenLabel {
                anchor_tool_m: h.anchor_tool_m,
                anchor_theta_rad: h.anchor_theta_rad,
                grasp_stiffness: h.grasp_stiffness.unwrap_or_default(),
                env_elastic_m: h.env_elastic_m,
                membrane_force_g: h.membrane_force_g,
                wrench_ft_true: w.true_wrench().to_vector6().into(),
            }),
        })
    }
}

/// The simulated rig: both cameras, the wrist sensor, the arm and the feeder.
pub type SimRig = SensorRig<SimCamera, SimWrenchSensor, SimRobot, SimFeeder>;

/// The parts of a simulated rig, for callers that wrap the sensors.
pub struct SimParts {
    /// Both cameras, left then right.
    pub cameras: [SimCamera; 2],
    /// The wrist sensor.
    pub wrench: SimWrenchSensor,
    /// The arm and gripper.
    pub robot: SimRobot,
    /// The feeder.
    pub feeder: SimFeeder,
    /// The ground-truth labeller.
    pub labeller: SimLabeller,
}

/// The world of a simulated rig: the default preset, `surface`, the hand empty, seeded with
/// `seed` ([`build_parts`] builds one; a sim bridge replaces its world with one per
/// collection block).
pub fn new_world(
    surface: &membrane_scene::Surface,
    gripper: &GripperModel,
    seed: u64,
) -> crate::Result<World> {
    let mut world = World::new(SimConfig::soft_bubble()?, gripper.clone(), seed)?;
    world.set_surface(Some(membrane_sim::InkedSurface::from_scene(
        surface.clone(),
    )));
    Ok(world)
}

/// The simulated arm's own safety limits: a 1 m workspace round the world origin (where the
/// surfaces are), wide enough that only the task's bounds shape the actions, and the wrist
/// force limit `max_wrist_force_n` (N; `f64::INFINITY` for none).
pub fn sim_limits(max_wrist_force_n: f64) -> crate::Result<membrane_core::RobotLimits> {
    Ok(membrane_core::RobotLimits::reach(1.0)?.with_max_wrist_force_n(max_wrist_force_n)?)
}

/// A simulated world with `surface`, seeded with `seed`: its sensors, arm, feeder and
/// labeller, and the oracle (the world's ground truth and ink). The arm has
/// [`sim_limits`] with the default wrist force limit
/// (`membrane_core::DEFAULT_MAX_WRIST_FORCE_N`).
pub fn build_parts(
    surface: &membrane_scene::Surface,
    gripper: &GripperModel,
    seed: u64,
) -> crate::Result<(SimParts, Oracle)> {
    let limits = sim_limits(membrane_core::DEFAULT_MAX_WRIST_FORCE_N)?;
    build_parts_with(surface, gripper, seed, limits)
}

/// [`build_parts`] with the arm's limits `limits`.
pub fn build_parts_with(
    surface: &membrane_scene::Surface,
    gripper: &GripperModel,
    seed: u64,
    limits: membrane_core::RobotLimits,
) -> crate::Result<(SimParts, Oracle)> {
    let oracle = Oracle::new(new_world(surface, gripper, seed)?);
    let backend = oracle.backend();
    let cameras = [backend.camera(Side::Left)?, backend.camera(Side::Right)?];
    let parts = SimParts {
        cameras,
        wrench: backend.wrench_sensor(),
        robot: backend.robot(limits),
        feeder: SimFeeder {
            oracle: oracle.clone(),
        },
        labeller: SimLabeller {
            oracle: oracle.clone(),
        },
    };
    Ok((parts, oracle))
}

/// A simulated world with `surface`, seeded with `seed`, behind a rig whose actions stay in
/// `bounds`. Returns the rig, its labeller and the oracle.
pub fn build_rig(
    surface: &membrane_scene::Surface,
    bounds: membrane_core::ActionBounds,
    gripper: &GripperModel,
    seed: u64,
) -> crate::Result<(SimRig, SimLabeller, Oracle)> {
    let limits = sim_limits(membrane_core::DEFAULT_MAX_WRIST_FORCE_N)?;
    build_rig_with(surface, bounds, gripper, seed, limits)
}

/// [`build_rig`] with the arm's limits `limits`.
pub fn build_rig_with(
    surface: &membrane_scene::Surface,
    bounds: membrane_core::ActionBounds,
    gripper: &GripperModel,
    seed: u64,
    limits: membrane_core::RobotLimits,
) -> crate::Result<(SimRig, SimLabeller, Oracle)> {
    let (p, oracle) = build_parts_with(surface, gripper, seed, limits)?;
    let rig = SensorRig::new(p.cameras, p.wrench, p.robot, p.feeder, bounds);
    Ok((rig, p.labeller, oracle))
}
