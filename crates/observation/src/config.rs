//! Parameters of the observation model, with the paper's defaults.
//!
//! Every struct is `serde` with `#[serde(default)]`, so a per-tool TOML table only needs the
//! fields it changes.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which pose parameters ICP estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum IcpVariant {
    /// Rotation about the grasp x axis and translation in the grasp y-z plane (the tasks are
    /// planar); the tool origin stays on the grasp plane `x = 0`.
    #[default]
    Planar,
    /// A full rigid transform.
    Se3,
}

/// Imprint extraction: which membrane pixels are taken to lie on the tool.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImprintConfig {
    /// A pixel is a candidate when its inward deformation is at least this, metres (paper: 3 mm).
    pub min_deformation_m: f64,
    /// Fraction of the candidates kept, the most deformed first (paper: the top 10 %; the
    /// default half, a departure: docs/observation.md, "The top fraction").
    pub top_fraction: f64,
    /// Points farther than this from the imprint cluster are dropped as noise, metres (paper:
    /// 15 mm). Distances are measured in the grasp y-z plane, so the two membranes' imprints,
    /// a tool width apart along the grasp axis, form one cluster.
    pub cluster_radius_m: f64,
    /// Upper bound on the points handed to ICP from *pooled* maps (the controller's 200
    /// predictions a step); the selected pixels are subsampled evenly in pixel order beyond it
    /// (a departure from the paper, for speed; 0 keeps all).
    pub max_points: usize,
    /// The same bound for full-resolution maps (the measured state, once a step), where more
    /// points average the ToF noise (0 keeps all, the default: 256 left a hex marker's
    /// estimate in free air 16 deg off where all points found it; docs/observation.md).
    pub max_points_full: usize,
    /// Fewest points a registration may run on.
    pub min_points: usize,
    /// Up to this many of *all* candidate pixels of *pooled* maps (deformed at least
    /// `min_deformation_m`, not only the top fraction), subsampled evenly, give the main axis of
    /// the ICP start (a departure from the paper, which takes it from the imprint: the top 10 %
    /// are a patch round the membrane apex whose shape follows the bubble more than the tool).
    /// 0 takes the axis from the imprint, as the paper does.
    pub axis_points: usize,
    /// The same bound for full-resolution maps.
    pub axis_points_full: usize,
}

impl Default for ImprintConfig {
    fn default() -> Self {
        Self {
            min_deformation_m: 0.003,
            top_fraction: 0.5,
            cluster_radius_m: 0.015,
            max_points: 48,
            max_points_full: 0,
            min_points: 6,
            axis_points: 192,
            axis_points_full: 512,
        }
    }
}

/// Point-to-point ICP.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcpConfig {
    /// Planar or full SE(3).
    pub variant: IcpVariant,
    /// Iterations (paper: 20). Fewer run when an update falls below the tolerances.
    pub iterations: usize,
    /// Half-width of the uniform random perturbation of the initial orientation about the
    /// imprint's main axis, radians, seeded per estimate. The paper draws it within 20 deg
    /// ([`ObservationConfig::paper`]); the default is 0 because the in-plane rotation is weakly
    /// constrained by a small imprint and the perturbation survives 20 iterations (see
    /// `docs/observation.md`).
    pub init_jitter_rad: f64,
    /// Depth of the Anderson acceleration of the iterates (0: plain ICP, at most 2).
    pub anderson_depth: usize,
    /// Stop when an update moves the tool by less than this, metres...
    pub tolerance_translation_m: f64,
    /// ... and rotates it by less than this, radians.
    pub tolerance_rotation_rad: f64,
    /// Also stop when a plain (unaccelerated) step lowers the squared error by less than this
    /// fraction (0: never).
    pub relative_tolerance: f64,
    /// Also stop when the inlier RMSE changes by less than this (metres, absolute) from one
    /// iterate to the next while the number of inliers stays the same: Open3D's
    /// `ICPConvergenceCriteria` rule (it compares absolute changes of inlier RMSE and
    /// fitness), for comparing the two on the same work. 0: never (the default).
    pub rmse_change_tolerance_m: f64,
    /// Correspondences farther apart than this are left out of the update (`None`: all count).
    pub max_correspondence_m: Option<f64>,
    /// Start from the caller's last estimate instead of the imprint when one is given.
    pub warm_start: bool,
    /// Direction in the grasp frame the tool axis (tool z, towards its working end) is assumed
    /// to point along when the imprint alone cannot tell (its main axis is sign-free).
    pub axis_prior_grasp: [f64; 3],
    /// Start each point's closest-point search on a kd-tree target (point clouds, mesh parts)
    /// from the distance to its neighbour of the last iteration. The neighbours are the same
    /// either way (exact search); `false` is the straightforward search from scratch, kept to
    /// check that and to time it.
    pub neighbour_hints: bool,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            variant: IcpVariant::Planar,
            iterations: 20,
            init_jitter_rad: 0.0,
            anderson_depth: 2,
            tolerance_translation_m: 1e-6,
            tolerance_rotation_rad: 1e-5,
            relative_tolerance: 1e-3,
            rmse_change_tolerance_m: 0.0,
            max_correspondence_m: None,
            warm_start: true,
            axis_prior_grasp: [0.0, 0.0, 1.0],
            neighbour_hints: true,
        }
    }
}

