//! The observation model `g`: imprint, ICP, contact projection, one state or a batch.

use crate::config::{IcpVariant, ObservationConfig};
use crate::contact::{Plane, in_contact, project_to_contact, project_to_contact_along};
use crate::error::{Error, Result};
use crate::icp::register_with;
use crate::imprint::{
    CameraRig, Deformation, ImprintExtractor, ImprintScratch, ImprintStats, RestSurface,
    principal_axis_yz,
};
use crate::surface::ToolSurface;
use membrane_core::Side;
use membrane_core::math::{
    Matrix3, Point3, Pose3, UnitQuat, Vector3, planar_from_pose, planar_pose,
};
use membrane_core::state::{CROP_HEIGHT, CROP_WIDTH};
use membrane_core::{CameraInfo, Wrench};
use membrane_scene::{GripperModel, ToolModel};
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
}

/// The observation model for one tool.
pub struct ObservationModel {
    config: ObservationConfig,
    gripper: GripperModel,
    cameras: CameraRig,
    extractor: ImprintExtractor,
    surface: ToolSurface,
    pool: Vec<Mutex<Scratch>>,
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
                })
            })
            .collect();
        Ok(Self {
            config,
            cameras: CameraRig::new(&gripper),
            gripper,
            extractor,
            surface,
            pool,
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
        let planar = icp.variant == IcpVariant::Planar;
        if icp.warm_start
            && let Some(w) = warm_start.filter(|w| finite_pose(w))
        {
            if planar {
                let q = planar_from_pose(w);
                let (y, z, th) = (q.y_m, q.z_m, q.theta_rad);
                return planar_pose(y, z, th);
            }
            return *w;
        }
        let prior = warm_start
            .filter(|w| finite_pose(w))
            .map(|w| w.rotation * Vector3::z())
            .unwrap_or_else(|| Vector3::from(icp.axis_prior_grasp));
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
        // A warm start replaces the imprint's axis (`initial_pose`): no axis points then.
        let axis =
            !(self.config.icp.warm_start && input.warm_start.is_some_and(|w| finite_pose(&w)));
        let imprint =
            self.extractor
                .extract_with(input.deformation, &cams, &mut scratch.imprint, axis);
        let t_icp = Instant::now();
        scratch.times.imprint_s += (t_icp - t_imprint).as_secs_f64();
        let imprint = imprint?;
        let points = scratch.imprint.points();
        let axis_points = scratch.imprint.axis_points();
        let x0 = self.initial_pose(points, axis_points, input.warm_start.as_ref(), seed);
        let r = register_with(
            points,
            &self.surface,
            x0.inverse(),
            &self.config.icp,
            &mut scratch.hints,
        );
        let t_projection = Instant::now();
        scratch.times.icp_s += (t_projection - t_icp).as_secs_f64();
        let r = r?;
        scratch.times.icp_iterations += r.iterations;
        let mut x_grasp_tool = r.x_target_source.inverse();
        let mut contact = false;
        let mut shift = 0.0;
        if self.config.contact.enabled
            && let Some(plane) = &input.plane_grasp
        {
            let f = &input.wrench_ft;
            if !(f.force_n.iter().all(|v| v.is_finite())) {
                return Err(Error::InvalidInput {
                    field: "wrench_ft",
                    reason: "not finite",
                });
            }
            if in_contact(
                f,
                &self.gripper.x_grasp_ft,
                plane,
                self.config.contact.force_threshold_n,
            ) {
                contact = true;
                let cfg = &self.config.contact;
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
        scratch.times.projection_s += t_projection.elapsed().as_secs_f64();
        if !finite_pose(&x_grasp_tool) {
            return Err(Error::Diverged {
                iterations: r.iterations,
            });
        }
        Ok(Estimate {
            x_grasp_tool,
            planar: planar_from_pose(&x_grasp_tool),
            rmse_m: r.rmse_m,
            iterations: r.iterations,
            imprint,
            in_contact: contact,
            contact_shift_m: shift,
        })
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
