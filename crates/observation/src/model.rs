//! The observation model `g`: imprint, ICP, contact projection, one state or a batch.

use crate::config::{IcpVariant, ObservationConfig};
use crate::consistency::MembraneRays;
use crate::contact::{Plane, clearance, in_contact, project_to_contact, project_to_contact_along};
use crate::error::{Error, Result};
use crate::icp::register_with;
use crate::imprint::{
    CameraRig, Deformation, ImprintExtractor, ImprintScratch, ImprintStats, RestSurface,
    principal_axis_yz,
};
use crate::surface::ToolSurface;
use crate::wrist::{WristModel, WristReading};
use membrane_core::DeformationMap;
use membrane_core::Side;
use membrane_core::math::{
    Matrix3, Point3, Pose3, UnitQuat, Vector3, planar_from_pose, planar_pose,
};
use membrane_core::processing::avg_pool_into;
use membrane_core::state::{CROP_HEIGHT, CROP_WIDTH};
use membrane_core::{CameraInfo, Wrench};
use membrane_scene::{GripperModel, ToolModel, ToolShape};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_xoshiro::SplitMix64;
use rayon::prelude::*;
use std::sync::Mutex;
use std::time::Instant;

/// Column of the processing chain's default crop window in the 224x171 image.
pub const CROP_U0: usize = 24;
/// Row of the processing chain's default crop window in the 224x171 image.
pub const CROP_V0: usize = 15;

/// What the observation model needs of one membrane state.
#[derive(Debug, Clone, Copy)]
pub struct ObservationInput<'a> {
    /// Both deformation maps, left then right.
    pub deformation: Deformation<'a>,
    /// The gripper width of the state (sets the camera poses), metres.
    pub grasp_width_m: f64,
    /// The wrist wrench in the F/T frame.
    pub wrench_ft: Wrench,
    /// The environment surface in the grasp frame, if there is one.
    pub plane_grasp: Option<Plane>,
    /// The previous estimate `x_grasp_tool`, used as the ICP start when warm starts are on.
    pub warm_start: Option<Pose3>,
    /// The state's grasp pose and where the wrist sensor was zeroed: with them the wrench
    /// tells hypotheses apart (`hypotheses.wrench_weight`); `None` leaves it out.
    pub wrist: Option<WristReading>,
}

impl<'a> ObservationInput<'a> {
    /// An input with no environment and no warm start.
    pub fn new(deformation: Deformation<'a>, grasp_width_m: f64) -> Self {
        Self {
            deformation,
            grasp_width_m,
            wrench_ft: Wrench::default(),
            plane_grasp: None,
            warm_start: None,
            wrist: None,
        }
    }

    /// The input of a [`membrane_core::MembraneState`] with full-resolution maps; `plane_world`
    /// is the environment surface in the world frame.
    pub fn from_state(
        state: &'a membrane_core::MembraneState,
        plane_world: Option<&Plane>,
    ) -> Self {
        let x_grasp_world = state.x_world_grasp.inverse();
        Self {
            deformation: Deformation::Full([&state.deformation[0], &state.deformation[1]]),
            grasp_width_m: state.grasp_width_m,
            wrench_ft: state.wrench,
            plane_grasp: plane_world.map(|p| p.transformed(&x_grasp_world)),
            warm_start: None,
            wrist: None,
        }
    }
}

/// One pose estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The tool's pose in the grasp frame.
    pub x_grasp_tool: Pose3,
    /// Its in-hand pose `(y, z, theta)` (see [`membrane_core::math::planar_from_pose`]).
    pub planar: membrane_core::InHandPose,
    /// ICP's root mean square point-to-surface distance, metres (before the contact shift).
    pub rmse_m: f64,
    /// ICP iterations run.
    pub iterations: usize,
    /// Imprint counts.
    pub imprint: ImprintStats,
    /// Whether contact with the environment was detected.
    pub in_contact: bool,
    /// Signed shift of the contact projection, metres: along the tool axis, or along the
    /// environment normal (see `ContactConfig::along_tool_axis`).
    pub contact_shift_m: f64,
    /// How well the estimate (before the contact shift) agrees with the state, metres: the
    /// root of the ICP fit's mean squared distance plus, where the hypotheses ran, the
    /// weighted mean squared depth by which the tool stands through the measured membranes
    /// and the squared depth it stands in the environment surface, and, given where the wrist
    /// sensor was zeroed, the weighted squared torque it fails to explain
    /// (see [`crate::HypothesesConfig`]). The smaller, the surer.
    pub fit_residual_m: f64,
    /// The best score of a hypothesis that differs from the estimate (tool axes more than
    /// `hypotheses.gate_rad` apart), metres; `None` when no such hypothesis was registered.
    pub runner_up_residual_m: Option<f64>,
    /// A differing hypothesis fits almost as well (within `hypotheses.ambiguity_ratio`) and
    /// continuity does not rule it out (from a warm start, it is less than a quarter turn
    /// away): the estimate is a choice between them, not a measurement. A tool turned end for
    /// end from the warm start is not counted: a symmetric section always has that twin.
    pub ambiguous: bool,
    /// Registrations run for this estimate.
    pub hypotheses: usize,
}