/// Contact detection and projection onto the contact manifold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactConfig {
    /// Contact is assumed when the wrench's force component along the environment normal
    /// exceeds this in magnitude, newtons (paper: 1.5 N).
    pub force_threshold_n: f64,
    /// Whether to project onto the contact manifold at all.
    pub enabled: bool,
    /// Slide the estimate along the tool's own axis (tool z) to reach the surface, rather than
    /// along the surface normal. Along the axis the fit to a tool of constant section does not
    /// change (the paper: "translated to have a shared point with the environment without
    /// compromising the ICP score"), and it is the direction the imprint cannot observe; along
    /// the normal, a tilted tool's unobserved along-axis error would turn into an error across
    /// its axis. Where the axis meets the surface at less than `min_axis_incidence_rad`, the
    /// normal is used.
    pub along_tool_axis: bool,
    /// Smallest angle between the tool axis and the surface for sliding along the axis, rad.
    pub min_axis_incidence_rad: f64,
    /// The tool touches the surface, whatever the wrench says, when the registered tool comes
    /// within this of it (or into it), metres; 0: contact from the wrench only (the paper's
    /// rule, [`ObservationConfig::paper`]).
    /// A touch with less force than the wrench can tell from its noise and from the tool's
    /// weight turning with the hand is seen only this way.
    pub reach_margin_m: f64,
    /// A force above `force_threshold_n` counts as the tool's contact only when the registered
    /// tool is within this of the surface, metres (0: always, the paper's rule): a force with the
    /// tool far above the surface is the hand or the membranes touching it.
    pub max_gap_m: f64,
}

impl Default for ContactConfig {
    fn default() -> Self {
        Self {
            force_threshold_n: 1.5,
            enabled: true,
            along_tool_axis: true,
            min_axis_incidence_rad: 15f64.to_radians(),
            reach_margin_m: 0.003,
            max_gap_m: 0.01,
        }
    }
}

