//! Simulator presets (`assets/config/sim/*.toml`), loaded with serde.
//!
//! Every field is SI. A preset describes the sensor (membrane and grasp), the environment
//! contact, the robot's impedance and the sensors' noise; the gripper's frames come from
//! `membrane_scene::GripperModel`, optionally with the preset's own pad geometry.

use crate::error::{Error, Result};
use membrane_scene::BubbleGeometry;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A complete simulator preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Preset name (`soft-bubble`, `gelslim`).
    pub name: String,
    /// Replaces the gripper model's bubble geometry (a flat gel pad, say); `None` keeps it.
    #[serde(default)]
    pub pad_geometry: Option<PadGeometry>,
    /// The membrane (or gel) model.
    pub membrane: MembraneParams,
    /// In-hand friction and compliance.
    pub grasp: GraspParams,
    /// Environment contact.
    pub environment: EnvironmentParams,
    /// Robot impedance and substepping.
    pub robot: RobotParams,
    /// ToF camera model.
    pub camera: CameraParams,
    /// Wrist F/T sensor model.
    pub ft: FtParams,
}

/// Pad geometry overriding the gripper model's bubbles, and its width-to-gap map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PadGeometry {
    /// The pad's rest geometry.
    pub geometry: BubbleGeometry,
    /// Apex gap at commanded width 0, metres.
    pub apex_gap_at_zero_width_m: f64,
    /// Change of the apex gap per metre of commanded width.
    pub apex_gap_per_width: f64,
}

/// Membrane energy and solver parameters (see [`crate::membrane`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MembraneParams {
    /// Membrane tension `T`, N/m (about `p0 R / 2`).
    pub tension_n_per_m: f64,
    /// Local (Winkler) stiffness `k`, N/m^3: 0 for a latex bubble, large for a gel.
    pub local_stiffness_n_per_m3: f64,
    /// Gauge pressure `p0` of the gas, Pa.
    pub gauge_pressure_pa: f64,
    /// Atmospheric pressure, Pa.
    pub atmospheric_pressure_pa: f64,
    /// Gas volume `V0` at rest, m^3; 0 for no gas (a gel).
    pub gas_volume_m3: f64,
    /// Grid spacing, metres.
    pub grid_spacing_m: f64,
    /// Over-relaxation factor of PSOR, in (0, 2).
    pub sor_omega: f64,
    /// Sweep limit per solve.
    pub max_sweeps: usize,
    /// Stop when no node moves more than this in a sweep, metres.
    pub tolerance_m: f64,
}

/// In-hand grasp compliance and friction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspParams {
    /// Scale on the grasp's elastic shear and torsion stiffness derived from the membrane
    /// solve ([`crate::membrane::Membrane::grasp_stiffness`]: the tensioned membrane between
    /// the contact patch and the footprint rim, plus the gel's bulk shear); 1 uses the
    /// derivation as is. Friction does not enter the stiffness: it only sets where sliding
    /// starts.
    pub stiffness_scale: f64,
    /// Scale on the torsional friction radius computed from the pressure distribution
    /// (the pressure-weighted mean distance from the patch centre, `2/3 r_c` for a uniformly
    /// loaded disc); 1 uses it as is.
    pub torsion_radius_factor: f64,
    /// Below this total grip force the tool is dropped, N.
    pub min_grip_n: f64,
    /// Multiplies the tool's membrane friction coefficient (1 for latex).
    pub friction_scale: f64,
}

/// Environment contact (tool against table or board).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentParams {
    /// Penalty stiffness along the surface normal, N/m.
    pub normal_stiffness_n_per_m: f64,
    /// Stick stiffness along the surface, N/m.
    pub tangential_stiffness_n_per_m: f64,
    /// A marker tip pressing harder than this deposits ink, N.
    pub ink_force_threshold_n: f64,
    /// The force at which a marker draws its nominal ink width, N; pressing harder splays the
    /// felt, and the line widens as the contact patch of a compliant tip does,
    /// `(F / F_nominal)^(1/3)` (Hertz).
    pub ink_nominal_force_n: f64,
}

