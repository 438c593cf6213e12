//! What an episode drives: two bubble cameras, the wrist F/T sensor and the robot (through the
//! hardware traits only), plus whoever feeds the tool into the hand, and an optional labeller.
//!
//! [`SensorRig`] turns the sensors into [`Observed`] states: per grasp it captures each
//! bubble's undeformed reference (the hand empty) and biases the F/T sensor; per state it
//! crops the frames to 175x140, subtracts the reference and pools 7x7 to 25x20.
//! The simulator's ground truth reaches an episode only through [`Labeller`], whose labels are
//! recorded beside the data and never read by a policy.

use crate::error::{Error, Result};
use membrane_core::ActionBounds;
use membrane_core::math::Pose3;
use membrane_core::processing::CropWindow;
use membrane_core::{
    DeformationMap, DepthCamera, GripperAction, MembraneState, Robot, WrenchSensor,
};
use membrane_core::{Payload, StateAssembler};
use membrane_observation::BiasReference;
use membrane_scene::ToolModel;

/// Pooling kernel from the 175x140 crop to 25x20.
pub const POOL: usize = 7;

/// How many windows the imprint must cover ([`Observed::imprint_depth_m`]).
pub const IMPRINT_WINDOWS: usize = 3;

/// Puts a tool into the hand and takes it out: a person on hardware, the oracle in simulation.
pub trait Feeder {
    /// Takes the tool out of the hand; the membranes relax.
    fn release(&mut self) -> Result<()>;
    /// Feeds `tool` into the empty hand at the in-hand pose `(y, z, theta)` and closes the
    /// gripper to `width_m`.
    fn feed(&mut self, tool: &ToolModel, width_m: f64, in_hand: [f64; 3]) -> Result<()>;
    /// Moves the hand to `x_world_grasp` through free space (set-up between episodes).
    fn move_to(&mut self, x_world_grasp: &Pose3) -> Result<()>;
}

/// Ground-truth labels of the current state (simulation only; recorded, never acted upon).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Label {
    /// True in-hand pose `(y, z, theta)`, `None` when no tool is held.
    pub in_hand: Option<[f64; 3]>,
    /// Grip force per bubble (left, right), N.
    pub grip_n: [f64; 2],
    /// Contact patch area per bubble, m^2.
    pub patch_area_m2: [f64; 2],
    /// Force of the environment on the tool, world frame, N.
    pub env_force_world_n: [f64; 3],
    /// The tool touches the environment.
    pub env_contact: bool,
    /// Translational slip of the grasp in the last step.
    pub slip_translation: bool,
    /// Torsional slip of the grasp in the last step.
    pub slip_rotation: bool,
    /// The environment contact slid.
    pub env_sliding: bool,
    /// The tool has dropped.
    pub dropped: bool,
    /// The simulator's last equilibrium solve converged.
    pub converged: bool,
    /// The mechanics' state beyond the pose, `None` without a held tool or without a
    /// simulator.
    pub hidden: Option<HiddenLabel>,
}

/// The simulator's in-hand state that the pose does not give (`membrane_sim::HiddenState`),
/// and the wrench the wrist would read without bias and noise: recorded so that a dataset
/// shows what decides an action's turn (`docs/simulator.md`, "What the world's state is").
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HiddenLabel {
    /// The tool-frame point `(y, z)` the membranes stick to, m.
    pub anchor_tool_m: [f64; 2],
    /// The tool angle at which the grasp's torsional spring is relaxed, rad.
    pub anchor_theta_rad: f64,
    /// The grasp's (shear N/m, torsion N m/rad) stiffness, zeros before the first substep.
    pub grasp_stiffness: [f64; 2],
    /// The environment contact's elastic tangential displacement, m.
    pub env_elastic_m: f64,
    /// The membranes' force on the tool `(y, z)` in the measured grasp frame, N, and their
    /// torque about the grasp axis, N m.
    pub membrane_force_g: [f64; 3],
    /// The load on the wrist in the F/T frame without bias or noise `(fx, fy, fz, tx, ty,
    /// tz)`, N and N m.
    pub wrench_ft_true: [f64; 6],
}

