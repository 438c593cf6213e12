//! Assembling the membrane state `s_t` from the hardware traits, the same way on the simulator,
//! a replayed log and hardware.
//!
//! [`StateAssembler`] owns both cameras and the wrist F/T sensor and keeps the per-grasp
//! references: the undeformed reference frame of each membrane ([`StateAssembler::capture_references`],
//! taken with nothing touching the membranes) and the F/T bias ([`StateAssembler::bias_wrench`],
//! taken with the tool in hand and nothing else touching it; with
//! [`StateAssembler::bias_wrench_with_payload`] the hand's weight is compensated as the wrist
//! turns). [`StateAssembler::assemble`] then
//! reads both cameras, the sensor and the robot and yields a [`MembraneState`] with full-resolution
//! (2x175x140) and pooled (2x25x20) maps.

use crate::camera::DepthCamera;
use crate::error::{Error, Result};
use crate::frame::DepthFrame;
use crate::math::Pose3;
use crate::processing::{CropWindow, Reference, avg_pool, crop, deformation};
use crate::robot::Robot;
use crate::side::Side;
use crate::state::{MembraneState, POOL};
use crate::wrench::{Payload, Wrench};
use crate::wrench_sensor::WrenchSensor;

/// Reads both cameras and the wrist F/T sensor, keeps the per-grasp references and assembles
/// [`MembraneState`]s.
pub struct StateAssembler<C: DepthCamera, W: WrenchSensor> {
    cameras: [C; 2],
    wrench: W,
    window: CropWindow,
    references: Option<[Reference; 2]>,
    /// The load compensated since the last bias, with its gravity wrench at the bias.
    gravity: Option<(Payload, Wrench)>,
}

impl<C: DepthCamera, W: WrenchSensor> StateAssembler<C, W> {
    /// An assembler over the cameras `[left, right]` and the wrist sensor, cropping with
    /// `window` (the default is the centred 175x140 window); no references yet.
    pub fn new(cameras: [C; 2], wrench: W, window: CropWindow) -> Self {
        Self {
            cameras,
            wrench,
            window,
            references: None,
            gravity: None,
        }
    }

    /// One camera.
    pub fn camera(&mut self, side: Side) -> &mut C {
        &mut self.cameras[side.index()]
    }

    /// The wrist sensor.
    pub fn wrench_sensor(&mut self) -> &mut W {
        &mut self.wrench
    }

    /// Forgets the references and the wrist sensor's load compensation, as a new assembler
    /// over the same sensors starts (the next grasp captures and biases again).
    pub fn clear(&mut self) {
        self.references = None;
        self.gravity = None;
    }

    /// The reference of each membrane (left, right), if captured.
    pub fn references(&self) -> Option<&[Reference; 2]> {
        self.references.as_ref()
    }

    /// Captures the undeformed reference of both membranes as the per-pixel mean of `frames`
    /// cropped frames each; call it with nothing touching the membranes, before each grasp.
    pub fn capture_references(&mut self, frames: usize) -> Result<()> {
        if frames == 0 {
            return Err(Error::InvalidParameter {
                field: "reference frames".to_owned(),
                reason: "at least one frame is needed".to_owned(),
            });
        }
        let mut refs = Vec::with_capacity(2);
        for camera in &mut self.cameras {
            let cropped = (0..frames)
                .map(|_| crop(&camera.capture()?, &self.window))
                .collect::<Result<Vec<DepthFrame>>>()?;
            refs.push(Reference::capture(&cropped)?);
        }
        let [left, right]: [Reference; 2] =
            refs.try_into().map_err(|_| Error::InvalidParameter {
                field: "references".to_owned(),
                reason: "two cameras give two references".to_owned(),
            })?;
        self.references = Some([left, right]);
        Ok(())
    }

    /// Zeroes the F/T sensor at its current load (the grasped tool's weight, drift); no
    /// gravity compensation afterwards (see [`StateAssembler::bias_wrench_with_payload`]).
    pub fn bias_wrench(&mut self) -> Result<()> {
        self.gravity = None;
        self.wrench.bias()
    }

