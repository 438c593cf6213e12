//! The paper's Sec. 4.1 sensor comparison: Soft Bubble vs GelSlim in two in-contact motions.
//!
//! A probe (a 14 mm capsule, so its end rolls on the table) is held fingertips-down above a table, its end `lever_m` below the grasp
//! centre, with the same commanded width for both presets.
//! - (b) *pressing*: from first contact the grasp moves down along its z axis (the tool axis);
//! - (a) *tangential*: the probe is pressed to `preload_n`, then the grasp moves along its y axis
//!   (in the grasp plane) while the normal force is held at the preload by small z corrections.
//!
//! Motions run in 1 mm actions; steady-state samples are taken every `increment_m` (5 mm).
//! Per sample: the axial (pressing) or tangential force of the table on the probe, the
//! deformation (mean of the 5% most-deformed pixels of both cameras' noise-free deflection) and
//! the in-hand tool angle. Summaries: the largest deformation, the largest in-hand rotation
//! during the tangential motion, the displacement at which the grasp first slips in the pressing
//! motion, and the initial force slope of the pressing motion.

use crate::config::SimConfig;
use crate::error::Result;
use crate::surface::InkedSurface;
use crate::world::World;
use membrane_core::GripperAction;
use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::math::{Pose3, Vector3};
use membrane_scene::{GripperModel, ToolBuilder};
use serde::{Deserialize, Serialize};

/// Protocol parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CompareConfig {
    /// Sampling increment, metres (the paper's 5 mm).
    pub increment_m: f64,
    /// Total pressing displacement, metres.
    pub pressing_range_m: f64,
    /// Total tangential displacement, metres.
    pub tangential_range_m: f64,
    /// Normal force held during the tangential motion, N.
    pub preload_n: f64,
    /// Commanded gripper width for both presets, metres.
    pub width_m: f64,
    /// Distance from the grasp centre to the probe's end, metres.
    pub lever_m: f64,
    /// Seed of the worlds.
    pub seed: u64,
}

impl Default for CompareConfig {
    fn default() -> Self {
        Self {
            increment_m: 0.005,
            pressing_range_m: 0.030,
            tangential_range_m: 0.030,
            preload_n: 2.0,
            width_m: 0.035,
            lever_m: 0.060,
            seed: 0,
        }
    }
}

impl CompareConfig {
    /// A shorter run for tests (20 mm each way).
    pub fn reduced() -> Self {
        Self {
            pressing_range_m: 0.020,
            tangential_range_m: 0.025,
            ..Self::default()
        }
    }
}

/// One steady-state sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Commanded displacement since the start of the motion, metres.
    pub displacement_m: f64,
    /// Force of the table on the probe along the motion, N.
    pub force_n: f64,
    /// Mean of the 5% most-deformed pixels, metres.
    pub deformation_m: f64,
    /// In-hand tool angle change since the start of the motion, degrees.
    pub tool_angle_deg: f64,
    /// Whether the grasp slipped (in hand) during the last millimetre.
    pub slipping: bool,
    /// Whether the probe's end slid on the table during the last millimetre.
    pub env_sliding: bool,
}

/// Where the tool slipped during the tangential motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SlipLocation {
    /// In the grasp: the tool slid or turned against the membranes (more 1 mm steps than at
    /// the surface).
    Hand,
    /// At the surface: the tool's end slid on the table.
    Surface,
    /// Neither.
    None,
}

/// The summary figures per sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorSummary {
    /// Largest deformation over both motions, metres.
    pub max_deformation_m: f64,
    /// Largest in-hand rotation during the tangential motion, degrees.
    pub tool_rotation_deg: f64,
    /// Pressing displacement at which the grasp first slips (1 mm resolution), metres; the
    /// whole range if it never does.
    pub slip_onset_m: f64,
    /// Initial slope of the pressing force (first increment), N/m.
    pub force_slope_n_per_m: f64,
    /// Where the tool slipped during the tangential motion.
    pub slip_location: SlipLocation,
    /// 1 mm steps of the tangential motion with the grasp at its friction limit.
    pub hand_slip_steps: usize,
    /// 1 mm steps of the tangential motion with the tool's end sliding on the table.
    pub surface_slip_steps: usize,
}

/// One sensor's curves and summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorRun {
    /// Preset name.
    pub preset: String,
    /// Pressing motion samples.
    pub pressing: Vec<Sample>,
    /// Tangential motion samples.
    pub tangential: Vec<Sample>,
    /// Summary.
    pub summary: SensorSummary,
}