/// Time spent in each stage of the estimates made with one [`Scratch`], summed over calls
/// (CPU time of the thread that ran them; a batch's stages run on several threads at once).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EstimateTimes {
    /// Estimates made.
    pub count: usize,
    /// Imprint extraction, seconds: the (lazy) upsampling of pooled maps fused with the
    /// selection of the deformed pixels, their back-projection and clustering.
    pub imprint_s: f64,
    /// ICP registration (including its start pose), seconds.
    pub icp_s: f64,
    /// Contact detection and projection onto the environment, seconds.
    pub projection_s: f64,
    /// ICP iterations run.
    pub icp_iterations: usize,
}

impl EstimateTimes {
    /// Adds `other` into `self`.
    pub fn add(&mut self, other: &Self) {
        self.count += other.count;
        self.imprint_s += other.imprint_s;
        self.icp_s += other.icp_s;
        self.projection_s += other.projection_s;
        self.icp_iterations += other.icp_iterations;
    }
}

/// Per-thread buffers of an estimate.
#[derive(Debug, Clone)]
pub struct Scratch {
    /// The imprint extraction's buffers (its points are the last imprint).
    pub imprint: ImprintScratch,
    /// Time per stage of the estimates made with these buffers.
    pub times: EstimateTimes,
    /// ICP's per-point neighbour hints.
    pub hints: Vec<u32>,
    /// Full-resolution maps pooled for the hypotheses' scores.
    pub pooled: [DeformationMap; 2],
    /// The footprint's points (the fresh hypothesis' axis).
    pub footprint: Vec<Point3>,
    /// A shallow imprint's points, read on the pooled maps.
    pub shallow: Vec<Point3>,
    /// The tool shapes' poses in a camera frame, for the penetration score.
    pub placed: Vec<Pose3>,
}

/// The observation model for one tool.
pub struct ObservationModel {
    config: ObservationConfig,
    gripper: GripperModel,
    cameras: CameraRig,
    extractor: ImprintExtractor,
    surface: ToolSurface,
    shapes: Vec<ToolShape>,
    rays: MembraneRays,
    pool: Vec<Mutex<Scratch>>,
    /// The tool's mass, kg, and centre of mass, tool frame (the wrist's torque model).
    mass_kg: f64,
    com_tool: Point3,
}

impl std::fmt::Debug for ObservationModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObservationModel")
            .field("config", &self.config)
            .field("surface", &self.surface)
            .finish_non_exhaustive()
    }
}

/// The seed of item `index` of a batch with seed `base_seed`: the first output of a SplitMix64
/// seeded with `base_seed` mixed with the first output of one seeded with `index`.
pub fn item_seed(base_seed: u64, index: usize) -> u64 {
    let first = |seed: u64| SplitMix64::seed_from_u64(seed).next_u64();
    first(base_seed ^ first(index as u64))
}

fn empty_maps() -> [DeformationMap; 2] {
    [DeformationMap::zeros(0, 0), DeformationMap::zeros(0, 0)]
}

/// Most hypotheses one estimate registers (the first start, a fresh one, each end for end).
const MAX_HYPOTHESES: usize = 4;

/// Points of the membrane fit in the wrist's angle search (`hypotheses.wrench_refine_steps`).
const WRIST_FIT_POINTS: usize = 48;

/// The hypothesis kept and what the others say about it.
struct Choice {
    index: usize,
    runner_up_m: Option<f64>,
    ambiguous: bool,
}

/// One registered hypothesis.
#[derive(Debug, Clone, Copy)]
struct Hypothesis {
    x_grasp_tool: Pose3,
    rmse_m: f64,
    score_m: f64,
}

/// The angle between two poses' tool axes (tool z), radians in `[0, pi]`.
fn axis_angle(a: &Pose3, b: &Pose3) -> f64 {
    let (za, zb) = (a.rotation * Vector3::z(), b.rotation * Vector3::z());
    za.dot(&zb).clamp(-1.0, 1.0).acos()
}

/// `x_grasp_tool` turned half a turn about the grasp x axis through the point of its tool
/// axis nearest `centre` (grasp frame): the same line through the imprint, the ends swapped.
fn turned_end_for_end(x_grasp_tool: &Pose3, centre: &Vector3) -> Pose3 {
    let origin = x_grasp_tool.translation.vector;
    let axis = x_grasp_tool.rotation * Vector3::z();
    let mut foot = origin + axis * axis.dot(&(centre - origin));
    foot.x = origin.x;
    let half = UnitQuat::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    Pose3::from_parts(
        (foot + half * (origin - foot)).into(),
        half * x_grasp_tool.rotation,
    )
}

