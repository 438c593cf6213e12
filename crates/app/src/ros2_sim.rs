//! The simulated world that `membrane ros2 sim-bridge` serves, shared with the tests that run
//! the live backend against the bridge and compare it with the simulated backend.

use anyhow::Context;
use membrane_core::math::{Pose3, Vector3};
use membrane_core::{InHandPose, RobotLimits, Side};
use membrane_ros2::bridge::BridgeDevices;
use membrane_scene::{Catalogue, GripperModel};
use membrane_sim::{Oracle, SimConfig, Surface, World};

/// What the bridge's world is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeWorld {
    /// Simulator preset (`soft-bubble`, `gelslim`).
    pub preset: String,
    /// Tool of the catalogue, grasped fingertips-down.
    pub tool: String,
    /// Grasp width, metres.
    pub width_m: f64,
    /// Gap between the tool's lowest point and the table at the start, metres.
    pub gap_m: f64,
    /// Seed of the simulator's sensor noise.
    pub seed: u64,
}

impl Default for BridgeWorld {
    fn default() -> Self {
        Self {
            preset: "soft-bubble".to_owned(),
            tool: "bullet_marker".to_owned(),
            width_m: 0.028,
            gap_m: 0.004,
            seed: 0,
        }
    }
}

impl BridgeWorld {
    /// The world: the tool grasped fingertips-down above the table, settled under gravity,
    /// then placed `gap_m` above the table with the F/T sensor biased there (the commanded
    /// and the measured grasp pose agree at the start).
    pub fn build(&self) -> anyhow::Result<Oracle> {
        let catalogue = Catalogue::load_default().context("loading the tool catalogue")?;
        let tool = catalogue
            .tool(&self.tool)
            .with_context(|| format!("tool {}", self.tool))?
            .clone();
        let mut world = World::new(
            SimConfig::preset(&self.preset).with_context(|| format!("preset {}", self.preset))?,
            GripperModel::load_default()?,
            self.seed,
        )?;
        world.set_surface(Some(Surface::load("table")?));
        let fingertips_down = Pose3::translation(0.0, 0.0, 0.5)
            * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
        world
            .grasp(tool, fingertips_down, self.width_m, InHandPose::default())
            .with_context(|| format!("grasping {} at width {} m", self.tool, self.width_m))?;
        world
            .press_onto_surface(f64::INFINITY, self.gap_m, 0.0005, 0)
            .context("placing the tool above the table")?;
        Ok(Oracle::new(world))
    }
}

/// Limits that never bind in the bridge's world: the live backend applies the real ones before
/// it sends a command.
pub fn bridge_limits() -> anyhow::Result<RobotLimits> {
    Ok(RobotLimits::reach(10.0)?)
}

/// The cameras, F/T sensor and robot of `oracle`'s world, for [`membrane_ros2::bridge::run`].
pub fn bridge_devices(oracle: &Oracle) -> anyhow::Result<BridgeDevices> {
    let sim = oracle.backend();
    Ok(BridgeDevices {
        left: Box::new(sim.camera(Side::Left)?),
        right: Box::new(sim.camera(Side::Right)?),
        wrench: Box::new(sim.wrench_sensor()),
        robot: Box::new(sim.robot(bridge_limits()?)),
    })
}