/// The JSON written by `cargo xtask compare-sensors`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CompareSummary {
    /// Soft Bubble figures.
    #[serde(rename = "soft-bubble")]
    pub soft_bubble: SensorSummary,
    /// GelSlim figures.
    pub gelslim: SensorSummary,
}

/// Both runs.
#[derive(Debug, Clone, PartialEq)]
pub struct CompareReport {
    /// The Soft Bubble run.
    pub soft_bubble: SensorRun,
    /// The GelSlim run.
    pub gelslim: SensorRun,
}

impl CompareReport {
    /// The JSON summary.
    pub fn summary(&self) -> CompareSummary {
        CompareSummary {
            soft_bubble: self.soft_bubble.summary,
            gelslim: self.gelslim.summary,
        }
    }

    /// The paper's observations (deformation, in-hand rotation, slip onset, force slope, where
    /// the tool slips), each with whether it holds.
    pub fn observations(&self) -> Vec<(String, bool)> {
        let b = self.soft_bubble.summary;
        let g = self.gelslim.summary;
        vec![
            (
                format!(
                    "bubble deformation {:.2} mm >= 10x gelslim {:.3} mm, gelslim < 1 mm",
                    b.max_deformation_m * 1e3,
                    g.max_deformation_m * 1e3
                ),
                b.max_deformation_m >= 10.0 * g.max_deformation_m && g.max_deformation_m < 1e-3,
            ),
            (
                format!(
                    "bubble tool rotation {:.1} deg is about 25 deg (15-35)",
                    b.tool_rotation_deg
                ),
                (15.0..=35.0).contains(&b.tool_rotation_deg),
            ),
            (
                format!(
                    "gelslim slips at {:.0} mm, before the bubble at {:.0} mm",
                    g.slip_onset_m * 1e3,
                    b.slip_onset_m * 1e3
                ),
                g.slip_onset_m < b.slip_onset_m,
            ),
            (
                format!(
                    "bubble force slope {:.0} N/m below gelslim {:.0} N/m",
                    b.force_slope_n_per_m, g.force_slope_n_per_m
                ),
                b.force_slope_n_per_m < g.force_slope_n_per_m,
            ),
            (
                format!(
                    "tangential motion: the tool slips in the gelslim's grasp ({:?}) and not in \
                     the bubble's ({:?})",
                    g.slip_location, b.slip_location
                ),
                g.slip_location == SlipLocation::Hand && b.slip_location != SlipLocation::Hand,
            ),
        ]
    }
}

/// Runs both presets.
pub fn run(config: &CompareConfig) -> Result<CompareReport> {
    Ok(CompareReport {
        soft_bubble: run_sensor(&SimConfig::soft_bubble()?, config)?,
        gelslim: run_sensor(&SimConfig::gelslim()?, config)?,
    })
}

/// The probe, its grasp and the table, with the probe's end just above the table.
fn setup(preset: &SimConfig, config: &CompareConfig) -> Result<World> {
    let mut world = World::new(preset.clone(), GripperModel::load_default()?, config.seed)?;
    let length = 0.14;
    let tool = ToolBuilder::capsule("probe", length, 0.007)
        .mass_kg(0.03)
        .friction_environment(0.5)
        .build()?;
    let q = InHandPose::new(0.0, config.lever_m - 0.5 * length, 0.0);
    // Fingertips down: grasp z along world -z.
    let height = config.lever_m + 0.0005;
    let x_world_grasp =
        Pose3::translation(0.0, 0.0, height) * Pose3::rotation(Vector3::x() * std::f64::consts::PI);
    world.set_surface(Some(InkedSurface::load("table")?));
    world.grasp(tool, x_world_grasp, config.width_m, q)?;
    world.execute(GripperAction::new(config.width_m, 0.0, 0.0, 0.0))?;
    // Approach until the table pushes back.
    for _ in 0..40 {
        if normal_force(&world) > 0.02 {
            break;
        }
        world.execute(GripperAction::new(config.width_m, 0.0, 0.00025, 0.0))?;
    }
    Ok(world)
}

fn normal_force(world: &World) -> f64 {
    world.ground_truth().env_force_world_n.z
}

fn theta(world: &World) -> f64 {
    world.ground_truth().in_hand.map_or(0.0, |q| q.theta_rad)
}

