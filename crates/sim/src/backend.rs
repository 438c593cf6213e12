//! The simulated backend: handles sharing one world that implement the `membrane-sensors`
//! traits, so a consumer cannot tell the simulator from a replay or a real robot.

use crate::error::{Error, Result};
use crate::world::World;
use membrane_core::Side;
use membrane_core::math::Pose3;
use membrane_core::{
    ActionBounds, BoundedAction, CameraInfo, DepthCamera, DepthFrame, Robot, WrenchSample,
    WrenchSensor,
};
use std::sync::{Arc, Mutex, MutexGuard};

/// A world shared by the sensor and robot handles.
#[derive(Debug, Clone)]
pub struct SimBackend {
    world: Arc<Mutex<World>>,
}

impl SimBackend {
    /// Wraps a world.
    pub fn new(world: World) -> Self {
        Self {
            world: Arc::new(Mutex::new(world)),
        }
    }

    /// Locks the world for ground truth, set-up or direct control.
    pub fn world(&self) -> Result<MutexGuard<'_, World>> {
        self.world.lock().map_err(|_| Error::Poisoned)
    }

    /// The ToF camera inside one bubble.
    pub fn camera(&self, side: Side) -> Result<SimCamera> {
        let info = self.world()?.renderer(side).info.clone();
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

    /// The robot, clamping actions to `bounds`.
    pub fn robot(&self, bounds: ActionBounds) -> SimRobot {
        SimRobot {
            world: Arc::clone(&self.world),
            bounds,
        }
    }
}

fn lock(world: &Mutex<World>) -> membrane_core::Result<MutexGuard<'_, World>> {
    world.lock().map_err(|_| Error::Poisoned.into())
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

    fn bias(&mut self) -> membrane_core::Result<()> {
        lock(&self.world)?.bias_ft();
        Ok(())
    }
}

/// The simulated arm and gripper.
#[derive(Debug, Clone)]
pub struct SimRobot {
    world: Arc<Mutex<World>>,
    bounds: ActionBounds,
}

impl Robot for SimRobot {
    fn grasp_pose(&mut self) -> membrane_core::Result<Pose3> {
        Ok(lock(&self.world)?.x_world_grasp())
    }

    fn gripper_width_m(&mut self) -> membrane_core::Result<f64> {
        Ok(lock(&self.world)?.width_m())
    }

    fn action_bounds(&self) -> ActionBounds {
        self.bounds
    }

    fn execute(&mut self, action: BoundedAction) -> membrane_core::Result<()> {
        lock(&self.world)?.execute(action.get())?;
        Ok(())
    }
}
