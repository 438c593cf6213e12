//! Gripper actions `(grasp_width_m, dy_m, dz_m, dphi_rad)` and their bounds.

use serde::{Deserialize, Serialize};

/// One planar action of the paper: an absolute gripper width, a displacement of the grasp frame
/// in its own y-z plane and a rotation about its x axis (the grasp axis).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GripperAction {
    /// Commanded distance between the finger plates' reference, metres (absolute, not a delta).
    pub grasp_width_m: f64,
    /// Displacement along the grasp frame's y axis, metres.
    pub dy_m: f64,
    /// Displacement along the grasp frame's z axis, metres.
    pub dz_m: f64,
    /// Rotation about the grasp frame's x axis, radians.
    pub dphi_rad: f64,
}

impl GripperAction {
    /// An action from its four components.
    pub fn new(grasp_width_m: f64, dy_m: f64, dz_m: f64, dphi_rad: f64) -> Self {
        Self {
            grasp_width_m,
            dy_m,
            dz_m,
            dphi_rad,
        }
    }

    /// `[grasp_width_m, dy_m, dz_m, dphi_rad]`.
    pub fn to_array(&self) -> [f64; 4] {
        [self.grasp_width_m, self.dy_m, self.dz_m, self.dphi_rad]
    }

    /// Inverse of [`GripperAction::to_array`].
    pub fn from_array(a: [f64; 4]) -> Self {
        Self::new(a[0], a[1], a[2], a[3])
    }
}

/// Box bounds on a [`GripperAction`], componentwise `low <= a <= high`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionBounds {
    /// Lower bounds.
    pub low: GripperAction,
    /// Upper bounds.
    pub high: GripperAction,
}

impl ActionBounds {
    /// The paper's drawing action space: width 10-40 mm, dy 0-20 mm, dz -5..+5 mm
    /// (the paper's upper bound is the impedance offset; 5 mm here), dphi within pi/36.
    pub fn drawing() -> Self {
        let d = std::f64::consts::PI / 36.0;
        Self {
            low: GripperAction::new(0.010, 0.0, -0.005, -d),
            high: GripperAction::new(0.040, 0.020, 0.005, d),
        }
    }

    /// The paper's pivoting action space: width 5-40 mm, dy within 40 mm, dz -d_env..20 mm
    /// (`d_env_m` is the distance to the environment), dphi within pi/6.
    pub fn pivoting(d_env_m: f64) -> Self {
        let d = std::f64::consts::PI / 6.0;
        Self {
            low: GripperAction::new(0.005, -0.040, -d_env_m.abs(), -d),
            high: GripperAction::new(0.040, 0.040, 0.020, d),
        }
    }

    /// Clamps each component into the bounds. `NaN` components become the bound's midpoint,
    /// so nothing non-finite ever reaches a robot.
    pub fn clamp(&self, action: GripperAction) -> BoundedAction {
        let lo = self.low.to_array();
        let hi = self.high.to_array();
        let a = action.to_array();
        let mut out = [0.0; 4];
        for i in 0..4 {
            out[i] = if a[i].is_nan() {
                0.5 * (lo[i] + hi[i])
            } else {
                a[i].clamp(lo[i], hi[i])
            };
        }
        BoundedAction(GripperAction::from_array(out))
    }

    /// Whether `action` lies inside the bounds.
    pub fn contains(&self, action: &GripperAction) -> bool {
        let lo = self.low.to_array();
        let hi = self.high.to_array();
        action
            .to_array()
            .iter()
            .enumerate()
            .all(|(i, a)| *a >= lo[i] && *a <= hi[i])
    }

    /// The centre of the box (the paper's initial nominal action).
    pub fn mean(&self) -> GripperAction {
        let lo = self.low.to_array();
        let hi = self.high.to_array();
        GripperAction::from_array(std::array::from_fn(|i| 0.5 * (lo[i] + hi[i])))
    }
}

/// An action known to lie inside some [`ActionBounds`]; made only by [`ActionBounds::clamp`].
///
/// [`crate::Robot::execute`] takes this type, so an unclamped action cannot reach hardware.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundedAction(GripperAction);

impl BoundedAction {
    /// The clamped action.
    pub fn get(&self) -> GripperAction {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn clamp_stays_inside(w in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64, p in -4.0..4.0f64) {
            let b = ActionBounds::pivoting(0.03);
            let c = b.clamp(GripperAction::new(w, y, z, p)).get();
            prop_assert!(b.contains(&c));
        }
    }

    #[test]
    fn nan_is_replaced() {
        let b = ActionBounds::drawing();
        let c = b.clamp(GripperAction::new(f64::NAN, 0.0, 0.0, 0.0)).get();
        assert!((c.grasp_width_m - 0.025).abs() < 1e-12);
    }
}