/// Cartesian impedance and substepping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotParams {
    /// Impedance stiffness along the grasp frame's y axis, N/m.
    pub stiffness_y_n_per_m: f64,
    /// Impedance stiffness along the grasp frame's z axis, N/m.
    pub stiffness_z_n_per_m: f64,
    /// Impedance stiffness about the grasp frame's x axis, N m/rad.
    pub stiffness_phi_nm_per_rad: f64,
    /// Largest translation per substep, metres.
    pub substep_m: f64,
    /// Largest rotation per substep, radians.
    pub substep_rad: f64,
    /// Largest width change per substep, metres.
    pub substep_width_m: f64,
    /// Simulated duration of one substep, seconds (sets timestamps).
    pub substep_duration_s: f64,
    /// Largest commanded grasp width an action may ask for, metres.
    #[serde(default = "default_max_width_m")]
    pub max_width_m: f64,
    /// Largest translation of one action, metres.
    #[serde(default = "default_max_step_m")]
    pub max_step_m: f64,
    /// Largest rotation of one action, radians.
    #[serde(default = "default_max_step_rad")]
    pub max_step_rad: f64,
    /// Largest number of substeps of one action (before any split).
    #[serde(default = "default_max_substeps")]
    pub max_substeps: usize,
}

fn default_max_width_m() -> f64 {
    0.06
}

fn default_max_step_m() -> f64 {
    0.1
}

fn default_max_step_rad() -> f64 {
    1.0
}

fn default_max_substeps() -> usize {
    200
}

/// ToF camera model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraParams {
    /// Depth noise standard deviation as a fraction of the distance.
    pub noise_fraction: f64,
    /// Pixels whose ray meets the membrane at more than this angle from its normal are
    /// invalid, radians.
    pub grazing_angle_rad: f64,
    /// Largest valid distance, metres.
    pub max_range_m: f64,
}

/// Wrist F/T sensor model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FtParams {
    /// White noise on each force axis, N.
    pub force_noise_n: f64,
    /// White noise on each torque axis, N m.
    pub torque_noise_nm: f64,
    /// Random-walk step of the force bias per sample, N.
    pub force_drift_n: f64,
    /// Random-walk step of the torque bias per sample, N m.
    pub torque_drift_nm: f64,
    /// Mass of the hand below the sensor (gripper and bubbles), kg; it hangs at the gripper
    /// URDF's centre of mass (`GripperModel::hand_com_grasp_m`).
    pub hand_mass_kg: f64,
}

