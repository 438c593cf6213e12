//! Wrenches and timestamped wrench samples.

use crate::math::{Point3, Pose3, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// A force and a torque about the origin of some frame: newtons and newton metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wrench {
    /// Force, N.
    pub force_n: Vector3,
    /// Torque, N m.
    pub torque_nm: Vector3,
}

impl Wrench {
    /// A wrench from its force and torque.
    pub fn new(force_n: Vector3, torque_nm: Vector3) -> Self {
        Self { force_n, torque_nm }
    }

    /// `[fx, fy, fz, tx, ty, tz]`, the paper's 6-vector `w_t`.
    pub fn to_vector6(&self) -> Vector6 {
        Vector6::new(
            self.force_n.x,
            self.force_n.y,
            self.force_n.z,
            self.torque_nm.x,
            self.torque_nm.y,
            self.torque_nm.z,
        )
    }

    /// Inverse of [`Wrench::to_vector6`].
    pub fn from_vector6(v: &Vector6) -> Self {
        Self::new(
            Vector3::new(v[0], v[1], v[2]),
            Vector3::new(v[3], v[4], v[5]),
        )
    }
}

impl std::ops::Add for Wrench {
    type Output = Wrench;
    fn add(self, rhs: Wrench) -> Wrench {
        Wrench::new(self.force_n + rhs.force_n, self.torque_nm + rhs.torque_nm)
    }
}

impl std::ops::Sub for Wrench {
    type Output = Wrench;
    fn sub(self, rhs: Wrench) -> Wrench {
        Wrench::new(self.force_n - rhs.force_n, self.torque_nm - rhs.torque_nm)
    }
}

/// Standard gravity, m/s^2; gravity points along the world's -z.
pub const GRAVITY_M_PER_S2: f64 = 9.81;

/// The rigid load that hangs below a wrist F/T sensor (the hand: fingers, cameras, housings),
/// whose weight the sensor reads as the wrist turns.
///
/// A sensor zeroed at one orientation reads the change of this load's gravity wrench as the
/// wrist turns away from it: a 1.2 kg hand turned by 10 deg adds about 2 N along an axis that
/// was horizontal. [`crate::StateAssembler::bias_wrench_with_payload`] subtracts that change.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Payload {
    /// Mass, kg (0: nothing to compensate).
    pub mass_kg: f64,
    /// Centre of mass in the grasp frame, metres.
    pub com_grasp_m: Point3,
    /// Pose of the F/T sensor frame in the grasp frame.
    pub x_grasp_ft: Pose3,
}

impl Payload {
    /// No load.
    pub fn none() -> Self {
        Self {
            mass_kg: 0.0,
            com_grasp_m: Point3::origin(),
            x_grasp_ft: Pose3::identity(),
        }
    }

    /// The wrench the load's weight exerts on the sensor, in the sensor frame, with the grasp
    /// frame at `x_world_grasp` (world z up).
    pub fn gravity_wrench_ft(&self, x_world_grasp: &Pose3) -> Wrench {
        let x_world_ft = x_world_grasp * self.x_grasp_ft;
        let weight_ft = x_world_ft.rotation.inverse()
            * Vector3::new(0.0, 0.0, -self.mass_kg * GRAVITY_M_PER_S2);
        let com_ft = self.x_grasp_ft.inverse() * self.com_grasp_m;
        Wrench::new(weight_ft, com_ft.coords.cross(&weight_ft))
    }
}

/// One reading of a force/torque sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WrenchSample {
    /// The frame the wrench is expressed in, e.g. `ft_sensor`.
    pub frame_id: String,
    /// Sequence number (for Net F/T: the RDT sequence).
    pub seq: u64,
    /// Time on the sensor's clock, nanoseconds (0 when the sensor has none).
    pub stamp_sensor_ns: u64,
    /// Reception time on the host's clock, nanoseconds.
    pub stamp_host_ns: u64,
    /// The measured wrench.
    pub wrench: Wrench,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::UnitQuat;

    #[test]
    fn a_payload_weighs_on_the_sensor_as_the_wrist_turns() {
        let payload = Payload {
            mass_kg: 1.0,
            com_grasp_m: Point3::new(0.0, 0.0, -0.07),
            x_grasp_ft: Pose3::translation(0.0, 0.0, -0.1),
        };
        // Grasp z down (fingertips at the floor): the weight pulls along the sensor's +z, and
        // the centre of mass on the sensor's axis makes no torque.
        let down = Pose3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 0.5),
            UnitQuat::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let w = payload.gravity_wrench_ft(&down);
        assert!((w.force_n - Vector3::new(0.0, 0.0, GRAVITY_M_PER_S2)).norm() < 1e-12);
        assert!(w.torque_nm.norm() < 1e-12);
        // Turned by 90 deg about the grasp x axis: the weight lies along the sensor's y, and
        // the centre of mass 30 mm out along its z makes a torque about x.
        let side = Pose3::from_parts(
            nalgebra::Translation3::new(0.0, 0.0, 0.5),
            UnitQuat::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        );
        let w = payload.gravity_wrench_ft(&side);
        assert!((w.force_n - Vector3::new(0.0, -GRAVITY_M_PER_S2, 0.0)).norm() < 1e-12);
        let torque_x = 0.03 * GRAVITY_M_PER_S2;
        assert!(
            (w.torque_nm - Vector3::new(torque_x, 0.0, 0.0)).norm() < 1e-12,
            "{w:?}"
        );
        assert_eq!(Payload::none().gravity_wrench_ft(&side), Wrench::default());
    }
}