    /// Zeroes the F/T sensor at its current load, and from then on subtracts the change of
    /// `payload`'s gravity wrench as the wrist turns away from the orientation it has now
    /// (read from `robot`): the states' wrench is then what the world exerts on the hand, plus
    /// the tool's weight as it hung at the bias. A payload of zero mass compensates nothing.
    pub fn bias_wrench_with_payload(
        &mut self,
        robot: &mut dyn Robot,
        payload: Payload,
    ) -> Result<()> {
        let x_world_grasp = robot.grasp_pose()?;
        // Checks the payload before the sensor is touched.
        self.compensate_payload(payload, &x_world_grasp)?;
        self.wrench.bias()
    }

    /// Compensates `payload`'s weight relative to the grasp pose `x_world_grasp_at_bias` the
    /// sensor was zeroed at, without zeroing it: for recorded wrenches, which were biased
    /// live (`ReplayWrench`), with the pose the live run biased at.
    pub fn compensate_payload(
        &mut self,
        payload: Payload,
        x_world_grasp_at_bias: &Pose3,
    ) -> Result<()> {
        if !(payload.mass_kg.is_finite() && payload.mass_kg >= 0.0) {
            return Err(Error::InvalidParameter {
                field: "payload mass_kg".to_owned(),
                reason: format!("must be finite and non-negative, got {}", payload.mass_kg),
            });
        }
        self.gravity = (payload.mass_kg > 0.0)
            .then(|| (payload, payload.gravity_wrench_ft(x_world_grasp_at_bias)));
        Ok(())
    }

    /// `wrench`, a reading of the sensor with the grasp frame at `x_world_grasp`, less the
    /// change of the compensated payload's weight since the bias (unchanged without one).
    pub fn compensate(&self, wrench: Wrench, x_world_grasp: &Pose3) -> Wrench {
        match &self.gravity {
            Some((payload, at_bias)) => {
                wrench - (payload.gravity_wrench_ft(x_world_grasp) - *at_bias)
            }
            None => wrench,
        }
    }

    /// Drops the references (after a release); [`StateAssembler::assemble`] fails until new
    /// ones are captured.
    pub fn clear_references(&mut self) {
        self.references = None;
    }

    /// Reads one frame per camera, one wrench sample and the robot's measured pose and width,
    /// and assembles `s_t`. Fails before [`StateAssembler::capture_references`].
    pub fn assemble(&mut self, robot: &mut dyn Robot) -> Result<MembraneState> {
        let Some(references) = &self.references else {
            return Err(Error::InvalidParameter {
                field: "references".to_owned(),
                reason: "capture_references must run before assemble".to_owned(),
            });
        };
        let mut full = Vec::with_capacity(2);
        let mut pooled = Vec::with_capacity(2);
        let mut camera_stamps_ns = [0u64; 2];
        for (i, camera) in self.cameras.iter_mut().enumerate() {
            let frame = camera.capture()?;
            camera_stamps_ns[i] = frame.stamp_host_ns;
            let map = deformation(&references[i], &crop(&frame, &self.window)?)?;
            pooled.push(avg_pool(&map, POOL)?);
            full.push(map);
        }
        let sample = self.wrench.read()?;
        let x_world_grasp = robot.grasp_pose()?;
        let grasp_width_m = robot.gripper_width_m()?;
        let pair = |mut v: Vec<_>| {
            let right = v.pop();
            let left = v.pop();
            left.zip(right).map(|(l, r)| [l, r])
        };
        let (Some(deformation), Some(pooled)) = (pair(full), pair(pooled)) else {
            return Err(Error::InvalidParameter {
                field: "deformation".to_owned(),
                reason: "two cameras give two maps".to_owned(),
            });
        };
        let stamp_ns = camera_stamps_ns[0]
            .max(camera_stamps_ns[1])
            .max(sample.stamp_host_ns);
        Ok(MembraneState {
            deformation,
            pooled,
            wrench: self.compensate(sample.wrench, &x_world_grasp),
            x_world_grasp,
            grasp_width_m,
            stamp_ns,
            camera_stamps_ns,
            wrench_stamp_ns: sample.stamp_host_ns,
        })
    }
}
