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
use membrane_core::processing::{CropWindow, Reference, avg_pool, crop, deformation};
use membrane_core::{
    DeformationMap, DepthCamera, GripperAction, MembraneState, Robot, Wrench, WrenchSensor,
};
use membrane_scene::ToolModel;

/// Pooling kernel from the 175x140 crop to 25x20.
pub const POOL: usize = 7;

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
pub struct SensorRig<C, W, R, F> {
    cameras: [C; 2],
    wrench: W,
    robot: R,
    feeder: F,
    window: CropWindow,
    references: Option<[Reference; 2]>,
    bounds: ActionBounds,
}

impl<C: DepthCamera, W: WrenchSensor, R: Robot, F: Feeder> SensorRig<C, W, R, F> {
    /// A rig from the left and right cameras, the wrist sensor, the robot and the feeder, with
    /// the default 175x140 crop; actions are clamped to the task's `bounds` before the robot
    /// (which enforces its own limits as well) executes them.
    pub fn new(cameras: [C; 2], wrench: W, robot: R, feeder: F, bounds: ActionBounds) -> Self {
        Self {
            cameras,
            wrench,
            robot,
            feeder,
            window: CropWindow::default(),
            references: None,
            bounds,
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

    /// Captures each bubble's undeformed reference from `frames` frames (the hand must be
    /// empty).
    pub fn capture_references(&mut self, frames: usize) -> Result<()> {
        let mut refs = Vec::with_capacity(2);
        for cam in &mut self.cameras {
            let mut cropped = Vec::with_capacity(frames);
            for _ in 0..frames.max(1) {
                cropped.push(crop(&cam.capture()?, &self.window)?);
            }
            refs.push(Reference::capture(&cropped)?);
        }
        let right = refs.pop();
        let left = refs.pop();
        match (left, right) {
            (Some(l), Some(r)) => self.references = Some([l, r]),
            _ => {
                return Err(Error::Episode {
                    reason: "reference capture returned no frames".into(),
                });
            }
        }
        Ok(())
    }

    /// Zeroes the wrist sensor at the current load.
    pub fn bias_wrench(&mut self) -> Result<()> {
        self.wrench.bias()?;
        Ok(())
    }

    /// Clamps `action` to the task's bounds, executes it and returns what was executed.
    pub fn execute(&mut self, action: GripperAction) -> Result<GripperAction> {
        let bounded = self.bounds.clamp(action);
        self.robot.execute(bounded)?;
        Ok(bounded.get())
    }

    /// Reads both cameras, the wrist sensor and the robot into a state.
    pub fn observe(&mut self) -> Result<Observed> {
        let Some(refs) = &self.references else {
            return Err(Error::Episode {
                reason: "observe before the references were captured".into(),
            });
        };
        let mut full = Vec::with_capacity(2);
        let mut stamp_ns = 0u64;
        let mut camera_stamps_ns = [0u64; 2];
        for ((cam, reference), cam_stamp) in self
            .cameras
            .iter_mut()
            .zip(refs)
            .zip(camera_stamps_ns.iter_mut())
        {
            let frame = cam.capture()?;
            *cam_stamp = frame.stamp_host_ns;
            stamp_ns = stamp_ns.max(frame.stamp_host_ns);
            full.push(deformation(reference, &crop(&frame, &self.window)?)?);
        }
        let pooled = [avg_pool(&full[0], POOL)?, avg_pool(&full[1], POOL)?];
        let sample = self.wrench.read()?;
        stamp_ns = stamp_ns.max(sample.stamp_host_ns);
        let right = full.pop();
        let left = full.pop();
        let (Some(left), Some(right)) = (left, right) else {
            return Err(Error::Episode {
                reason: "camera read returned no map".into(),
            });
        };
        Ok(Observed {
            state: MembraneState {
                deformation: [left, right],
                pooled: pooled.clone(),
                wrench: sample.wrench,
                x_world_grasp: self.robot.grasp_pose()?,
                grasp_width_m: self.robot.gripper_width_m()?,
                stamp_ns,
                camera_stamps_ns,
                wrench_stamp_ns: sample.stamp_host_ns,
            },
            pooled,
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

    /// Reads one wrench sample.
    pub fn read_wrench(&mut self) -> Result<Wrench> {
        Ok(self.wrench.read()?.wrench)
    }
}