fn finite_pose(p: &Pose3) -> bool {
    p.translation.vector.iter().all(|v| v.is_finite())
        && p.rotation.coords.iter().all(|v| v.is_finite())
}

impl ObservationModel {
    /// A model for `tool` held by `gripper`, with the membranes' rest surfaces (left, right).
    pub fn new(
        tool: &ToolModel,
        gripper: GripperModel,
        rest: [RestSurface; 2],
        config: ObservationConfig,
    ) -> Result<Self> {
        config.validate()?;
        let surface = ToolSurface::from_tool(tool, &config.surface)?;
        let extractor = ImprintExtractor::new(
            config.imprint,
            rest,
            config.pooled_width,
            config.pooled_height,
        )?;
        let slots = rayon::current_num_threads() + 1;
        let pool = (0..slots)
            .map(|_| {
                Mutex::new(Scratch {
                    imprint: extractor.scratch(),
                    times: EstimateTimes::default(),
                    hints: Vec::new(),
                    pooled: empty_maps(),
                    footprint: Vec::new(),
                    shallow: Vec::new(),
                    placed: Vec::new(),
                })
            })
            .collect();
        let rays = MembraneRays::new(extractor.rest(), config.pooled_width, config.pooled_height);
        Ok(Self {
            config,
            cameras: CameraRig::new(&gripper),
            gripper,
            extractor,
            surface,
            shapes: tool.shapes.clone(),
            rays,
            pool,
            mass_kg: tool.mass_kg,
            com_tool: tool.com_tool,
        })
    }

    /// A model with the gripper's nominal rest surfaces ([`RestSurface::nominal`]) seen
    /// by PicoFlexx cameras through the default 175x140 crop.
    pub fn with_nominal_rest(
        tool: &ToolModel,
        gripper: GripperModel,
        config: ObservationConfig,
    ) -> Result<Self> {
        let rest = Side::BOTH.map(|s| {
            let cam = CameraInfo::pico_flexx(s.camera_frame_id()).cropped(
                CROP_U0,
                CROP_V0,
                CROP_WIDTH,
                CROP_HEIGHT,
            );
            RestSurface::nominal(&gripper, &cam)
        });
        let [l, r] = rest;
        Self::new(tool, gripper, [l?, r?], config)
    }

    /// The parameters.
    pub fn config(&self) -> &ObservationConfig {
        &self.config
    }

    /// The gripper.
    pub fn gripper(&self) -> &GripperModel {
        &self.gripper
    }

    /// The imprint extractor.
    pub fn extractor(&self) -> &ImprintExtractor {
        &self.extractor
    }

    /// The tool surface.
    pub fn surface(&self) -> &ToolSurface {
        &self.surface
    }

    /// Fresh buffers for [`ObservationModel::estimate_with`].
    pub fn scratch(&self) -> Scratch {
        Scratch {
            imprint: self.extractor.scratch(),
            times: EstimateTimes::default(),
            hints: Vec::new(),
            pooled: empty_maps(),
            footprint: Vec::new(),
            shallow: Vec::new(),
            placed: Vec::new(),
        }
    }

    /// The stage times of every estimate made with the model's own buffers since the last
    /// call (summed over its per-thread buffers), and resets them.
    pub fn take_stage_times(&self) -> EstimateTimes {
        let mut sum = EstimateTimes::default();
        for slot in &self.pool {
            let mut s = slot.lock().unwrap_or_else(|e| e.into_inner());
            sum.add(&s.times);
            s.times = EstimateTimes::default();
        }
        sum
    }

    /// The ICP start `x_grasp_tool` for an imprint: translation at the mean of `points`,
    /// orientation along the main axis (PCA) of `axis_points` (of `points` when that is empty)
    /// turned by a seeded uniform angle within `init_jitter_rad`; or the warm start when given
    /// and enabled.
    pub fn initial_pose(
        &self,
        points: &[Point3],
        axis_points: &[Point3],
        warm_start: Option<&Pose3>,
        seed: u64,
    ) -> Pose3 {
        let icp = &self.config.icp;
        if icp.warm_start
            && let Some(w) = warm_start.filter(|w| finite_pose(w))
        {
            return self.planarised(w);
        }
        let prior = warm_start
            .filter(|w| finite_pose(w))
            .map(|w| w.rotation * Vector3::z())
            .unwrap_or_else(|| Vector3::from(icp.axis_prior_grasp));
        self.fresh_pose(points, axis_points, &prior, seed)
    }

