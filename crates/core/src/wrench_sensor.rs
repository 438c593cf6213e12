//! The [`WrenchSensor`] trait: a source of force/torque samples (Net F/T, simulator, replay).

use crate::error::Result;
use crate::wrench::WrenchSample;

/// Samples a software bias averages ([`WrenchSensor::bias`] of the simulated and the ROS 2
/// backends; the Net F/T driver's own count is in its configuration).
pub const BIAS_SAMPLES: usize = 10;

/// A six-axis force/torque sensor at the robot's wrist.
///
/// Contract:
/// - [`WrenchSensor::read`] blocks until the next sample (at most the driver's read timeout, then
///   [`crate::Error::Timeout`], or [`crate::Error::Device`] for a backend without one) and returns the wrench the hand exerts on the wrist, in newtons and
///   newton metres, in the frame named by [`WrenchSensor::frame_id`] (`ft_sensor`), with the bias
///   captured by the last [`WrenchSensor::bias`] removed.
/// - A sample the device flags as faulty is reported as an error ([`crate::Error::DeviceStatus`]
///   for a status word), never returned.
pub trait WrenchSensor: Send {
    /// The frame the wrenches are expressed in.
    fn frame_id(&self) -> &str;

    /// Blocks for and returns the next sample.
    fn read(&mut self) -> Result<WrenchSample>;

    /// Zeroes the sensor at the current load (tool weight, drift).
    fn bias(&mut self) -> Result<()>;
}

impl<T: WrenchSensor + ?Sized> WrenchSensor for Box<T> {
    fn frame_id(&self) -> &str {
        (**self).frame_id()
    }
    fn read(&mut self) -> Result<WrenchSample> {
        (**self).read()
    }
    fn bias(&mut self) -> Result<()> {
        (**self).bias()
    }
}
