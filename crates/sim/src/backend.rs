//! The simulated backend: handles on one shared world that implement the `membrane-core`
//! traits, so a consumer cannot tell the simulator from a replay or a real robot.
//!
//! [`Oracle`] owns the world (ground truth, ink, placing the tool, [`World::reset`]) and hands
//! out a [`SimBackend`], which gives only what a controller may hold: the cameras, the wrist
//! sensor and a robot that enforces its [`RobotLimits`]. Nothing reachable from a
//! [`SimBackend`] exposes the ground truth or an unclamped `World::execute`.

use crate::error::{Error, Result};
use crate::world::{GroundTruth, InkMask, World};
use membrane_core::math::Pose3;
use membrane_core::{
    BoundedAction, CameraInfo, DepthCamera, DepthFrame, GripperAction, Robot, RobotLimits, Side,
    StepReport, WrenchSample, WrenchSensor,
};
use std::sync::{Arc, Mutex, MutexGuard};

/// The evaluation side of a simulated world: ground truth, ink, set-up and reset.
#[derive(Debug, Clone)]
pub struct Oracle {
    world: Arc<Mutex<World>>,
}

impl Oracle {
    /// Takes ownership of a world.
    pub fn new(world: World) -> Self {
        Self {
            world: Arc::new(Mutex::new(world)),
        }
    }

    /// The controller's handles on the same world.
    pub fn backend(&self) -> SimBackend {
        SimBackend {
            world: Arc::clone(&self.world),
        }
    }

    /// Locks the world for set-up (grasping or placing the tool, surfaces) or inspection.
    pub fn world(&self) -> Result<MutexGuard<'_, World>> {
        self.world.lock().map_err(|_| Error::Poisoned)
    }

    /// The simulator's ground truth now.
    pub fn ground_truth(&self) -> Result<GroundTruth> {
        Ok(self.world()?.ground_truth())
    }

    /// A copy of the surface's ink mask, if there is a surface.
    pub fn ink_mask(&self) -> Result<Option<InkMask>> {
        Ok(self.world()?.ink_mask().cloned())
    }

    /// Resets the world for the next episode ([`World::reset`]).
    pub fn reset(&self, seed: u64) -> Result<()> {
        self.world()?.reset(seed);
        Ok(())
    }
}

/// What a controller may hold of a simulated world: cameras, the wrist sensor, a limited robot.
#[derive(Debug, Clone)]
pub struct SimBackend {
    world: Arc<Mutex<World>>,
}

impl SimBackend {
    /// The ToF camera inside one bubble.
    pub fn camera(&self, side: Side) -> Result<SimCamera> {
        let info = lock(&self.world)?.renderer(side).info.clone();
        Ok(SimCamera {
            world: Arc::clone(&self.world),
            side,
            info,
        })
    }

    /// The wrist F/T sensor.
    pub fn wrench_sensor(&self) -> SimWrenchSensor {
        SimWrenchSensor {
            world: Arc::clone(&self.world),
        }
    }

    /// The robot, enforcing `limits` on every command.
    pub fn robot(&self, limits: RobotLimits) -> SimRobot {
        SimRobot {
            world: Arc::clone(&self.world),
            limits,
        }
    }
}

fn lock(world: &Mutex<World>) -> Result<MutexGuard<'_, World>> {
    world.lock().map_err(|_| Error::Poisoned)
}

/// A simulated PicoFlexx inside one bubble.
#[derive(Debug, Clone)]
pub struct SimCamera {
    world: Arc<Mutex<World>>,
    side: Side,
    info: CameraInfo,
}

impl DepthCamera for SimCamera {
    fn camera_info(&self) -> &CameraInfo {
        &self.info
    }

    fn capture(&mut self) -> membrane_core::Result<DepthFrame> {
        Ok(lock(&self.world)?.render(self.side, true))
    }
}

/// The simulated wrist F/T sensor.
#[derive(Debug, Clone)]
pub struct SimWrenchSensor {
    world: Arc<Mutex<World>>,
}

impl WrenchSensor for SimWrenchSensor {
    fn frame_id(&self) -> &str {
        "ft_sensor"
    }