/// Gives ground-truth labels.
pub trait Labeller {
    /// The labels of the current state, `None` where there is no ground truth (hardware).
    fn label(&mut self) -> Option<Label>;
}

/// No ground truth (hardware, replay).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoLabels;

impl Labeller for NoLabels {
    fn label(&mut self) -> Option<Label> {
        None
    }
}

/// One observed state: full-resolution and pooled deformation maps, wrench, grasp pose, width.
#[derive(Debug, Clone, PartialEq)]
pub struct Observed {
    /// The membrane state with full-resolution maps (175x140, left then right).
    pub state: MembraneState,
    /// The pooled maps (25x20, left then right; `NaN` where a window had no valid pixel).
    pub pooled: [DeformationMap; 2],
    /// Where the wrist sensor was zeroed, when the rig knows the tool's pose then
    /// ([`SensorRig::note_bias_pose`]): the observation model reads the wrench against it.
    pub bias: Option<BiasReference>,
}

impl Observed {
    /// Largest finite pooled deformation over both membranes, metres (0 when none).
    pub fn max_pooled_deformation_m(&self) -> f64 {
        self.pooled
            .iter()
            .flat_map(|m| m.data_m.iter())
            .filter(|v| v.is_finite())
            .fold(0.0f32, |a, v| a.max(*v)) as f64
    }

    /// The tool's imprint as the drop detector reads it, metres: the [`IMPRINT_WINDOWS`]-th
    /// largest mean deformation among the [`POOL`] x [`POOL`] windows of both membranes'
    /// full-resolution maps (the pooling's windows) whose pixels are at least half valid.
    ///
    /// An empty hand shows only the cameras' noise. The pooled map's largest value
    /// ([`Observed::max_pooled_deformation_m`]) picks it up in the windows at the footprint's
    /// rim, which hold a few valid pixels whose mean is hardly averaged: up to 3.7 mm with the
    /// hand empty, above any usable drop threshold, so that detector kept dropped tools. Here
    /// a window averages at least half its pixels, and the imprint must cover several windows
    /// (a grasped tool's contact patch covers tens of them; noise peaks are isolated): with the
    /// hand empty it reads 0.4-0.55 mm, a held tool several millimetres (a thin blade held at
    /// a width meant for a thicker handle: 0.4-1 mm).
    pub fn imprint_depth_m(&self) -> f64 {
        self.imprint_depth_k_m(IMPRINT_WINDOWS)
    }

    /// The `k`-th largest window mean of [`Observed::imprint_depth_m`] (`k >= 1`), metres.
    pub fn imprint_depth_k_m(&self, k: usize) -> f64 {
        let mut windows = Vec::new();
        for m in &self.state.deformation {
            for wy in 0..m.height / POOL {
                for wx in 0..m.width / POOL {
                    let (mut sum, mut n) = (0.0f64, 0usize);
                    for y in wy * POOL..(wy + 1) * POOL {
                        let row = &m.data_m[y * m.width..(y + 1) * m.width];
                        for v in &row[wx * POOL..(wx + 1) * POOL] {
                            if v.is_finite() {
                                sum += f64::from(*v);
                                n += 1;
                            }
                        }
                    }
                    if 2 * n >= POOL * POOL {
                        windows.push(sum / n as f64);
                    }
                }
            }
        }
        windows.sort_by(|a, b| b.total_cmp(a));
        windows.get(k.max(1) - 1).copied().unwrap_or(0.0).max(0.0)
    }

    /// Largest finite full-resolution deformation over both membranes, metres (0 when none).
    pub fn max_deformation_m(&self) -> f64 {
        self.state
            .deformation
            .iter()
            .flat_map(|m| m.data_m.iter())
            .filter(|v| v.is_finite())
            .fold(0.0f32, |a, v| a.max(*v)) as f64
    }
}

/// The sensors, the robot and a feeder, assembled into states.
///
/// States come from `membrane-core`'s [`StateAssembler`], the one piece that turns camera
/// frames, the wrist sensor and the robot into `s_t` on every backend.
pub struct SensorRig<C: DepthCamera, W: WrenchSensor, R, F> {
    assembler: StateAssembler<C, W>,
    robot: R,
    feeder: F,
    bounds: ActionBounds,
    /// Where the wrist sensor was last zeroed with a known tool pose.
    bias: Option<BiasReference>,
}