/// Several registrations of one state, kept by how well the whole membrane agrees with each.
///
/// The imprint's ICP fit alone cannot tell a tool from itself turned end for end where its
/// section is the same both ways, nor see a flat face turn within its own plane. Each
/// hypothesis is scored by the ICP fit plus how far the tool would stand through the measured
/// membrane (a membrane cannot be inside the tool: where the tool at that pose would push the
/// membrane further than it is pushed, the pose is wrong) and into the environment surface (a
/// rigid surface cannot be passed through). Both follow from the tool's URDF geometry alone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HypothesesConfig {
    /// Register several hypotheses at all.
    pub enabled: bool,
    /// Also on warm-started pooled (predicted) maps; off keeps the controller's path (200
    /// estimates a step) at one registration. Measured maps and states without a warm start
    /// always get the hypotheses when `enabled`.
    pub pooled: bool,
    /// Register each hypothesis turned end for end too.
    pub flips: bool,
    /// The footprint (the fresh hypothesis' axis) is every pooled pixel deformed at least this
    /// fraction of the deepest one ...
    pub footprint_fraction: f64,
    /// ... and at least this, metres (above the pooled maps' noise).
    pub footprint_floor_m: f64,
    /// An imprint whose deepest pooled cell is shallower than this (a loose grip) is read on
    /// the pooled maps ...
    pub shallow_depth_m: f64,
    /// ... as the cells deformed at least this fraction of the deepest (and at least
    /// `footprint_floor_m`).
    pub shallow_fraction: f64,
    /// How far the tool may stand through the measured membrane before it counts, metres
    /// (the pooled maps' noise and the pooling's blur).
    pub penetration_tolerance_m: f64,
    /// Weight of the mean squared penetration against the mean squared ICP distance.
    pub penetration_weight: f64,
    /// How much more than the tool at a pose pushes a cell may be deformed before it counts
    /// as unexplained, metres (the membrane drapes around a contact).
    pub unexplained_tolerance_m: f64,
    /// Weight of the mean squared unexplained deformation (a flat face turned within its
    /// plane leaves part of the measured imprint without tool).
    pub unexplained_weight: f64,
    /// Turns tried about the grasp axis around the best hypothesis, each side, to refine the
    /// angle by the score (0: none) ...
    pub refine_steps: usize,
    /// ... this far apart, rad.
    pub refine_step_rad: f64,
    /// How far the tool may stand in the environment surface before it counts, metres.
    pub environment_tolerance_m: f64,
    /// Weight of the squared depth the tool stands in the environment surface (0: off, the
    /// shipped setting: in contact, a few degrees of angle error put the true hypothesis' far
    /// end into the surface by its lever arm, and the term then kept the pose turned end for
    /// end; docs/observation.md).
    pub environment_weight: f64,
    /// Two hypotheses whose tool axes differ by more than `gate_rad` and whose scores are
    /// within this ratio are ambiguous.
    pub ambiguity_ratio: f64,
    /// Hypotheses closer than this (tool axes, rad) are the same one.
    pub gate_rad: f64,
    /// Scores below this (metres, RMS) are all the same fit: noise.
    pub score_floor_m: f64,
    /// Touching a surface, of the hypotheses that fit, only those whose tool comes within
    /// this of the nearest one's distance to the surface are kept, metres (0: off).
    pub contact_band_m: f64,
    /// Given where the wrist sensor was zeroed ([`crate::WristReading`]): weight of the
    /// squared torque error by which a hypothesis misses the wrist's torque about the grasp
    /// axis (the tool's weight and the surface's push, `crate::wrist`), beyond
    /// `wrench_tolerance_nm` and in metres through `wrench_m_per_nm`, against the squared
    /// membrane scores (0: off). A round handle turned end for end fits the membranes as well
    /// as the truth, and a flat face turned within its plane leaves the fit flat; neither puts
    /// the tool's centre of mass and its end on the surface where the truth does.
    pub wrench_weight: f64,
    /// Metres of membrane fit that one N m of torque error counts as.
    pub wrench_m_per_nm: f64,
    /// Whether the torque error also enters the hypotheses' scores, so that it chooses
    /// between them (an end-for-end twin, say); off, it only turns each hypothesis within its
    /// fit's valley.
    pub wrench_in_score: bool,
    /// Torque errors this much worse than the best are noise, N m (the F/T sensor's torque
    /// noise plus its force noise times its distance from the grasp frame, a few times over).
    pub wrench_tolerance_nm: f64,
    /// A state whose best hypothesis still misses the torque by this much (the fingers
    /// touching the surface) is scored without the wrist, N m.
    pub wrench_gate_nm: f64,
    /// With the wrist, each hypothesis is first turned about the imprint's centre to where
    /// the fit and the wrist's torque agree best: this many turns each side ...
    pub wrench_refine_steps: usize,
    /// ... this far apart, rad, then twice more, each time a quarter as far apart.
    pub wrench_refine_step_rad: f64,
    /// ... among the turns whose membrane fit is within this of the hypothesis' own, metres
    /// (the membranes say the angle of a round section; only a flat face's is left open).
    pub wrench_valley_m: f64,
}

impl Default for HypothesesConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            pooled: false,
            flips: true,
            footprint_fraction: 0.4,
            footprint_floor_m: 0.0015,
            shallow_depth_m: 0.008,
            shallow_fraction: 0.6,
            penetration_tolerance_m: 0.001,
            penetration_weight: 1.0,
            unexplained_tolerance_m: 0.002,
            unexplained_weight: 0.0,
            refine_steps: 0,
            refine_step_rad: 2f64.to_radians(),
            environment_tolerance_m: 0.002,
            environment_weight: 0.0,
            ambiguity_ratio: 1.25,
            gate_rad: 20f64.to_radians(),
            score_floor_m: 0.0005,
            contact_band_m: 0.0,
            wrench_weight: 1.0,
            wrench_m_per_nm: 0.03,
            wrench_in_score: false,
            wrench_tolerance_nm: 0.02,
            wrench_gate_nm: 0.05,
            wrench_refine_steps: 6,
            wrench_refine_step_rad: 4f64.to_radians(),
            wrench_valley_m: 0.0001,
        }
    }
}

impl HypothesesConfig {
    /// One registration per state, as the paper.
    pub fn off() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }
}