    fn read(&mut self) -> membrane_core::Result<WrenchSample> {
        Ok(lock(&self.world)?.read_ft())
    }

    /// Zeroes on the mean of the next [`membrane_core::BIAS_SAMPLES`] reads, as the ROS 2
    /// backend does on the samples it receives ([`World::bias_ft_averaged`]).
    fn bias(&mut self) -> membrane_core::Result<()> {
        lock(&self.world)?.bias_ft_averaged(membrane_core::BIAS_SAMPLES);
        Ok(())
    }
}

/// The step to which the simulated robot resolves a commanded width and motion: 1e-9 (m, rad),
/// far below a real arm's encoders, far above the rounding of a pose's round trip.
pub const COMMAND_RESOLUTION: f64 = 1e-9;

fn resolve_command(a: GripperAction) -> GripperAction {
    let r = |v: f64| (v / COMMAND_RESOLUTION).round() * COMMAND_RESOLUTION;
    GripperAction::new(r(a.grasp_width_m), r(a.dy_m), r(a.dz_m), r(a.dphi_rad))
}

/// The simulated arm and gripper, enforcing its [`RobotLimits`].
#[derive(Debug, Clone)]
pub struct SimRobot {
    world: Arc<Mutex<World>>,
    limits: RobotLimits,
}

impl Robot for SimRobot {
    fn grasp_pose(&mut self) -> membrane_core::Result<Pose3> {
        Ok(lock(&self.world)?.x_world_grasp())
    }

    fn gripper_width_m(&mut self) -> membrane_core::Result<f64> {
        Ok(lock(&self.world)?.width_m())
    }

    fn limits(&self) -> RobotLimits {
        self.limits
    }

    /// Executes the action after [`RobotLimits::limit`], resolved to
    /// [`COMMAND_RESOLUTION`] (1 nm, 1 nrad): a command that crossed a transport as an
    /// absolute pose and came back as a relative motion (the ROS 2 sim bridge's) differs from
    /// the direct one in its last bits only, and becomes the same command. The wrist force
    /// limit ([`RobotLimits::max_wrist_force_n`]) acts on the force of the environment on the
    /// hand and the tool ([`World::execute_within`]).
    fn execute(&mut self, action: BoundedAction) -> membrane_core::Result<StepReport> {
        let mut world = lock(&self.world)?;
        let limited = self
            .limits
            .limit(&world.x_world_grasp_command(), &action.get());
        let r = world.execute_within(resolve_command(limited), self.limits.max_wrist_force_n())?;
        Ok(StepReport {
            force_limited: r.force_limited,
            peak_force_n: Some(r.peak_force_n),
        })
    }

    /// A straight move of the command (position interpolated, rotation slerped) in the
    /// preset's substeps, with the tool and environment interacting on the way; it stops where
    /// the wrist force reaches the limit, as [`Robot::execute`] does.
    fn move_to(&mut self, x_world_grasp: Pose3) -> membrane_core::Result<()> {
        if !self.limits.contains(&x_world_grasp.translation.vector) {
            return Err(membrane_core::Error::InvalidParameter {
                field: "x_world_grasp".to_owned(),
                reason: format!(
                    "target {:?} is outside the robot's workspace",
                    x_world_grasp.translation.vector.as_slice()
                ),
            });
        }
        let mut world = lock(&self.world)?;
        world.move_to_within(x_world_grasp, self.limits.max_wrist_force_n())?;
        let width = world.width_m();
        // Settle where the move ended, as an action does.
        world.execute(GripperAction::new(width, 0.0, 0.0, 0.0))?;
        Ok(())
    }

    fn set_width(&mut self, width_m: f64) -> membrane_core::Result<()> {
        let mut world = lock(&self.world)?;
        let limited = self.limits.limit(
            &world.x_world_grasp_command(),
            &GripperAction::new(width_m, 0.0, 0.0, 0.0),
        );
        world.execute(resolve_command(limited))?;
        Ok(())
    }

    /// Every motion of the simulated robot has settled when its call returns, so there is
    /// nothing in flight to stop: the command and the measured pose stay as they are.
    fn hold(&mut self) -> membrane_core::Result<()> {
        drop(lock(&self.world)?);
        Ok(())
    }
}
