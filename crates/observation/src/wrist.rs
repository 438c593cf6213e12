//! What the wrist sensor says about a hypothesis of the in-hand pose: the torque about the grasp
//! axis that the tool's weight and the surface's push would put on it.
//!
//! The wrist sensor is zeroed with the tool in the hand ([`BiasReference`]), and the hand's own
//! weight is compensated as the wrist turns (`membrane_core::StateAssembler`), so a state's
//! wrench is, about the grasp origin,
//!
//! ```text
//! W = [m g_now + E,  c x m g_now + r x E] - [m g_bias,  c_bias x m g_bias]
//! ```
//!
//! with `g` gravity in the grasp frame now and at the bias, `c` the tool's centre of mass at the
//! pose (`c_bias` at the bias), `E` the surface's force on the tool and `r` where it acts. The
//! force part gives `E` whatever the pose; the torque part then depends on the pose through `c`
//! and `r`. A flat face turned within its plane leaves the membranes' fit flat, but moves the
//! surface's lever and the weight's; a round handle turned end for end fits the membranes as
//! well as the truth, but its centre of mass lies elsewhere (issue 25; `docs/observation.md`,
//! departure 12, for what the estimate does with it and what it measured).

use crate::contact::{Plane, clearance, project_to_contact_along};
use crate::surface::ToolSurface;
use membrane_core::math::{Point3, Pose3, UnitQuat, Vector3};
use membrane_core::{GRAVITY_M_PER_S2, Wrench};

/// Where the wrist sensor was zeroed: the grasp pose then and the tool's pose in the grasp frame
/// then (the estimate in free air). With the tool's mass and centre of mass this is the load the
/// zeroing took away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasReference {
    /// The grasp pose when the wrist sensor was zeroed, world frame (z up).
    pub x_world_grasp: Pose3,
    /// The tool's pose in the grasp frame then.
    pub x_grasp_tool: Pose3,
}

/// A state's wrist reading with what is needed to explain it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WristReading {
    /// The state's grasp pose, world frame (z up).
    pub x_world_grasp: Pose3,
    /// Where the sensor was zeroed.
    pub bias: BiasReference,
}

/// The tool's mass properties and the measured wrench in the grasp frame, ready to score poses.
#[derive(Debug, Clone, Copy)]
pub struct WristModel {
    mass_kg: f64,
    com_tool: Point3,
    /// Gravity's acceleration in the grasp frame now.
    g_now: Vector3,
    /// The surface's force on the tool, grasp frame, N.
    env_n: Vector3,
    /// The measured torque about the grasp x axis through the grasp origin, less the bias
    /// load's, N m.
    torque_x_nm: f64,
}

/// A pose this close to the surface touches it, metres (the contact projection's reach).
const TOUCH_M: f64 = 0.003;

/// Farther up to `reach_m`, it touches when the reading's surface force exceeds this, N (twice
/// the F/T sensor's force noise).
const TOUCH_N: f64 = 0.1;

/// Turns about the grasp x axis by which the surface's centre of pressure is sampled (as the
/// simulator does: a flat face pressed onto the surface pushes at its middle, not a corner).
const PRESSURE_TILT_RAD: f64 = 3.0 * std::f64::consts::PI / 180.0;

impl WristModel {
    /// The model of one reading: `wrench_ft` in the F/T frame at `x_grasp_ft`. `None` for a tool
    /// without mass or a non-finite reading.
    pub fn new(
        reading: &WristReading,
        wrench_ft: &Wrench,
        x_grasp_ft: &Pose3,
        mass_kg: f64,
        com_tool: Point3,
    ) -> Option<Self> {
        let finite = wrench_ft
            .force_n
            .iter()
            .chain(wrench_ft.torque_nm.iter())
            .all(|v| v.is_finite());
        if !(mass_kg > 0.0 && mass_kg.is_finite() && finite) {
            return None;
        }
        let down = Vector3::new(0.0, 0.0, -GRAVITY_M_PER_S2);
        let g_now = reading.x_world_grasp.rotation.inverse() * down;
        let g_bias = reading.bias.x_world_grasp.rotation.inverse() * down;
        let f_g = x_grasp_ft.rotation * wrench_ft.force_n;
        let t_g =
            x_grasp_ft.rotation * wrench_ft.torque_nm + x_grasp_ft.translation.vector.cross(&f_g);
        let c_bias = reading.bias.x_grasp_tool * com_tool;
        let bias_torque = c_bias.coords.cross(&(g_bias * mass_kg)).x;
        Some(Self {
            mass_kg,
            com_tool,
            g_now,
            env_n: f_g - mass_kg * (g_now - g_bias),
            torque_x_nm: t_g.x + bias_torque,
        })
    }

    /// The tool's weight, N.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg * self.g_now.norm()
    }

    /// The surface's force on the tool that the reading implies, N (whatever the pose).
    pub fn env_force_n(&self) -> f64 {
        self.env_n.norm()
    }

    /// The torque about the grasp axis that the tool at `x_grasp_tool` would put on the wrist,
    /// less the bias load's, N m (compare [`WristModel::measured_torque_nm`]). A pose within
    /// `reach_m` of `plane` is first slid along its axis onto it, as the contact projection
    /// does, and the surface's push acts at its lowest points, however light (at a tool's
    /// length 0.1 N is a torque above the sensor's noise, and the force noise alone is not:
    /// a tool that is in fact free is slid by at most `reach_m`, a torque error of its
    /// weight times that).
    pub fn predicted_torque_nm(
        &self,
        surface: &ToolSurface,
        x_grasp_tool: &Pose3,
        plane: Option<&Plane>,
        reach_m: f64,
        min_axis_incidence_rad: f64,
    ) -> f64 {
        let mut pose = *x_grasp_tool;
        let mut env_torque = 0.0;
        let gap = plane.map(|p| clearance(surface, &pose, p));
        if let (Some(plane), Some(gap)) = (plane, gap)
            && (gap < TOUCH_M || (gap < reach_m && self.env_n.norm() > TOUCH_N))
        {
            let axis = pose.rotation * Vector3::z();
            pose = project_to_contact_along(surface, &pose, plane, &axis, min_axis_incidence_rad).0;
            let mut r = Vector3::zeros();
            for tilt in [-PRESSURE_TILT_RAD, PRESSURE_TILT_RAD] {
                let dir = UnitQuat::from_axis_angle(&Vector3::x_axis(), tilt) * -plane.normal;
                r += (pose * surface.support_point(&(pose.rotation.inverse() * dir))).coords;
            }
            env_torque = (0.5 * r).cross(&self.env_n).x;
        }
        let c = pose * self.com_tool;
        let weight_torque = c.coords.cross(&(self.g_now * self.mass_kg)).x;
        weight_torque + env_torque
    }

    /// The measured torque about the grasp axis less the bias load's, N m.
    pub fn measured_torque_nm(&self) -> f64 {
        self.torque_x_nm
    }
}