    /// The fresh ICP start: translation at the mean of `points`, the tool axis along the main
    /// axis (PCA) of `axis_points` (of `points` when that is empty) with its sign towards
    /// `prior` (grasp frame), turned by a seeded uniform angle within `init_jitter_rad`.
    pub fn fresh_pose(
        &self,
        points: &[Point3],
        axis_points: &[Point3],
        prior: &Vector3,
        seed: u64,
    ) -> Pose3 {
        let icp = &self.config.icp;
        let planar = icp.variant == IcpVariant::Planar;
        let prior = *prior;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let j = icp.init_jitter_rad;
        let jitter = if j > 0.0 {
            rng.random_range(-j..=j)
        } else {
            0.0
        };
        let n = points.len().max(1) as f64;
        let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
        let axis_points = if axis_points.is_empty() {
            points
        } else {
            axis_points
        };
        if planar {
            let (_, axis) = principal_axis_yz(axis_points, &prior);
            // Tool z = (0, -sin theta, cos theta) after a rotation theta about x.
            let theta = (-axis.y).atan2(axis.z) + jitter;
            planar_pose(mean.y, mean.z, theta)
        } else {
            let na = axis_points.len().max(1) as f64;
            let axis_mean = axis_points
                .iter()
                .fold(Vector3::zeros(), |a, p| a + p.coords)
                / na;
            let mut cov = Matrix3::zeros();
            for p in axis_points {
                let d = p.coords - axis_mean;
                cov += d * d.transpose();
            }
            let eig = cov.symmetric_eigen();
            let imax = eig.eigenvalues.imax();
            let mut z = eig.eigenvectors.column(imax).into_owned();
            if z.dot(&prior) < 0.0 {
                z = -z;
            }
            // Tool x as close to the grasp axis as the tool axis allows.
            let mut x = Vector3::x() - z * z.x;
            if x.norm() < 1e-6 {
                x = Vector3::y() - z * z.y;
            }
            let x = x.normalize();
            let y = z.cross(&x);
            let r0 = UnitQuat::from_matrix(&Matrix3::from_columns(&[x, y, z]));
            // Turn by `jitter` about a random axis perpendicular to the tool axis.
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let perp = x * phi.cos() + y * phi.sin();
            let rj = UnitQuat::from_axis_angle(&nalgebra::Unit::new_normalize(perp), jitter);
            Pose3::from_parts(mean.into(), rj * r0)
        }
    }

