//! Wrenches and timestamped wrench samples.

use crate::math::{Vector3, Vector6};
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