/// Mesh and point-cloud tool surfaces are searched through a kd-tree of surface samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceConfig {
    /// Spacing of the samples drawn on triangle meshes, metres.
    pub mesh_sample_spacing_m: f64,
    /// Seed of the mesh sampling.
    pub mesh_sample_seed: u64,
}

impl Default for SurfaceConfig {
    fn default() -> Self {
        Self {
            mesh_sample_spacing_m: 0.0005,
            mesh_sample_seed: 0,
        }
    }
}

/// All parameters of the observation model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObservationConfig {
    /// Imprint extraction.
    pub imprint: ImprintConfig,
    /// Registration.
    pub icp: IcpConfig,
    /// Contact projection.
    pub contact: ContactConfig,
    /// Tool surface sampling.
    pub surface: SurfaceConfig,
    /// Several registration hypotheses per state.
    pub hypotheses: HypothesesConfig,
    /// Width of the pooled maps the controller predicts (paper: 25).
    pub pooled_width: usize,
    /// Height of the pooled maps the controller predicts (paper: 20).
    pub pooled_height: usize,
}

impl Default for ObservationConfig {
    fn default() -> Self {
        Self {
            imprint: ImprintConfig::default(),
            icp: IcpConfig::default(),
            contact: ContactConfig::default(),
            surface: SurfaceConfig::default(),
            hypotheses: HypothesesConfig::default(),
            pooled_width: 25,
            pooled_height: 20,
        }
    }
}

fn invalid(field: &str, reason: impl Into<String>) -> Error {
    Error::InvalidParameter {
        field: field.to_owned(),
        reason: reason.into(),
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be finite and positive, got {v}"),
        ))
    }
}