impl<C: DepthCamera, W: WrenchSensor, R: Robot, F: Feeder> SensorRig<C, W, R, F> {
    /// A rig from the left and right cameras, the wrist sensor, the robot and the feeder, with
    /// the default 175x140 crop; actions are clamped to the task's `bounds` before the robot
    /// (which enforces its own limits as well) executes them.
    pub fn new(cameras: [C; 2], wrench: W, robot: R, feeder: F, bounds: ActionBounds) -> Self {
        Self {
            assembler: StateAssembler::new(cameras, wrench, CropWindow::default()),
            robot,
            feeder,
            bounds,
            bias: None,
        }
    }

    /// The feeder.
    pub fn feeder(&mut self) -> &mut F {
        &mut self.feeder
    }

    /// The robot.
    pub fn robot(&mut self) -> &mut R {
        &mut self.robot
    }

    /// Forgets the references and the bias compensation: the rig starts afresh, as a new rig
    /// over the same devices would (a data collection's next block).
    pub fn clear(&mut self) {
        self.assembler.clear();
        self.bias = None;
    }

    /// Captures each bubble's undeformed reference from `frames` frames (at least one; the hand
    /// must be empty).
    pub fn capture_references(&mut self, frames: usize) -> Result<()> {
        // An empty hand: whatever the sensor was zeroed holding is gone.
        self.bias = None;
        Ok(self.assembler.capture_references(frames.max(1))?)
    }

    /// Zeroes the wrist sensor at the current load, and from then on compensates the weight of
    /// `payload` (the hand below the sensor, [`membrane_scene::GripperModel::payload`]) as the
    /// wrist turns away from its orientation now.
    pub fn bias_wrench(&mut self, payload: Payload) -> Result<()> {
        self.bias = None;
        Ok(self
            .assembler
            .bias_wrench_with_payload(&mut self.robot, payload)?)
    }

    /// Records that the tool is held at `x_grasp_tool` (its estimate) where the wrist sensor
    /// was last zeroed, with the hand not moved since: later states carry where the sensor was
    /// zeroed ([`Observed::bias`]), so that the wrench, which reads the tool's weight less its
    /// weight at the bias, tells the observation model where the tool's mass lies.
    pub fn note_bias_pose(&mut self, x_grasp_tool: &Pose3) -> Result<BiasReference> {
        let reference = BiasReference {
            x_world_grasp: self.robot.grasp_pose()?,
            x_grasp_tool: *x_grasp_tool,
        };
        self.bias = Some(reference);
        Ok(reference)
    }

    /// Clamps `action` to the task's bounds, executes it and returns what was executed.
    pub fn execute(&mut self, action: GripperAction) -> Result<GripperAction> {
        Ok(self.execute_reported(action)?.0)
    }

    /// [`SensorRig::execute`], with the robot's report of the step (whether its wrist force
    /// limit stopped the motion).
    pub fn execute_reported(
        &mut self,
        action: GripperAction,
    ) -> Result<(GripperAction, membrane_core::StepReport)> {
        let bounded = self.bounds.clamp(action);
        let report = self.robot.execute(bounded)?;
        Ok((bounded.get(), report))
    }

    /// Reads both cameras, the wrist sensor and the robot into a state.
    pub fn observe(&mut self) -> Result<Observed> {
        if self.assembler.references().is_none() {
            return Err(Error::Episode {
                reason: "observe before the references were captured".into(),
            });
        }
        let state = self.assembler.assemble(&mut self.robot)?;
        Ok(Observed {
            pooled: state.pooled.clone(),
            state,
            bias: self.bias,
        })
    }

    /// The measured grasp pose.
    pub fn grasp_pose(&mut self) -> Result<Pose3> {
        Ok(self.robot.grasp_pose()?)
    }

    /// The measured gripper width, metres.
    pub fn width_m(&mut self) -> Result<f64> {
        Ok(self.robot.gripper_width_m()?)
    }
}