/// Mean of the 5% most-deformed valid pixels over both cameras, noise-free.
pub fn deformation_metric(world: &World) -> f64 {
    let mut all: Vec<f32> = Side::BOTH
        .iter()
        .flat_map(|&s| world.renderer(s).deflection(world.membrane(s)))
        .filter(|d| d.is_finite())
        .collect();
    if all.is_empty() {
        return 0.0;
    }
    all.sort_by(|a, b| b.total_cmp(a));
    let n = (all.len() / 20).max(1);
    all[..n].iter().map(|d| f64::from(*d)).sum::<f64>() / n as f64
}

fn run_sensor(preset: &SimConfig, config: &CompareConfig) -> Result<SensorRun> {
    let step = 0.001;
    let per_sample = (config.increment_m / step).round() as usize;
    // (b) Pressing.
    let mut world = setup(preset, config)?;
    let theta0 = theta(&world);
    let sample =
        |world: &World, d: f64, slipping: bool, sliding: bool, force: f64, th0: f64| Sample {
            displacement_m: d,
            force_n: force,
            deformation_m: deformation_metric(world),
            tool_angle_deg: (theta(world) - th0).to_degrees(),
            slipping,
            env_sliding: sliding,
        };
    let mut pressing = vec![sample(
        &world,
        0.0,
        false,
        false,
        normal_force(&world),
        theta0,
    )];
    let n_press = (config.pressing_range_m / step).round() as usize;
    let mut slip_onset = None;
    for i in 1..=n_press {
        world.execute(GripperAction::new(config.width_m, 0.0, step, 0.0))?;
        let gt = world.ground_truth();
        let slipping = gt.slip_translation || gt.dropped;
        if slipping && slip_onset.is_none() {
            slip_onset = Some(i as f64 * step);
        }
        if i % per_sample == 0 {
            let f = normal_force(&world);
            pressing.push(sample(
                &world,
                i as f64 * step,
                slipping,
                gt.env_sliding,
                f,
                theta0,
            ));
        }
    }
    // (a) Tangential, at a held preload.
    let mut world = setup(preset, config)?;
    regulate(&mut world, config)?;
    let theta0 = theta(&world);
    let tangential_force = |w: &World| w.ground_truth().env_force_world_n.y.abs();
    let mut tangential = vec![sample(
        &world,
        0.0,
        false,
        false,
        tangential_force(&world),
        theta0,
    )];
    let n_tan = (config.tangential_range_m / step).round() as usize;
    let mut rotation: f64 = 0.0;
    let (mut hand_steps, mut surface_steps) = (0, 0);
    for i in 1..=n_tan {
        world.execute(GripperAction::new(config.width_m, step, 0.0, 0.0))?;
        regulate(&mut world, config)?;
        let gt = world.ground_truth();
        hand_steps += usize::from(gt.slip_translation || gt.slip_rotation);
        surface_steps += usize::from(gt.env_sliding);
        rotation = rotation.max((theta(&world) - theta0).to_degrees().abs());
        if i % per_sample == 0 {
            let slipping = gt.slip_translation || gt.slip_rotation;
            let f = tangential_force(&world);
            tangential.push(sample(
                &world,
                i as f64 * step,
                slipping,
                gt.env_sliding,
                f,
                theta0,
            ));
        }
    }
    let max_def = pressing
        .iter()
        .chain(&tangential)
        .map(|s| s.deformation_m)
        .fold(0.0, f64::max);
    let slope = pressing.get(1).map_or(0.0, |s| {
        (s.force_n - pressing[0].force_n) / s.displacement_m
    });
    Ok(SensorRun {
        preset: preset.name.clone(),
        pressing,
        tangential,
        summary: SensorSummary {
            max_deformation_m: max_def,
            tool_rotation_deg: rotation,
            slip_onset_m: slip_onset.unwrap_or(config.pressing_range_m),
            force_slope_n_per_m: slope,
            slip_location: if hand_steps == 0 && surface_steps == 0 {
                SlipLocation::None
            } else if hand_steps >= surface_steps {
                SlipLocation::Hand
            } else {
                SlipLocation::Surface
            },
            hand_slip_steps: hand_steps,
            surface_slip_steps: surface_steps,
        },
    })
}

/// Moves along the grasp z axis until the normal force is near the preload.
fn regulate(world: &mut World, config: &CompareConfig) -> Result<()> {
    for _ in 0..40 {
        let err = config.preload_n - normal_force(world);
        if err.abs() < 0.05 || world.dropped() {
            break;
        }
        let dz = (err / 3000.0).clamp(-0.001, 0.001);
        world.execute(GripperAction::new(config.width_m, 0.0, dz, 0.0))?;
    }
    Ok(())
}