impl ObservationConfig {
    /// The paper's settings where they differ from the defaults: the initial orientation drawn
    /// within 20 deg of the imprint's main axis, plain (unaccelerated) ICP, the top 10 % of
    /// the candidates and no bound on the imprint points.
    pub fn paper() -> Self {
        let mut c = Self::default();
        c.imprint.top_fraction = 0.10;
        c.icp.init_jitter_rad = 20f64.to_radians();
        c.imprint.axis_points = 0;
        c.imprint.axis_points_full = 0;
        c.icp.anderson_depth = 0;
        c.imprint.max_points = 0;
        c.imprint.max_points_full = 0;
        c.hypotheses = HypothesesConfig::off();
        c.contact.reach_margin_m = 0.0;
        c.contact.max_gap_m = 0.0;
        c
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let i = &self.imprint;
        positive("imprint.min_deformation_m", i.min_deformation_m)?;
        if !(i.top_fraction > 0.0 && i.top_fraction <= 1.0) {
            return Err(invalid(
                "imprint.top_fraction",
                format!("must be in (0, 1], got {}", i.top_fraction),
            ));
        }
        positive("imprint.cluster_radius_m", i.cluster_radius_m)?;
        if i.min_points < 3 {
            return Err(invalid(
                "imprint.min_points",
                format!("must be at least 3, got {}", i.min_points),
            ));
        }
        for (name, m) in [
            ("imprint.max_points", i.max_points),
            ("imprint.max_points_full", i.max_points_full),
            ("imprint.axis_points", i.axis_points),
            ("imprint.axis_points_full", i.axis_points_full),
        ] {
            if m != 0 && m < i.min_points {
                return Err(invalid(
                    name,
                    format!("must be 0 or at least min_points, got {m}"),
                ));
            }
        }
        let c = &self.icp;
        if c.iterations == 0 {
            return Err(invalid("icp.iterations", "must be at least 1"));
        }
        if !(c.init_jitter_rad.is_finite() && c.init_jitter_rad >= 0.0) {
            return Err(invalid("icp.init_jitter_rad", "must be finite and >= 0"));
        }
        if !(c.tolerance_translation_m >= 0.0
            && c.tolerance_rotation_rad >= 0.0
            && c.relative_tolerance >= 0.0
            && c.rmse_change_tolerance_m >= 0.0)
        {
            return Err(invalid("icp.tolerance", "must be >= 0"));
        }
        if let Some(d) = c.max_correspondence_m {
            positive("icp.max_correspondence_m", d)?;
        }
        let a = c.axis_prior_grasp;
        let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        if !(n.is_finite() && n > 0.0) {
            return Err(invalid(
                "icp.axis_prior_grasp",
                "must be a finite non-zero vector",
            ));
        }
        if !(self.contact.force_threshold_n.is_finite() && self.contact.force_threshold_n >= 0.0) {
            return Err(invalid(
                "contact.force_threshold_n",
                "must be finite and >= 0",
            ));
        }
        let incidence = self.contact.min_axis_incidence_rad;
        if !(0.0..=std::f64::consts::FRAC_PI_2).contains(&incidence) {
            return Err(invalid(
                "contact.min_axis_incidence_rad",
                format!("must be in [0, pi/2], got {incidence}"),
            ));
        }
        if !(self.contact.reach_margin_m.is_finite()
            && self.contact.reach_margin_m >= 0.0
            && self.contact.max_gap_m.is_finite()
            && self.contact.max_gap_m >= 0.0)
        {
            return Err(invalid(
                "contact.reach_margin_m/max_gap_m",
                "must be finite and >= 0",
            ));
        }
        let h = &self.hypotheses;
        if !(h.footprint_fraction.is_finite() && (0.0..=1.0).contains(&h.footprint_fraction)) {
            return Err(invalid(
                "hypotheses.footprint_fraction",
                "must be in [0, 1]",
            ));
        }
        positive("hypotheses.footprint_floor_m", h.footprint_floor_m)?;
        if !(h.shallow_fraction.is_finite() && (0.0..=1.0).contains(&h.shallow_fraction)) {
            return Err(invalid("hypotheses.shallow_fraction", "must be in [0, 1]"));
        }
        if !(h.shallow_depth_m.is_finite() && h.shallow_depth_m >= 0.0) {
            return Err(invalid(
                "hypotheses.shallow_depth_m",
                "must be finite and >= 0",
            ));
        }
        for (field, v) in [
            (
                "hypotheses.penetration_tolerance_m",
                h.penetration_tolerance_m,
            ),
            ("hypotheses.penetration_weight", h.penetration_weight),
            (
                "hypotheses.unexplained_tolerance_m",
                h.unexplained_tolerance_m,
            ),
            ("hypotheses.unexplained_weight", h.unexplained_weight),
            ("hypotheses.refine_step_rad", h.refine_step_rad),
            (
                "hypotheses.environment_tolerance_m",
                h.environment_tolerance_m,
            ),
            ("hypotheses.environment_weight", h.environment_weight),
            ("hypotheses.gate_rad", h.gate_rad),
            ("hypotheses.score_floor_m", h.score_floor_m),
            ("hypotheses.contact_band_m", h.contact_band_m),
            ("hypotheses.wrench_weight", h.wrench_weight),
            ("hypotheses.wrench_m_per_nm", h.wrench_m_per_nm),
            ("hypotheses.wrench_tolerance_nm", h.wrench_tolerance_nm),
            ("hypotheses.wrench_gate_nm", h.wrench_gate_nm),
            (
                "hypotheses.wrench_refine_step_rad",
                h.wrench_refine_step_rad,
            ),
            ("hypotheses.wrench_valley_m", h.wrench_valley_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(field, "must be finite and >= 0"));
            }
        }
        if !(h.ambiguity_ratio.is_finite() && h.ambiguity_ratio >= 1.0) {
            return Err(invalid("hypotheses.ambiguity_ratio", "must be >= 1"));
        }
        positive(
            "surface.mesh_sample_spacing_m",
            self.surface.mesh_sample_spacing_m,
        )?;
        if self.pooled_width < 2 || self.pooled_height < 2 || self.pooled_width > 256 {
            return Err(invalid(
                "pooled_width/pooled_height",
                "must be at least 2 (width at most 256)",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_valid() {
        let c = ObservationConfig::default();
        c.validate().unwrap();
        assert_eq!(c.imprint.min_deformation_m, 0.003);
        assert_eq!(c.imprint.top_fraction, 0.5);
        assert_eq!(ObservationConfig::paper().imprint.top_fraction, 0.10);
        assert_eq!(c.imprint.cluster_radius_m, 0.015);
        assert_eq!(c.icp.iterations, 20);
        let p = ObservationConfig::paper();
        p.validate().unwrap();
        assert!((p.icp.init_jitter_rad.to_degrees() - 20.0).abs() < 1e-12);
        assert_eq!(c.contact.force_threshold_n, 1.5);
    }

    #[test]
    fn bad_values_are_rejected() {
        let mut c = ObservationConfig::default();
        c.imprint.top_fraction = 0.0;
        assert!(matches!(c.validate(), Err(Error::InvalidParameter { .. })));
        let mut c = ObservationConfig::default();
        c.icp.iterations = 0;
        assert!(c.validate().is_err());
        let mut c = ObservationConfig::default();
        c.imprint.min_deformation_m = f64::NAN;
        assert!(c.validate().is_err());
    }
}