impl SimConfig {
    /// Parses a preset from TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let cfg: SimConfig = toml::from_str(text).map_err(|e| Error::Config {
            path: origin.to_owned(),
            reason: e.to_string(),
        })?;
        cfg.validate().map_err(|e| Error::Config {
            path: origin.to_owned(),
            reason: e.to_string(),
        })?;
        Ok(cfg)
    }

    /// Loads a preset file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Config {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The `soft-bubble` preset, `config/sim/soft-bubble.toml` under
    /// [`membrane_scene::assets_dir`].
    pub fn soft_bubble() -> Result<Self> {
        Self::preset("soft-bubble")
    }

    /// The `gelslim` preset, `config/sim/gelslim.toml` under [`membrane_scene::assets_dir`].
    pub fn gelslim() -> Result<Self> {
        Self::preset("gelslim")
    }

    /// A preset by name: the file `config/sim/<name>.toml` under
    /// [`membrane_scene::assets_dir`] (`MEMBRANE_ASSETS` or the repository's `assets/`).
    pub fn preset(name: &str) -> Result<Self> {
        Self::preset_in(&membrane_scene::assets_dir(), name)
    }

    /// A preset by name from the assets directory `assets`: `config/sim/<name>.toml`; an
    /// unknown name lists the presets there.
    pub fn preset_in(assets: &Path, name: &str) -> Result<Self> {
        let dir = assets.join("config/sim");
        let path = dir.join(format!("{name}.toml"));
        let valid_name = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if valid_name && path.is_file() {
            return Self::load(&path);
        }
        let mut known: Vec<String> = std::fs::read_dir(&dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let p = e.path();
                let stem = p.file_stem()?.to_str()?.to_owned();
                (p.extension()? == "toml").then_some(stem)
            })
            .collect();
        known.sort();
        Err(Error::InvalidParameter {
            field: "preset".to_owned(),
            reason: format!(
                "unknown preset {name:?} (no {}); known: {}",
                path.display(),
                known.join(", ")
            ),
        })
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("membrane.tension_n_per_m", self.membrane.tension_n_per_m),
            ("membrane.grid_spacing_m", self.membrane.grid_spacing_m),
            ("membrane.tolerance_m", self.membrane.tolerance_m),
            ("grasp.stiffness_scale", self.grasp.stiffness_scale),
            (
                "grasp.torsion_radius_factor",
                self.grasp.torsion_radius_factor,
            ),
            ("grasp.friction_scale", self.grasp.friction_scale),
            (
                "environment.normal_stiffness_n_per_m",
                self.environment.normal_stiffness_n_per_m,
            ),
            (
                "environment.tangential_stiffness_n_per_m",
                self.environment.tangential_stiffness_n_per_m,
            ),
            (
                "environment.ink_nominal_force_n",
                self.environment.ink_nominal_force_n,
            ),
            ("robot.stiffness_y_n_per_m", self.robot.stiffness_y_n_per_m),
            ("robot.stiffness_z_n_per_m", self.robot.stiffness_z_n_per_m),
            (
                "robot.stiffness_phi_nm_per_rad",
                self.robot.stiffness_phi_nm_per_rad,
            ),
            ("robot.substep_m", self.robot.substep_m),
            ("robot.substep_rad", self.robot.substep_rad),
            ("robot.substep_width_m", self.robot.substep_width_m),
            ("robot.max_width_m", self.robot.max_width_m),
            ("robot.max_step_m", self.robot.max_step_m),
            ("robot.max_step_rad", self.robot.max_step_rad),
            ("camera.max_range_m", self.camera.max_range_m),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidParameter {
                    field: field.to_owned(),
                    reason: format!("must be positive and finite, got {v}"),
                });
            }
        }
        let non_negative = [
            (
                "membrane.local_stiffness_n_per_m3",
                self.membrane.local_stiffness_n_per_m3,
            ),
            (
                "membrane.gauge_pressure_pa",
                self.membrane.gauge_pressure_pa,
            ),
            (
                "membrane.atmospheric_pressure_pa",
                self.membrane.atmospheric_pressure_pa,
            ),
            ("membrane.gas_volume_m3", self.membrane.gas_volume_m3),
            ("grasp.min_grip_n", self.grasp.min_grip_n),
            (
                "environment.ink_force_threshold_n",
                self.environment.ink_force_threshold_n,
            ),
            ("robot.substep_duration_s", self.robot.substep_duration_s),
            ("camera.noise_fraction", self.camera.noise_fraction),
            ("ft.force_noise_n", self.ft.force_noise_n),
            ("ft.torque_noise_nm", self.ft.torque_noise_nm),
            ("ft.force_drift_n", self.ft.force_drift_n),
            ("ft.torque_drift_nm", self.ft.torque_drift_nm),
            ("ft.hand_mass_kg", self.ft.hand_mass_kg),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::InvalidParameter {
                    field: field.to_owned(),
                    reason: format!("must be non-negative and finite, got {v}"),
                });
            }
        }
        if !(self.membrane.sor_omega > 0.0 && self.membrane.sor_omega < 2.0) {
            return Err(Error::InvalidParameter {
                field: "membrane.sor_omega".to_owned(),
                reason: format!("must lie in (0, 2), got {}", self.membrane.sor_omega),
            });
        }
        if self.robot.max_substeps == 0 {
            return Err(Error::InvalidParameter {
                field: "robot.max_substeps".to_owned(),
                reason: "must be at least 1".to_owned(),
            });
        }
        if self.membrane.max_sweeps == 0 {
            return Err(Error::InvalidParameter {
                field: "membrane.max_sweeps".to_owned(),
                reason: "must be at least 1".to_owned(),
            });
        }
        let g = self.camera.grazing_angle_rad;
        if !(g > 0.0 && g < std::f64::consts::FRAC_PI_2) {
            return Err(Error::InvalidParameter {
                field: "camera.grazing_angle_rad".to_owned(),
                reason: format!("must lie in (0, pi/2), got {g}"),
            });
        }
        if let Some(pad) = &self.pad_geometry {
            let geo = pad.geometry;
            for (field, v) in [
                (
                    "pad_geometry.geometry.semi_axis_long_m",
                    geo.semi_axis_long_m,
                ),
                (
                    "pad_geometry.geometry.semi_axis_short_m",
                    geo.semi_axis_short_m,
                ),
                ("pad_geometry.geometry.apex_height_m", geo.apex_height_m),
                ("pad_geometry.geometry.camera_depth_m", geo.camera_depth_m),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(Error::InvalidParameter {
                        field: field.to_owned(),
                        reason: format!("must be positive and finite, got {v}"),
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_parse_and_bad_values_are_rejected() {
        let b = SimConfig::soft_bubble().unwrap();
        let g = SimConfig::gelslim().unwrap();
        assert!(g.membrane.tension_n_per_m > 10.0 * b.membrane.tension_n_per_m);
        let path = membrane_scene::assets_dir().join("config/sim/soft-bubble.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let bad = text.replace("tension_n_per_m = 77.0", "tension_n_per_m = -1.0");
        assert_ne!(bad, text);
        let err = SimConfig::from_toml_str(&bad, "bad.toml").unwrap_err();
        assert!(err.to_string().contains("tension_n_per_m"), "{err}");
        for name in ["digit", "../sim/gelslim", ""] {
            let err = SimConfig::preset(name).unwrap_err().to_string();
            assert!(err.contains("known: gelslim, soft-bubble"), "{err}");
        }
    }
}
