//! The simulated world that `membrane ros2 sim-bridge` serves, shared with the tests that run
//! the live backend against the bridge and compare it with the simulated backend.
//!
//! Two worlds: [`BridgeWorld`], a tool already grasped above the table (to try the topics and
//! record them), and [`TaskBridge`], the world of `membrane run --task T --backend sim` with the
//! same seed (the task's surface, the hand empty), whose feeder the episode drives over the
//! side channel of [`membrane_ros2::sim`]. Both publish their ground truth there.

use anyhow::Context;
use membrane_core::math::{Pose3, Vector3};
use membrane_core::{InHandPose, RobotLimits, Side};
use membrane_ros2::bridge::BridgeDevices;
use membrane_ros2::pose::{pose_from_array, pose_to_array};
use membrane_ros2::sim::{ContactTruth, FeederOp, InkRle, SimControl, WorldTruth};
use membrane_scene::{Catalogue, GripperModel, ToolModel};
use membrane_sim::{InkedSurface, Oracle, SimConfig, World};
use membrane_tasks::TaskName;
use membrane_tasks::rig::Feeder;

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
        world.set_surface(Some(InkedSurface::load("table")?));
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

/// The cameras, F/T sensor and robot of `oracle`'s world, for [`membrane_ros2::bridge::run`],
/// with its ground truth (its feeder refuses: the tool is grasped already).
pub fn bridge_devices(oracle: &Oracle) -> anyhow::Result<BridgeDevices> {
    let sim = oracle.backend();
    Ok(BridgeDevices {
        left: Box::new(sim.camera(Side::Left)?),
        right: Box::new(sim.camera(Side::Right)?),
        wrench: Box::new(sim.wrench_sensor()),
        robot: Box::new(sim.robot(bridge_limits()?)),
        sim: Some(Box::new(OracleControl {
            oracle: oracle.clone(),
            feeder: None,
            label: None,
        })),
    })
}

/// The world of one task's episode, as `--backend sim` builds it: the task's surface, the
/// simulator's default preset, the hand empty, seeded with the episode's seed; the tool is
/// fed by the episode's start protocol through the bridge's feeder. A data collection
/// (`cargo xtask collect --backend ros2`) replaces the world with a fresh one per block
/// ([`FeederOp::NewWorld`], the block's seed) and feeds any of the tools.
#[derive(Debug, Clone)]
pub struct TaskBridge {
    /// The task (its surface).
    pub task: TaskName,
    /// The tools the feeder may feed (at least one); the first is the episode's (its label).
    pub tools: Vec<ToolModel>,
    /// The episode's seed.
    pub seed: u64,
}

impl TaskBridge {
    /// The devices for [`membrane_ros2::bridge::run`] (the robot with the simulated backend's
    /// limits, so that the bridge executes what `--backend sim` executes) and the oracle.
    pub fn build(&self) -> anyhow::Result<(BridgeDevices, Oracle)> {
        let surface = self.task.load()?.surface().clone();
        let gripper = GripperModel::load_default()?;
        let first = self.tools.first().context("a task bridge needs a tool")?;
        // No force limit in the bridge's arm: the backend on the other side enforces its own
        // (`[limits] max_wrist_force_n`), as it would on a robot.
        let limits = membrane_control::sim_rig::sim_limits(f64::INFINITY)?;
        let (parts, oracle) =
            membrane_control::sim_rig::build_parts_with(&surface, &gripper, self.seed, limits)?;
        let [left, right] = parts.cameras;
        let devices = BridgeDevices {
            left: Box::new(left),
            right: Box::new(right),
            wrench: Box::new(parts.wrench),
            robot: Box::new(parts.robot),
            sim: Some(Box::new(OracleControl {
                oracle: oracle.clone(),
                feeder: Some(BridgeFeeder {
                    feeder: parts.feeder,
                    tools: self.tools.clone(),
                    surface,
                    gripper,
                }),
                label: Some(task_label(self.task, &first.name, self.seed)),
            })),
        };
        Ok((devices, oracle))
    }
}

/// How a [`TaskBridge`] labels its world in its ground truth (`membrane run --backend ros2`
/// compares it with its own task, tool and seed).
pub fn task_label(task: TaskName, tool: &str, seed: u64) -> String {
    format!("{task} episode of {tool}, seed {seed}")
}

/// A simulated world's side channel: its ground truth, and its feeder (`None`: feeding
/// refused).
struct OracleControl {
    oracle: Oracle,
    feeder: Option<BridgeFeeder>,
    label: Option<String>,
}

/// The feeder of a task's world: the tools it may feed, and what a fresh world is made of.
struct BridgeFeeder {
    feeder: membrane_control::sim_rig::SimFeeder,
    tools: Vec<ToolModel>,
    surface: membrane_scene::Surface,
    gripper: GripperModel,
}

impl SimControl for OracleControl {
    fn label(&self) -> Option<String> {
        self.label.clone()
    }

    fn world_truth(&mut self, with_ink: bool) -> Option<WorldTruth> {
        let g = self.oracle.ground_truth().ok()?;
        let f = g.env_force_world_n;
        let ink = if with_ink {
            self.oracle
                .ink_mask()
                .ok()
                .flatten()
                .map(|m| InkRle::from_mask(m.width_px, m.height_px, m.resolution_m, &m.data))
        } else {
            None
        };
        Some(WorldTruth {
            in_hand: g.in_hand.map(|q| [q.y_m, q.z_m, q.theta_rad]),
            x_world_grasp: pose_to_array(&g.x_world_grasp),
            x_world_grasp_command: pose_to_array(&g.x_world_grasp_command),
            env_force_world_n: [f.x, f.y, f.z],
            last_action_failed: g.last_action.failed,
            dropped: g.dropped,
            ink,
            contact: Some(ContactTruth {
                grip_n: g.grip_n,
                patch_area_m2: [g.contact[0].patch_area_m2, g.contact[1].patch_area_m2],
                env_contact: g.env_contact_world.is_some(),
                slip_translation: g.slip_translation,
                slip_rotation: g.slip_rotation,
                env_sliding: g.env_sliding,
                converged: g.converged,
            }),
        })
    }

    fn feed(&mut self, op: &FeederOp) -> Result<(), String> {
        let Some(b) = &mut self.feeder else {
            return Err(
                "this bridge serves a tool grasped already; start it with --task to feed tools"
                    .to_owned(),
            );
        };
        let r = match op {
            FeederOp::Release => b.feeder.release(),
            FeederOp::Feed {
                tool: name,
                width_m,
                in_hand,
            } => {
                let Some(tool) = b.tools.iter().find(|t| t.name == *name) else {
                    let names: Vec<&str> = b.tools.iter().map(|t| t.name.as_str()).collect();
                    return Err(format!(
                        "asked to feed {name}, but this bridge holds {} (its --tool)",
                        names.join(", ")
                    ));
                };
                b.feeder.feed(tool, *width_m, *in_hand)
            }
            FeederOp::MoveTo { x_world_grasp } => match pose_from_array(x_world_grasp) {
                Some(p) => b.feeder.move_to(&p),
                None => return Err("move_to: not a finite pose with a unit quaternion".into()),
            },
            FeederOp::NewWorld { seed } => {
                let world = membrane_control::sim_rig::new_world(&b.surface, &b.gripper, *seed)
                    .map_err(|e| e.to_string())?;
                let mut w = self.oracle.world().map_err(|e| e.to_string())?;
                *w = world;
                Ok(())
            }
        };
        r.map_err(|e| e.to_string())
    }
}