    /// Estimates the tool pose of one state with the caller's buffers.
    pub fn estimate_with(
        &self,
        input: &ObservationInput<'_>,
        seed: u64,
        scratch: &mut Scratch,
    ) -> Result<Estimate> {
        if !(input.grasp_width_m.is_finite()) {
            return Err(Error::InvalidInput {
                field: "grasp_width_m",
                reason: "not finite",
            });
        }
        let t_imprint = Instant::now();
        scratch.times.count += 1;
        let cams = self.cameras.poses(input.grasp_width_m);
        let warm = input
            .warm_start
            .filter(|w| self.config.icp.warm_start && finite_pose(w));
        let hyp = self.config.hypotheses;
        let measured = matches!(input.deformation, Deformation::Full(_));
        let multi = hyp.enabled && (measured || hyp.pooled || warm.is_none());
        // A warm start replaces the imprint's axis (`initial_pose`): no axis points then,
        // unless a fresh hypothesis needs them.
        let axis = warm.is_none() || multi;
        let imprint =
            self.extractor
                .extract_with(input.deformation, &cams, &mut scratch.imprint, axis);
        let t_icp = Instant::now();
        scratch.times.imprint_s += (t_icp - t_imprint).as_secs_f64();
        // Without anything deformed past the threshold, a shallow imprint may still be read on
        // the pooled maps (below); other errors end the estimate here.
        let imprint = match imprint {
            Err(e @ (Error::NoImprint { .. } | Error::TooFewPoints { .. })) if multi => Err(e),
            Err(e) => return Err(e),
            Ok(s) => Ok(s),
        };
        let f = &input.wrench_ft;
        let plane = match (&input.plane_grasp, self.config.contact.enabled) {
            (Some(plane), true) => {
                if !(f.force_n.iter().all(|v| v.is_finite())) {
                    return Err(Error::InvalidInput {
                        field: "wrench_ft",
                        reason: "not finite",
                    });
                }
                Some(plane)
            }
            _ => None,
        };
        let Scratch {
            imprint: imp,
            hints,
            pooled,
            footprint,
            shallow,
            placed,
            times,
        } = scratch;
        let placed = std::cell::RefCell::new(placed);
        // The pooled maps the scores read: the input's own, or the measured maps pooled.
        let maps: Option<[&DeformationMap; 2]> = if !multi {
            None
        } else {
            match input.deformation {
                Deformation::Pooled(m) => Some(m),
                Deformation::Full(m) => {
                    let k = m[0].width / self.config.pooled_width.max(1);
                    let ok = k >= 1
                        && m.iter()
                            .zip(pooled.iter_mut())
                            .all(|(map, out)| avg_pool_into(map, k, out).is_ok());
                    ok.then_some([&pooled[0], &pooled[1]])
                }
            }
            .filter(|m| self.rays.fits(*m))
        };
        // A shallow imprint (a loose grip) is read on the pooled maps, whose noise is a seventh
        // of a pixel's, at a threshold relative to its depth: the fixed threshold leaves only
        // the camera noise around the deepest point of it.
        let mut from_pooled = false;
        if let Some(m) = maps
            && let Some(deepest) = self.rays.deepest_m(m)
            && deepest < hyp.shallow_depth_m
        {
            let thr = (hyp.shallow_fraction * deepest).max(hyp.footprint_floor_m);
            self.rays.footprint(m, &cams, thr, shallow);
            from_pooled = shallow.len() >= self.config.imprint.min_points;
        }
        let imprint = match imprint {
            Ok(s) => s,
            Err(_) if from_pooled => ImprintStats {
                candidates: 0,
                top: 0,
                points: shallow.len(),
            },
            Err(e) => return Err(e),
        };
        let points: &[Point3] = if from_pooled { shallow } else { imp.points() };
        let axis_points: &[Point3] = if imprint.candidates == 0 {
            &[]
        } else {
            imp.axis_points()
        };
        let x0 = self.initial_pose(points, axis_points, warm.as_ref(), seed);
        let r = register_with(points, &self.surface, x0.inverse(), &self.config.icp, hints);
        let r = match r {
            Ok(r) => r,
            Err(e) => {
                times.icp_s += t_icp.elapsed().as_secs_f64();
                return Err(e);
            }
        };
        let mut iterations = r.iterations;
        let first = r.x_target_source.inverse();
        let mut hyps = [Hypothesis {
            x_grasp_tool: first,
            rmse_m: r.rmse_m,
            score_m: r.rmse_m,
        }; MAX_HYPOTHESES];
        let mut n_hyp = 1usize;
        let mut choice = Choice {
            index: 0,
            runner_up_m: None,
            ambiguous: false,
        };
        if let Some(maps) = maps {
            let score = |x: &Pose3| -> f64 {
                let fit = self.fit_residual(x, points);
                let (through, unexplained) = self.rays.disagreement_rms_m(
                    &self.shapes,
                    x,
                    &cams,
                    maps,
                    hyp.penetration_tolerance_m,
                    hyp.unexplained_tolerance_m,
                    &mut placed.borrow_mut(),
                );
                let env = match plane {
                    Some(p) if hyp.environment_weight > 0.0 => {
                        (-clearance(&self.surface, x, p) - hyp.environment_tolerance_m).max(0.0)
                    }
                    _ => 0.0,
                };
                (fit * fit
                    + hyp.penetration_weight * through * through
                    + hyp.unexplained_weight * unexplained * unexplained
                    + hyp.environment_weight * env * env)
                    .sqrt()
            };
            hyps[0].score_m = score(&first);
            let mut register = |x0: Pose3, hints: &mut Vec<u32>| -> Option<Hypothesis> {
                let r = register_with(points, &self.surface, x0.inverse(), &self.config.icp, hints)
                    .ok()?;
                iterations += r.iterations;
                let x = r.x_target_source.inverse();
                finite_pose(&x).then(|| Hypothesis {
                    x_grasp_tool: x,
                    rmse_m: r.rmse_m,
                    score_m: score(&x),
                })
            };
            if warm.is_some() {
                // A fresh start along the footprint's main axis, its sign towards the first fit.
                if let Some(deepest) = self.rays.deepest_m(maps) {
                    let thr = (hyp.footprint_fraction * deepest).max(hyp.footprint_floor_m);
                    self.rays.footprint(maps, &cams, thr, footprint);
                }
                let along: &[Point3] = if footprint.len() >= 3 {
                    footprint
                } else {
                    axis_points
                };
                let sign = first.rotation * Vector3::z();
                let x0 = self.fresh_pose(points, along, &sign, seed);
                if axis_angle(&x0, &first) > hyp.gate_rad
                    && let Some(h) = register(x0, hints)
                {
                    hyps[n_hyp] = h;
                    n_hyp += 1;
                }
            }
            // The imprint's centre: what a hypothesis is turned end for end and turned about.
            let n_points = points.len().max(1) as f64;
            let centre = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n_points;
            if hyp.flips {
                let registered = n_hyp;
                for i in 0..registered {
                    let turned =
                        self.planarised(&turned_end_for_end(&hyps[i].x_grasp_tool, &centre));
                    if n_hyp >= MAX_HYPOTHESES {
                        break;
                    }
                    // Scored where it lies: a section the same both ways fits there as well
                    // as the fit it was turned from, and one that is not needs the penetration
                    // score, not a registration, to be told apart.
                    hyps[n_hyp] = Hypothesis {
                        x_grasp_tool: turned,
                        rmse_m: self.fit_residual(&turned, points),
                        score_m: score(&turned),
                    };
                    n_hyp += 1;
                }
            }
            // Touching: the wrench says so, or a hypothesis reaches the surface.
            // Only the contact band reads it (off by default: no clearances on that path).
            let touching = plane.filter(|_| hyp.contact_band_m > 0.0).filter(|p| {
                let c = &self.config.contact;
                in_contact(f, &self.gripper.x_grasp_ft, p, c.force_threshold_n)
                    || (c.reach_margin_m > 0.0
                        && hyps[..n_hyp].iter().any(|h| {
                            clearance(&self.surface, &h.x_grasp_tool, p) < c.reach_margin_m
                        }))
            });
            // The wrist (`crate::wrist`): how far each hypothesis misses the torque that the
            // tool's weight and the surface's push put on the sensor, added to the scores.
            let wrist = input
                .wrist
                .filter(|_| hyp.wrench_weight > 0.0 && n_hyp > 1)
                .and_then(|r| {
                    WristModel::new(&r, f, &self.gripper.x_grasp_ft, self.mass_kg, self.com_tool)
                });
            let torque_error = |w: &WristModel, x: &Pose3| -> f64 {
                let c = &self.config.contact;
                let predicted = w.predicted_torque_nm(
                    &self.surface,
                    x,
                    input.plane_grasp.as_ref(),
                    c.max_gap_m.max(c.reach_margin_m),
                    c.min_axis_incidence_rad,
                );
                (w.measured_torque_nm() - predicted).abs()
            };
            // The torque error beyond the sensor's noise, in metres of membrane fit: the same
            // for every tool, so that a light tool's noise does not weigh more.
            let lever_m = |w: &WristModel, x: &Pose3| -> f64 {
                (torque_error(w, x) - hyp.wrench_tolerance_nm).max(0.0) * hyp.wrench_m_per_nm
            };
            let wrist_score = |w: &WristModel, x: &Pose3, membranes_m: f64| -> f64 {
                let lever = lever_m(w, x);
                (membranes_m * membranes_m + hyp.wrench_weight * lever * lever).sqrt()
            };
            let turn = |x: &Pose3, angle: f64| {
                let q = UnitQuat::from_axis_angle(&Vector3::x_axis(), angle);
                let mut pivot = centre;
                pivot.x = x.translation.vector.x;
                let t = pivot + q * (x.translation.vector - pivot);
                self.planarised(&Pose3::from_parts(t.into(), q * x.rotation))
            };
            let mut wrist_used = None;
            if let Some(w) = wrist {
                // Each hypothesis turned about the imprint's centre to where the membranes'
                // fit and the wrist's torque agree best: a flat face turned within its plane
                // leaves the fit flat, and the torque of the surface's push (its lever) and
                // of the weight then say the angle.
                // The fit on at most `WRIST_FIT_POINTS` of the points, evenly spread: the
                // search's cost, not its answer (the score below uses them all).
                let stride = points.len().div_ceil(WRIST_FIT_POINTS).max(1);
                let mut refined = hyps;
                for h in &mut refined[..n_hyp] {
                    // Only within the fit's valley: where the membranes do not say the angle.
                    let objective = |x: &Pose3, stride: usize, ceiling: f64| {
                        let fit = self.fit_residual_every(x, points, stride);
                        if fit > ceiling {
                            return f64::INFINITY;
                        }
                        let lever = lever_m(&w, x);
                        fit * fit + hyp.wrench_weight * lever * lever
                    };
                    let mut best = h.x_grasp_tool;
                    let mut step = hyp.wrench_refine_step_rad;
                    // Two coarse rounds on the spread points, the finest on all of them.
                    for (round, every) in [stride, stride, 1].into_iter().enumerate() {
                        let ceiling = self.fit_residual_every(&h.x_grasp_tool, points, every)
                            + hyp.wrench_valley_m;
                        let base = best;
                        let mut lowest = objective(&base, every, ceiling);
                        for k in 1..=hyp.wrench_refine_steps {
                            for sign in [-1.0, 1.0] {
                                let x = turn(&base, sign * k as f64 * step);
                                let o = objective(&x, every, ceiling);
                                if o < lowest {
                                    (lowest, best) = (o, x);
                                }
                            }
                        }
                        if round == 2 && objective(&h.x_grasp_tool, 1, f64::INFINITY) <= lowest {
                            best = h.x_grasp_tool;
                        }
                        step *= 0.25;
                    }
                    h.x_grasp_tool = best;
                }
                let best_error = refined[..n_hyp]
                    .iter()
                    .map(|h| torque_error(&w, &h.x_grasp_tool))
                    .fold(f64::INFINITY, f64::min);
                // A reading that no hypothesis explains (the fingers pushing on the surface,
                // which the model leaves out) decides nothing.
                if best_error <= hyp.wrench_gate_nm {
                    for h in &mut refined[..n_hyp] {
                        h.rmse_m = self.fit_residual(&h.x_grasp_tool, points);
                        let membranes = score(&h.x_grasp_tool);
                        h.score_m = if hyp.wrench_in_score {
                            wrist_score(&w, &h.x_grasp_tool, membranes)
                        } else {
                            membranes
                        };
                    }
                    hyps = refined;
                    wrist_used = hyp.wrench_in_score.then_some(w);
                }
            }
            let with_wrist = |x: &Pose3, membranes_m: f64| -> f64 {
                wrist_used.map_or(membranes_m, |w| wrist_score(&w, x, membranes_m))
            };
            choice = self.choose(&hyps[..n_hyp], warm.as_ref(), touching);
            if hyp.refine_steps > 0 && hyp.refine_step_rad > 0.0 {
                // The chosen hypothesis turned about the grasp axis through the imprint's
                // centre, kept where the score is lowest: the angle a flat face's ICP fit
                // cannot see, read from where the membrane is and is not pushed.
                let mut h = hyps[choice.index];
                let mut step = hyp.refine_step_rad;
                for _ in 0..2 {
                    let base = h.x_grasp_tool;
                    for k in 1..=hyp.refine_steps {
                        for sign in [-1.0, 1.0] {
                            let x = turn(&base, sign * k as f64 * step);
                            let sc = with_wrist(&x, score(&x));
                            if sc < h.score_m {
                                h = Hypothesis {
                                    x_grasp_tool: x,
                                    rmse_m: self.fit_residual(&x, points),
                                    score_m: sc,
                                };
                            }
                        }
                    }
                    step *= 0.5;
                }
                hyps[choice.index] = h;
            }
        }
        let t_projection = Instant::now();
        times.icp_s += (t_projection - t_icp).as_secs_f64();
        times.icp_iterations += iterations;
        let chosen = hyps[choice.index];
        let mut x_grasp_tool = chosen.x_grasp_tool;
        let mut contact = false;
        let mut shift = 0.0;
        if let Some(plane) = plane {
            let cfg = &self.config.contact;
            let force = in_contact(f, &self.gripper.x_grasp_ft, plane, cfg.force_threshold_n);
            let gap = if cfg.reach_margin_m > 0.0 || cfg.max_gap_m > 0.0 {
                clearance(&self.surface, &x_grasp_tool, plane)
            } else {
                0.0
            };
            let by_force = force && (cfg.max_gap_m <= 0.0 || gap < cfg.max_gap_m);
            let by_reach = cfg.reach_margin_m > 0.0 && gap < cfg.reach_margin_m;
            if by_force || by_reach {
                contact = true;
                let (p, s) = if cfg.along_tool_axis {
                    let axis = x_grasp_tool.rotation * Vector3::z();
                    project_to_contact_along(
                        &self.surface,
                        &x_grasp_tool,
                        plane,
                        &axis,
                        cfg.min_axis_incidence_rad,
                    )
                } else {
                    project_to_contact(&self.surface, &x_grasp_tool, plane)
                };
                x_grasp_tool = p;
                shift = s;
            }
        }
        times.projection_s += t_projection.elapsed().as_secs_f64();
        if !finite_pose(&x_grasp_tool) {
            return Err(Error::Diverged { iterations });
        }
        Ok(Estimate {
            x_grasp_tool,
            planar: planar_from_pose(&x_grasp_tool),
            rmse_m: chosen.rmse_m,
            iterations,
            imprint,
            in_contact: contact,
            contact_shift_m: shift,
            fit_residual_m: chosen.score_m,
            runner_up_residual_m: choice.runner_up_m,
            ambiguous: choice.ambiguous,
            hypotheses: n_hyp,
        })
    }

