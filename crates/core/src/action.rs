//! Gripper actions `(grasp_width_m, dy_m, dz_m, dphi_rad)` and their bounds.

use crate::error::Error;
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

/// The names of a [`GripperAction`]'s components, in [`GripperAction::to_array`] order.
pub const ACTION_FIELDS: [&str; 4] = ["grasp_width_m", "dy_m", "dz_m", "dphi_rad"];

/// Box bounds on a [`GripperAction`], componentwise `low <= a <= high`.
///
/// Validated when made ([`ActionBounds::new`]) and when deserialised: every bound finite and
/// `low <= high`, so [`ActionBounds::clamp`] never sees a NaN or an empty interval. The task
/// action spaces (the paper's drawing and pivoting boxes) are task configuration
/// (`assets/config/tasks/*.toml`, table `[action_bounds]`), not constants of this crate.
///
/// ```
/// use membrane_core::{ActionBounds, GripperAction};
///
/// let bounds = ActionBounds::new(
///     GripperAction::new(0.010, 0.0, -0.005, -0.1),
///     GripperAction::new(0.040, 0.020, 0.005, 0.1),
/// )?;
/// let clamped = bounds.clamp(GripperAction::new(0.1, 0.0, 0.0, 0.0));
/// assert_eq!(clamped.get().grasp_width_m, bounds.high().grasp_width_m);
/// assert!(ActionBounds::new(bounds.high(), bounds.low()).is_err());
/// # Ok::<(), membrane_core::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ActionBounds {
    low: GripperAction,
    high: GripperAction,
}

/// The unvalidated form [`ActionBounds`] deserialises through.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawActionBounds {
    low: GripperAction,
    high: GripperAction,
}

impl<'de> Deserialize<'de> for ActionBounds {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let raw = RawActionBounds::deserialize(deserializer)?;
        ActionBounds::new(raw.low, raw.high).map_err(serde::de::Error::custom)
    }
}

impl ActionBounds {
    /// Bounds from their corners; an error names the first component (`low.dz_m`, ...) that is
    /// not finite or whose low bound exceeds its high bound.
    pub fn new(low: GripperAction, high: GripperAction) -> crate::Result<Self> {
        let (lo, hi) = (low.to_array(), high.to_array());
        for i in 0..4 {
            for (which, v) in [("low", lo[i]), ("high", hi[i])] {
                if !v.is_finite() {
                    return Err(Error::InvalidParameter {
                        field: format!("action_bounds.{which}.{}", ACTION_FIELDS[i]),
                        reason: format!("{v} is not finite"),
                    });
                }
            }
            if lo[i] > hi[i] {
                return Err(Error::InvalidParameter {
                    field: format!("action_bounds.low.{}", ACTION_FIELDS[i]),
                    reason: format!("{} exceeds the high bound {}", lo[i], hi[i]),
                });
            }
        }
        Ok(Self { low, high })
    }

    /// The lower corner.
    pub fn low(&self) -> GripperAction {
        self.low
    }

    /// The upper corner.
    pub fn high(&self) -> GripperAction {
        self.high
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

    fn pivoting() -> ActionBounds {
        let d = std::f64::consts::PI / 6.0;
        ActionBounds::new(
            GripperAction::new(0.005, -0.040, -0.030, -d),
            GripperAction::new(0.040, 0.040, 0.020, d),
        )
        .unwrap()
    }

    proptest! {
        #[test]
        fn clamp_stays_inside(w in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64, p in -4.0..4.0f64) {
            let b = pivoting();
            let c = b.clamp(GripperAction::new(w, y, z, p)).get();
            prop_assert!(b.contains(&c));
        }
    }

    #[test]
    fn nan_is_replaced() {
        let b = pivoting();
        let c = b.clamp(GripperAction::new(f64::NAN, 0.0, 0.0, 0.0)).get();
        assert!((c.grasp_width_m - 0.0225).abs() < 1e-12);
    }

    #[test]
    fn invalid_bounds_are_errors_naming_the_field() {
        let lo = GripperAction::new(0.01, 0.0, -0.005, -0.1);
        let hi = GripperAction::new(0.04, 0.02, 0.005, 0.1);
        let nan = GripperAction {
            dz_m: f64::NAN,
            ..hi
        };
        let err = ActionBounds::new(lo, nan).unwrap_err().to_string();
        assert!(err.contains("action_bounds.high.dz_m"), "{err}");
        let inf = GripperAction {
            dphi_rad: f64::NEG_INFINITY,
            ..lo
        };
        let err = ActionBounds::new(inf, hi).unwrap_err().to_string();
        assert!(err.contains("action_bounds.low.dphi_rad"), "{err}");
        let err = ActionBounds::new(hi, lo).unwrap_err().to_string();
        assert!(err.contains("action_bounds.low.grasp_width_m"), "{err}");
    }

    /// Before validation, `nan` bounds deserialised and made `clamp` panic (`f64::clamp`).
    #[test]
    fn deserialising_invalid_bounds_is_an_error() {
        let json = r#"{"low": {"grasp_width_m": 0.01, "dy_m": 0.0, "dz_m": 0.0, "dphi_rad": 0.0},
                       "high": {"grasp_width_m": 0.005, "dy_m": 0.0, "dz_m": 0.0, "dphi_rad": 0.0}}"#;
        let err = serde_json::from_str::<ActionBounds>(json)
            .unwrap_err()
            .to_string();
        assert!(err.contains("action_bounds.low.grasp_width_m"), "{err}");
        let ok = json.replace("0.005", "0.02");
        let b: ActionBounds = serde_json::from_str(&ok).unwrap();
        assert_eq!(b.high().grasp_width_m, 0.02);
    }
}