    /// `pose` projected onto the registration's variant (planar: `(y, z, theta)` only).
    fn planarised(&self, pose: &Pose3) -> Pose3 {
        if self.config.icp.variant == IcpVariant::Planar {
            let q = planar_from_pose(pose);
            planar_pose(q.y_m, q.z_m, q.theta_rad)
        } else {
            *pose
        }
    }

    /// The root mean squared distance of `points` (grasp frame) to the tool surface at
    /// `x_grasp_tool`, metres.
    pub fn fit_residual(&self, x_grasp_tool: &Pose3, points: &[Point3]) -> f64 {
        self.fit_residual_every(x_grasp_tool, points, 1)
    }

    /// [`ObservationModel::fit_residual`] over every `stride`-th point.
    fn fit_residual_every(&self, x_grasp_tool: &Pose3, points: &[Point3], stride: usize) -> f64 {
        let x_tool_grasp = x_grasp_tool.inverse();
        let (sum, n) = points
            .iter()
            .step_by(stride.max(1))
            .fold((0.0, 0usize), |(sum, n), p| {
                (sum + self.surface.closest(&(x_tool_grasp * p)).0, n + 1)
            });
        (sum / n.max(1) as f64).sqrt()
    }

    /// Keeps one hypothesis: among those that score within `ambiguity_ratio` of the best (and,
    /// touching `touching`, reach it), the one whose tool axis is nearest the warm start's
    /// (without one, the axis prior's).
    fn choose(
        &self,
        hyps: &[Hypothesis],
        warm: Option<&Pose3>,
        touching: Option<&Plane>,
    ) -> Choice {
        let cfg = &self.config.hypotheses;
        let floor = cfg.score_floor_m;
        let score = |h: &Hypothesis| h.score_m.max(floor);
        let best = (0..hyps.len())
            .min_by(|&a, &b| hyps[a].score_m.total_cmp(&hyps[b].score_m))
            .unwrap_or(0);
        let limit = score(&hyps[best]) * cfg.ambiguity_ratio;
        let fits = |i: usize| score(&hyps[i]) <= limit;
        // In contact, of the hypotheses that fit, the ones whose tool reaches the surface
        // (within `contact_band_m` of the one that comes nearest to touching it): a pose turned
        // end for end about an off-centre grasp holds its other end there.
        let gaps: [f64; MAX_HYPOTHESES] = std::array::from_fn(|i| match (touching, hyps.get(i)) {
            (Some(p), Some(h)) => clearance(&self.surface, &h.x_grasp_tool, p).abs(),
            _ => 0.0,
        });
        let nearest_gap = (0..hyps.len())
            .filter(|&i| fits(i))
            .map(|i| gaps[i])
            .fold(f64::INFINITY, f64::min);
        let near = |i: usize| {
            fits(i) && (cfg.contact_band_m <= 0.0 || gaps[i] <= nearest_gap + cfg.contact_band_m)
        };
        // Continuity: the warm start's axis, or without one the axis prior.
        let reference = warm.map_or_else(
            || Vector3::from(self.config.icp.axis_prior_grasp).normalize(),
            |w| w.rotation * Vector3::z(),
        );
        let off = |h: &Hypothesis| {
            (h.x_grasp_tool.rotation * Vector3::z())
                .dot(&reference)
                .clamp(-1.0, 1.0)
                .acos()
        };
        let index = (0..hyps.len())
            .filter(|&i| near(i))
            .min_by(|&a, &b| off(&hyps[a]).total_cmp(&off(&hyps[b])))
            .unwrap_or(best);
        let chosen = &hyps[index].x_grasp_tool;
        let distinct = |h: &Hypothesis| axis_angle(&h.x_grasp_tool, chosen) > cfg.gate_rad;
        let runner_up_m = hyps
            .iter()
            .filter(|h| distinct(h))
            .map(|h| h.score_m)
            .min_by(f64::total_cmp);
        // A differing fit is a real alternative unless continuity rules it out: from a warm
        // start, a turn of more than a quarter turn in one step.
        let plausible = |h: &Hypothesis| {
            warm.is_none_or(|w| axis_angle(&h.x_grasp_tool, w) < std::f64::consts::FRAC_PI_2)
        };
        let ambiguous =
            (0..hyps.len()).any(|i| near(i) && distinct(&hyps[i]) && plausible(&hyps[i]));
        Choice {
            index,
            runner_up_m,
            ambiguous,
        }
    }

    fn slot(&self) -> &Mutex<Scratch> {
        let workers = self.pool.len() - 1;
        let i = rayon::current_thread_index().map_or(workers, |i| i % workers);
        &self.pool[i]
    }

    /// Estimates the tool pose of one state with the model's own buffers (one per rayon worker
    /// plus one for other threads, which then take turns).
    pub fn estimate(&self, input: &ObservationInput<'_>, seed: u64) -> Result<Estimate> {
        let mut s = self.slot().lock().unwrap_or_else(|e| e.into_inner());
        self.estimate_with(input, seed, &mut s)
    }

    /// Estimates every state of `inputs` in parallel into `out` (resized to match; it does not
    /// reallocate once its capacity suffices). Item `i` uses the seed
    /// [`item_seed`]`(base_seed, i)`, so the result does not depend on the thread count and
    /// equals [`ObservationModel::estimate`] item by item.
    pub fn estimate_batch(
        &self,
        inputs: &[ObservationInput<'_>],
        base_seed: u64,
        out: &mut Vec<Result<Estimate>>,
    ) {
        out.clear();
        out.resize(inputs.len(), Err(Error::Empty { what: "batch slot" }));
        out.par_iter_mut()
            .zip(inputs.par_iter())
            .enumerate()
            .for_each(|(i, (o, input))| {
                *o = self.estimate(input, item_seed(base_seed, i));
            });
    }
}

#[cfg(test)]
mod seed_tests {
    use super::item_seed;

    #[test]
    fn item_seeds_are_splitmix64_of_seed_and_index() {
        // splitmix64's reference outputs (the first for seed 0 is 0xe220a8397b1dcdaf); the
        // batch results, recorded in tests and docs, depend on these values.
        assert_eq!(item_seed(0, 0), 0xa706_dd2f_4d19_7e6f);
        assert_eq!(item_seed(42, 7), 0x6eab_8625_df26_8fbc);
        assert_ne!(item_seed(42, 7), item_seed(42, 8));
    }
}
