//! The simulated world: gripper, two membranes, the grasped tool, an environment surface, the
//! impedance robot and the sensors' noise. [`crate::backend`] wraps it in the sensor traits.

use crate::config::SimConfig;
use crate::error::{Error, Result};
use crate::geometry::{ray_entry, support_point, support_tool};
use crate::mechanics::{
    EnvAnchor, Forces, GraspAnchor, PlaneInC, SOLVER_TOLERANCE_N, SubstepProblem, rot2,
};
use crate::membrane::{ContactStats, Membrane};
use crate::render::MembraneRenderer;
use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, Vector3, planar_from_pose, planar_pose};
use membrane_core::robot_model::{action_for_motion, grasp_motion};
use membrane_core::{CameraInfo, DepthFrame, GripperAction, Wrench, WrenchSample};
use membrane_scene::{GripperModel, ToolKind, ToolModel};
use nalgebra::{Vector2, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// How often a substep without an equilibrium is halved (continuation in the load) before the
/// action is stopped at the last equilibrium and reported as failed.
pub const MAX_SPLITS: usize = 3;

/// How closely the two bubbles' obstacles and deflections must mirror each other for one
/// membrane solve to serve both, metres (rounding of the ray casts, far below the solver's
/// tolerance).
pub const MIRROR_TOLERANCE_M: f64 = 1e-12;

/// Slack of the ink's edge, metres: far below a pixel, above the rounding of a tip position.
const INK_SLACK_M: f64 = 1e-9;

/// Standard gravity, m/s^2 (the core's, which the F/T compensation uses too).
pub use membrane_core::GRAVITY_M_PER_S2;

/// A binary ink mask over a surface at a fixed resolution, row-major, rows along the surface's
/// y axis and columns along its x axis, pixel (0, 0) at the surface's (-x, -y) corner.
#[derive(Debug, Clone, PartialEq)]
pub struct InkMask {
    /// Columns.
    pub width_px: usize,
    /// Rows.
    pub height_px: usize,
    /// Pixel size, metres (0.001: 1 px/mm).
    pub resolution_m: f64,
    /// `true` where ink was deposited.
    pub data: Vec<bool>,
}

impl InkMask {
    /// An empty mask covering `size_m` at `resolution_m`.
    pub fn new(size_m: [f64; 2], resolution_m: f64) -> Self {
        let width_px = (size_m[0] / resolution_m).round().max(1.0) as usize;
        let height_px = (size_m[1] / resolution_m).round().max(1.0) as usize;
        Self {
            width_px,
            height_px,
            resolution_m,
            data: vec![false; width_px * height_px],
        }
    }

    /// Number of inked pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|d| **d).count()
    }

    /// Whether pixel `(col, row)` is inked; `false` outside.
    pub fn get(&self, col: usize, row: usize) -> bool {
        col < self.width_px && row < self.height_px && self.data[row * self.width_px + col]
    }

    /// The pixel `(col, row)` holding the surface point `(x_m, y_m)` (surface frame, origin at
    /// the centre); `None` outside the mask or for non-finite coordinates.
    pub fn pixel_at(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let col = (x_m / self.resolution_m + 0.5 * self.width_px as f64).floor();
        let row = (y_m / self.resolution_m + 0.5 * self.height_px as f64).floor();
        let inside =
            col >= 0.0 && row >= 0.0 && col < self.width_px as f64 && row < self.height_px as f64;
        inside.then_some((col as usize, row as usize))
    }

    /// Whether the surface point `(x_m, y_m)` (surface frame, metres, origin at the centre) is
    /// inked; `None` outside the mask.
    pub fn inked_at(&self, x_m: f64, y_m: f64) -> Option<bool> {
        self.pixel_at(x_m, y_m).map(|(c, r)| self.get(c, r))
    }

    /// The centre of pixel `(col, row)` in the surface frame, metres.
    pub fn pixel_centre_m(&self, col: usize, row: usize) -> (f64, f64) {
        (
            (col as f64 + 0.5 - 0.5 * self.width_px as f64) * self.resolution_m,
            (row as f64 + 0.5 - 0.5 * self.height_px as f64) * self.resolution_m,
        )
    }

    /// Inks a capsule from `a` to `b` (surface coordinates, metres, origin at the centre):
    /// every pixel whose centre lies within `radius_m` of the segment, the radius at least half
    /// a pixel, so that ink narrower than a pixel still darkens the pixels it runs over (a
    /// 0.8 mm line along a pixel boundary would otherwise ink nothing at 1 px/mm).
    fn stroke(&mut self, a: Vector2<f64>, b: Vector2<f64>, radius_m: f64) {
        let radius_m = radius_m.max(0.5 * self.resolution_m);
        let half = Vector2::new(
            0.5 * self.width_px as f64 * self.resolution_m,
            0.5 * self.height_px as f64 * self.resolution_m,
        );
        let lo = a.inf(&b) - Vector2::repeat(radius_m) + half;
        let hi = a.sup(&b) + Vector2::repeat(radius_m) + half;
        let res = self.resolution_m;
        let c0 = (lo.x / res).floor().max(0.0) as usize;
        let r0 = (lo.y / res).floor().max(0.0) as usize;
        let c1 = ((hi.x / res).ceil().max(0.0) as usize).min(self.width_px);
        let r1 = ((hi.y / res).ceil().max(0.0) as usize).min(self.height_px);
        let ab = b - a;
        let len2 = ab.norm_squared();
        for row in r0..r1 {
            for col in c0..c1 {
                let p = Vector2::new((col as f64 + 0.5) * res, (row as f64 + 0.5) * res) - half;
                let t = if len2 > 0.0 {
                    ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                // 1 nm of slack: a line along a pixel boundary puts pixel centres at exactly
                // the stroke's radius, and the tip's rounding must not decide them.
                if (p - (a + ab * t)).norm() <= radius_m + INK_SLACK_M {
                    self.data[row * self.width_px + col] = true;
                }
            }
        }
    }
}

/// An environment surface as the simulator sees it: the scene's surface (loaded from its URDF,
/// the only description of it) and the ink a marker left on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    /// The surface: frame (origin at the centre of the top face, z out of it), extent along
    /// the frame's x and y, friction.
    pub scene: membrane_scene::Surface,
    /// The ink a marker left (1 px/mm, columns along the surface's x).
    pub ink: InkMask,
}

impl Surface {
    /// The simulator's view of a surface of the scene, with an empty 1 px/mm ink mask.
    pub fn from_scene(scene: membrane_scene::Surface) -> Self {
        let ink = InkMask::new(scene.extent_m, 0.001);
        Self { scene, ink }
    }

    /// Loads a shipped surface by name (`whiteboard`, `table`), see
    /// [`membrane_scene::Surface::load`].
    pub fn load(name: &str) -> Result<Self> {
        Ok(Self::from_scene(membrane_scene::Surface::load(name)?))
    }

    /// Pose of the surface frame in the world.
    pub fn x_world_surface(&self) -> &Pose3 {
        &self.scene.x_world_surface
    }

    /// Coulomb friction between this surface and a tool (the scene's combination rule,
    /// [`membrane_scene::Surface::friction_with`]).
    pub fn friction_with(&self, tool: &ToolModel) -> f64 {
        self.scene.friction_with(tool)
    }
}

/// The simulator's ground truth, for evaluation and tests only.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// In-hand tool pose; `None` when no tool is held.
    pub in_hand: Option<InHandPose>,
    /// Tool pose in the world; `None` when no tool is held.
    pub x_world_tool: Option<Pose3>,
    /// Measured (lagging) grasp pose.
    pub x_world_grasp: Pose3,
    /// Commanded grasp pose.
    pub x_world_grasp_command: Pose3,
    /// Grip force per bubble (left, right), N.
    pub grip_n: [f64; 2],
    /// Contact statistics per bubble.
    pub contact: [ContactStats; 2],
    /// Force of the environment on the tool, world frame, N.
    pub env_force_world_n: Vector3,
    /// Environment contact point (centre of pressure), world frame.
    pub env_contact_world: Option<Point3>,
    /// The grasp's translational friction limit was active in the last substep.
    pub slip_translation: bool,
    /// The grasp's torsional friction limit was active in the last substep.
    pub slip_rotation: bool,
    /// The environment contact slid in the last substep.
    pub env_sliding: bool,
    /// The tool has left the hand.
    pub dropped: bool,
    /// Every substep of the last action found an equilibrium (`!last_action.failed`).
    pub converged: bool,
    /// Force of the environment on the hand (fingers and plates touching the surface), world
    /// frame, N; it reaches the wrist.
    pub hand_env_force_world_n: Vector3,
    /// What the last action did.
    pub last_action: ActionReport,
}

/// What one [`World::execute`] did.
///
/// Every state the world keeps is an equilibrium: a substep is accepted only when its balance
/// residual is below [`SOLVER_TOLERANCE_N`]. A substep that finds none even after
/// [`MAX_SPLITS`] halvings stops the action there (the command stays at the last
/// equilibrium, like a robot that faults) and the action is reported as failed; no substep is
/// ever forced through.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActionReport {
    /// Substeps accepted (each one an equilibrium).
    pub substeps: usize,
    /// Equilibrium solves attempted.
    pub solves: usize,
    /// Substeps halved because no equilibrium was found at once.
    pub splits: usize,
    /// Solves that needed the energy descent (a snap-through to another equilibrium).
    pub energy_descents: usize,
    /// The largest balance residual of an accepted substep, N (torques divided by
    /// [`crate::mechanics::LEVER_M`]); always below [`SOLVER_TOLERANCE_N`].
    pub worst_residual_n: f64,
    /// A substep had no equilibrium: the action stopped at the last one.
    pub failed: bool,
    /// Fraction of the action executed (1 unless `failed`).
    pub completed_fraction: f64,
    /// The tool left the hand during the action.
    pub dropped: bool,
    /// The fingers stopped short of the commanded width because the tool reached a plate (the
    /// membranes cannot be squeezed past their apex height).
    pub width_stopped: bool,
}

/// Everything about the grasped tool.
#[derive(Debug, Clone)]
struct Held {
    tool: ToolModel,
    /// The tool with only the convex-hull vertices of its sampled points: the same support
    /// points ([`support_point`]) for a fraction of the work.
    support_tool: ToolModel,
    q: InHandPose,
    anchor: GraspAnchor,
    env: EnvAnchor,
    forces: Forces,
    last_ink: Option<Vector2<f64>>,
    /// The grasp's (shear, torsion) stiffness of the last accepted substep.
    stiffness: Option<(f64, f64)>,
}

/// Running counts of the equilibrium solves, for diagnostics and benches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SolverCounters {
    /// Equilibrium solves attempted.
    pub solves: u64,
    /// Substeps halved because their solve did not converge.
    pub splits: u64,
    /// Substeps without an equilibrium after every split (each stopped its action).
    pub unconverged: u64,
    /// Actions stopped because a substep had no equilibrium (failed transitions).
    pub failed_actions: u64,
    /// Solves that needed the energy descent.
    pub energy_descents: u64,
}

/// How many times an action's substep cap (`max_substeps`) a [`World::move_to`] may take.
pub const MOVE_SUBSTEP_FACTOR: f64 = 50.0;

/// The independent noise sources of the world's sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NoiseStream {
    LeftCamera = 0,
    RightCamera = 1,
    Wrench = 2,
    /// The F/T drift's random walk (one step per change of state, not a read).
    Drift = 3,
}

impl NoiseStream {
    fn camera(side: Side) -> Self {
        match side {
            Side::Left => Self::LeftCamera,
            Side::Right => Self::RightCamera,
        }
    }
}

/// A wrench-shaped vector: `force` on the three force axes, `torque` on the torque axes.
fn per_axis(force: f64, torque: f64) -> [f64; 6] {
    [force, force, force, torque, torque, torque]
}

/// SplitMix64's finaliser: a bijective mix of 64 bits, to key the noise generators.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The simulated world.
#[derive(Debug, Clone)]
pub struct World {
    config: SimConfig,
    gripper: GripperModel,
    membranes: [Membrane; 2],
    renderers: [MembraneRenderer; 2],
    surface: Option<Surface>,
    held: Option<Held>,
    dropped: bool,
    last_action: ActionReport,
    counters: SolverCounters,
    hand_points_g: Vec<Vector2<f64>>,
    x_world_cmd: Pose3,
    lag: Vector6<f64>,
    width_m: f64,
    /// The seed of every sensor noise draw (see [`World::read_ft`]).
    noise_seed: u64,
    /// Counts the changes of the world's state since the reset: what sensor noise is keyed on.
    epoch: u64,
    /// Reads of each sensor stream ([`NoiseStream`]) since the state last changed.
    reads: [u64; 4],
    time_ns: u64,
    camera_seq: [u64; 2],
    ft_seq: u64,
    ft_drift: Vector6<f64>,
    ft_bias: Vector6<f64>,
}

impl World {
    /// A world with the gripper open at the world origin, no tool and no surface.
    ///
    /// The preset's `pad_geometry`, if any, replaces the gripper's bubbles.
    pub fn new(config: SimConfig, mut gripper: GripperModel, seed: u64) -> Result<Self> {
        config.validate()?;
        if let Some(pad) = &config.pad_geometry {
            gripper.bubble = pad.geometry;
            gripper.apex_gap_at_zero_width_m = pad.apex_gap_at_zero_width_m;
            gripper.apex_gap_per_width = pad.apex_gap_per_width;
        }
        let membrane = Membrane::new(&gripper.bubble, config.membrane);
        let renderer = |side: Side| {
            MembraneRenderer::new(
                CameraInfo::pico_flexx(side.camera_frame_id()),
                &membrane.grid.rest,
                config.camera,
            )
        };
        // Both cameras share intrinsics and rest shape: trace the rays once.
        let left = renderer(Side::Left);
        let mut right = left.clone();
        right.info = CameraInfo::pico_flexx(Side::Right.camera_frame_id());
        let renderers = [left, right];
        // The finger plates' corners (around each footprint) in the grasp plane: what of the
        // hand can touch a surface first.
        let (a, b) = (
            gripper.bubble.semi_axis_long_m,
            gripper.bubble.semi_axis_short_m,
        );
        let hand_points_g = vec![
            Vector2::new(-b, a),
            Vector2::new(b, a),
            Vector2::new(-b, -a),
            Vector2::new(b, -a),
        ];
        Ok(Self {
            hand_points_g,
            membranes: [membrane.clone(), membrane],
            renderers,
            gripper,
            surface: None,
            held: None,
            dropped: false,
            last_action: ActionReport::default(),
            counters: SolverCounters::default(),
            x_world_cmd: Pose3::identity(),
            lag: Vector6::zeros(),
            width_m: 0.0,
            noise_seed: seed,
            epoch: 0,
            reads: [0; 4],
            time_ns: 0,
            camera_seq: [0; 2],
            ft_seq: 0,
            ft_drift: Vector6::zeros(),
            ft_bias: Vector6::zeros(),
            config,
        })
    }

    /// Resets the world for a new episode as if it were made anew with `seed`: the noise
    /// keys, the clock, the F/T drift and bias, the camera and F/T sequence numbers and the solver
    /// counters restart, the tool is released, the gripper returns open to the world origin
    /// and the surface (if any) keeps its place with its ink cleared. Episode `i` of a run is
    /// then the same whatever ran before it.
    pub fn reset(&mut self, seed: u64) {
        self.held = None;
        self.dropped = false;
        self.last_action = ActionReport::default();
        self.counters = SolverCounters::default();
        self.x_world_cmd = Pose3::identity();
        self.lag = Vector6::zeros();
        self.width_m = 0.0;
        self.noise_seed = seed;
        self.epoch = 0;
        self.reads = [0; 4];
        self.time_ns = 0;
        self.camera_seq = [0; 2];
        self.ft_seq = 0;
        self.ft_drift = Vector6::zeros();
        self.ft_bias = Vector6::zeros();
        self.membranes.iter_mut().for_each(Membrane::reset);
        if let Some(surface) = &mut self.surface {
            surface.ink.data.iter_mut().for_each(|d| *d = false);
        }
    }

    /// Counts of equilibrium solves, splits and non-converged substeps so far.
    pub fn solver_counters(&self) -> SolverCounters {
        self.counters
    }

    /// The preset in use.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The gripper model in use (with the preset's pad geometry applied).
    pub fn gripper(&self) -> &GripperModel {
        &self.gripper
    }

    /// Sets (or removes) the environment surface.
    pub fn set_surface(&mut self, surface: Option<Surface>) {
        self.state_changed();
        self.surface = surface;
    }

    /// The environment surface and its ink.
    pub fn surface(&self) -> Option<&Surface> {
        self.surface.as_ref()
    }

    /// The ink mask of the surface, if there is one.
    pub fn ink_mask(&self) -> Option<&InkMask> {
        self.surface.as_ref().map(|s| &s.ink)
    }

    /// Current commanded grasp width, metres.
    pub fn width_m(&self) -> f64 {
        self.width_m
    }

    /// Simulated time, nanoseconds.
    pub fn time_ns(&self) -> u64 {
        self.time_ns
    }

    /// Measured grasp pose: the command displaced by the impedance lag.
    pub fn x_world_grasp(&self) -> Pose3 {
        self.x_world_cmd * planar_pose(self.lag[3], self.lag[4], self.lag[5])
    }

    /// Commanded grasp pose.
    pub fn x_world_grasp_command(&self) -> Pose3 {
        self.x_world_cmd
    }

    /// Moves the gripper (command and measured pose) to `x_world_grasp` instantly, with no
    /// tool-environment interaction on the way (set-up between episodes).
    pub fn teleport(&mut self, x_world_grasp: Pose3) {
        self.state_changed();
        self.x_world_cmd = x_world_grasp;
        self.lag = Vector6::zeros();
        if let Some(h) = &mut self.held {
            h.env = EnvAnchor::default();
        }
    }

    /// Grasps `tool` at in-hand pose `q` with width `width_m`, the gripper at `x_world_grasp`.
    ///
    /// The membranes stick to the tool where they touch it (no elastic stress). Fails if the
    /// width does not squeeze the tool hard enough to hold it (`min_grip_n`).
    pub fn grasp(
        &mut self,
        tool: ToolModel,
        x_world_grasp: Pose3,
        width_m: f64,
        q: InHandPose,
    ) -> Result<()> {
        self.state_changed();
        self.x_world_cmd = x_world_grasp;
        self.lag = Vector6::zeros();
        self.width_m = width_m;
        self.dropped = false;
        let p = Vector2::new(q.y_m, q.z_m);
        self.held = Some(Held {
            anchor: GraspAnchor {
                material_tool: rot2(-q.theta_rad, -p),
                theta_rad: q.theta_rad,
            },
            support_tool: support_tool(&tool),
            tool,
            q,
            env: EnvAnchor::default(),
            forces: Forces::default(),
            last_ink: None,
            stiffness: None,
        });
        self.membranes.iter_mut().for_each(Membrane::reset);
        let grip = self.update_membranes();
        if grip < self.config.grasp.min_grip_n {
            self.held = None;
            self.membranes.iter_mut().for_each(Membrane::reset);
            return Err(Error::State {
                operation: "grasp".to_owned(),
                reason: format!(
                    "width {width_m} m gives a grip of {grip:.3} N, below the {} N needed",
                    self.config.grasp.min_grip_n
                ),
            });
        }
        Ok(())
    }

    /// Places a tool at in-hand pose `q` with width `width_m` and solves the membranes, with
    /// no mechanics (the observation model's accuracy check). A width that does not touch the
    /// tool leaves the membranes at rest; the tool is then not considered held.
    pub fn place_tool(
        &mut self,
        tool: ToolModel,
        width_m: f64,
        q: InHandPose,
    ) -> [ContactStats; 2] {
        self.state_changed();
        let x = self.x_world_grasp();
        if self.grasp(tool, x, width_m, q).is_err() {
            return [ContactStats::default(); 2];
        }
        [self.membranes[0].stats(), self.membranes[1].stats()]
    }

    /// Brings the held tool onto the surface and presses until the surface pushes back with
    /// `force_n` along its normal (set-up of an episode that starts in contact, and of the
    /// observation model's in-contact accuracy check).
    ///
    /// The grasp is first settled under gravity where it is (one action that does not move),
    /// then the gripper is teleported along the surface normal so that the tool's lowest
    /// sample point is `gap_m` above the surface (no interaction on the way), the F/T sensor
    /// is biased there, then the gripper moves towards the surface in actions of `step_m`
    /// (projected into the grasp plane) until the normal force reaches `force_n` or
    /// `max_steps` actions have run. The tool turns and slides in the hand on the way,
    /// as it would on the robot. Returns the normal force reached, newtons.
    ///
    /// Fails without a held tool, without a surface, when the surface normal lies along the
    /// grasp axis (the planar gripper cannot move towards it), or when the tool drops.
    pub fn press_onto_surface(
        &mut self,
        force_n: f64,
        gap_m: f64,
        step_m: f64,
        max_steps: usize,
    ) -> Result<f64> {
        self.state_changed();
        let state_error = |reason: &str| Error::State {
            operation: "press_onto_surface".to_owned(),
            reason: reason.to_owned(),
        };
        if self.held.is_none() || self.surface.is_none() {
            return Err(state_error("needs a held tool and a surface"));
        }
        // Settle the grasp under gravity first, so the bias below includes the tool's weight.
        let width = self.width_m;
        self.execute(GripperAction::new(width, 0.0, 0.0, 0.0))?;
        let (Some(held), Some(surface)) = (&self.held, &self.surface) else {
            return Err(state_error("the tool dropped while settling"));
        };
        let normal_w = surface.x_world_surface().rotation * Vector3::z();
        let origin_w = surface.x_world_surface().translation.vector;
        let x_world_tool = self.x_world_grasp() * held.q.to_pose();
        let lowest_m = held
            .tool
            .points_tool
            .iter()
            .map(|p| normal_w.dot(&((x_world_tool * p).coords - origin_w)))
            .fold(f64::INFINITY, f64::min);
        // The approach direction in the grasp plane (grasp y-z).
        let down_g = self.x_world_cmd.rotation.inverse() * -normal_w;
        let planar = Vector2::new(down_g.y, down_g.z);
        if !(lowest_m.is_finite() && planar.norm() > 0.5) {
            return Err(state_error(
                "the surface normal must lie in the grasp plane, within 60 deg",
            ));
        }
        let mut x = self.x_world_cmd;
        x.translation.vector -= normal_w * (lowest_m - gap_m);
        self.teleport(x);
        self.bias_ft();
        let step = planar.normalize() * step_m;
        let (dy, dz, _) = action_for_motion(&x, &InHandPose::new(step.x, step.y, 0.0));
        let mut reached = 0.0;
        for _ in 0..max_steps {
            self.execute(GripperAction::new(width, dy, dz, 0.0))?;
            if self.dropped {
                return Err(state_error("the tool dropped out of the hand"));
            }
            reached = normal_w.dot(&self.ground_truth().env_force_world_n);
            if reached >= force_n {
                break;
            }
        }
        Ok(reached)
    }

    /// Removes the tool from the hand and relaxes the membranes.
    pub fn release(&mut self) {
        self.state_changed();
        self.held = None;
        self.membranes.iter_mut().for_each(Membrane::reset);
    }

    /// The held tool, if any.
    pub fn tool(&self) -> Option<&ToolModel> {
        self.held.as_ref().map(|h| &h.tool)
    }

    /// Whether the tool has dropped out of the hand since the last grasp.
    pub fn dropped(&self) -> bool {
        self.dropped
    }

    /// A membrane (0 left, 1 right).
    pub fn membrane(&self, side: Side) -> &Membrane {
        &self.membranes[side.index()]
    }

    /// A bubble's renderer.
    pub fn renderer(&self, side: Side) -> &MembraneRenderer {
        &self.renderers[side.index()]
    }

    /// Solves both membranes for the current tool pose and width; returns the total grip.
    fn update_membranes(&mut self) -> f64 {
        let Some(held) = &self.held else {
            return 0.0;
        };
        let x_grasp_tool = held.q.to_pose();
        let tool = &held.tool;
        let gripper = &self.gripper;
        let width = self.width_m;
        let [left, right] = &mut self.membranes;
        for (m, side) in [(&mut *left, Side::Left), (&mut *right, Side::Right)] {
            let x_fp_tool = gripper.x_grasp_footprint(side, width).inverse() * x_grasp_tool;
            set_obstacle(m, tool, &x_fp_tool);
        }
        // A tool symmetric about the grasp plane gives the two bubbles mirror-image problems
        // (to rounding): one solve serves both.
        if left.mirrors(right, MIRROR_TOLERANCE_M) {
            let a = left.solve();
            right.copy_mirrored(left);
            return 2.0 * a.grip_n;
        }
        let (a, b) = rayon::join(|| left.solve(), || right.solve());
        a.grip_n + b.grip_n
    }

    /// Checks an action at the world's door: every component finite, the width within
    /// `[0, robot.max_width_m]`, the translation within `robot.max_step_m`, the rotation within
    /// `robot.max_step_rad`, and the substeps it needs within `robot.max_substeps`.
    pub fn validate_action(&self, action: &GripperAction) -> Result<usize> {
        let r = &self.config.robot;
        let bad = |field: &str, reason: String| Error::InvalidParameter {
            field: format!("action.{field}"),
            reason,
        };
        for (field, v) in [
            ("grasp_width_m", action.grasp_width_m),
            ("dy_m", action.dy_m),
            ("dz_m", action.dz_m),
            ("dphi_rad", action.dphi_rad),
        ] {
            if !v.is_finite() {
                return Err(bad(field, format!("must be finite, got {v}")));
            }
        }
        if !(0.0..=r.max_width_m).contains(&action.grasp_width_m) {
            return Err(bad(
                "grasp_width_m",
                format!(
                    "must lie in [0, {}] m, got {}",
                    r.max_width_m, action.grasp_width_m
                ),
            ));
        }
        let dist = action.dy_m.hypot(action.dz_m);
        if dist > r.max_step_m {
            return Err(bad(
                "dy_m, dz_m",
                format!("moves {dist} m, more than {} m per action", r.max_step_m),
            ));
        }
        if action.dphi_rad.abs() > r.max_step_rad {
            return Err(bad(
                "dphi_rad",
                format!(
                    "turns {} rad, more than {} rad per action",
                    action.dphi_rad, r.max_step_rad
                ),
            ));
        }
        let dw = action.grasp_width_m - self.width_m;
        let n = [
            dist / r.substep_m,
            action.dphi_rad.abs() / r.substep_rad,
            dw.abs() / r.substep_width_m,
            1.0,
        ]
        .into_iter()
        .fold(0.0f64, f64::max)
        .ceil();
        if n > r.max_substeps as f64 {
            return Err(bad(
                "action",
                format!("needs {n} substeps, more than {}", r.max_substeps),
            ));
        }
        Ok(n as usize)
    }

    /// Executes one action in substeps (see `membrane_core::Robot::execute`): the grasp
    /// frame follows `membrane_core::robot_model::grasp_motion` from its pose at the start
    /// (`(dy, dz)` along the horizontal and downward vertical of the grasp plane, `dphi` about
    /// the grasp axis), the width goes to `grasp_width_m`.
    ///
    /// Rejects a non-finite or out-of-range action ([`World::validate_action`]) with an error
    /// and leaves the world as it was. Every substep ends in an equilibrium; one that has none
    /// stops the action (see [`ActionReport`]).
    pub fn execute(&mut self, action: GripperAction) -> Result<ActionReport> {
        let n = self.validate_action(&action)?;
        self.state_changed();
        let start = self.x_world_cmd;
        let w0 = self.width_m;
        let dw = action.grasp_width_m - w0;
        let mut report = ActionReport {
            completed_fraction: 1.0,
            ..ActionReport::default()
        };
        let mut from = start;
        let mut w_from = w0;
        for i in 1..=n {
            let s = i as f64 / n as f64;
            let cmd = start
                * grasp_motion(
                    &start,
                    s * action.dy_m,
                    s * action.dz_m,
                    s * action.dphi_rad,
                );
            let w = w0 + s * dw;
            if !self.substep_split(from, cmd, w_from, w, 0, &mut report) {
                report.failed = true;
                report.completed_fraction = (i - 1) as f64 / n as f64;
                self.counters.failed_actions += 1;
                break;
            }
            from = cmd;
            w_from = w;
        }
        // Final solve at the settled pose, for rendering. The last substep's equilibrium may
        // have carried the tool out of the membranes (pushed along its axis through the
        // grasp): with no grip left it is not held.
        self.settle_membranes();
        report.dropped = self.dropped && self.held.is_none();
        self.last_action = report;
        Ok(report)
    }

    /// Solves the membranes at the settled pose; a held tool they no longer grip drops.
    fn settle_membranes(&mut self) {
        let grip = self.update_membranes();
        if self.held.is_some() && grip < self.config.grasp.min_grip_n {
            self.drop_tool();
        }
    }

    /// Moves the commanded grasp frame to `x_world_grasp` along a straight, slerped path at the
    /// width it has, in substeps of the robot's `substep_m` / `substep_rad`, each ending in an
    /// equilibrium like those of [`World::execute`] (a substep with none stops the move and
    /// flags the report as failed). A move is a set-up motion through free space, longer than
    /// one action: its path is capped at `MOVE_SUBSTEP_FACTOR x max_substeps` substeps, so a
    /// finite but absurd target is an error, not a hang.
    pub fn move_to(&mut self, x_world_grasp: Pose3) -> Result<ActionReport> {
        let t = x_world_grasp.translation.vector;
        let q = x_world_grasp.rotation.coords;
        if !(t.iter().all(|v| v.is_finite()) && q.iter().all(|v| v.is_finite())) {
            return Err(Error::InvalidParameter {
                field: "x_world_grasp".to_owned(),
                reason: "is not finite".to_owned(),
            });
        }
        self.state_changed();
        let start = self.x_world_cmd;
        let r = &self.config.robot;
        let dist = (t - start.translation.vector).norm();
        let angle = start.rotation.angle_to(&x_world_grasp.rotation);
        let n = (dist / r.substep_m)
            .max(angle / r.substep_rad)
            .max(1.0)
            .ceil();
        let cap = MOVE_SUBSTEP_FACTOR * r.max_substeps as f64;
        if n > cap {
            return Err(Error::InvalidParameter {
                field: "x_world_grasp".to_owned(),
                reason: format!("needs {n} substeps, more than {cap}"),
            });
        }
        let n = n as usize;
        let w = self.width_m;
        let mut report = ActionReport {
            completed_fraction: 1.0,
            ..ActionReport::default()
        };
        let mut from = start;
        for i in 1..=n {
            let cmd = start.lerp_slerp(&x_world_grasp, i as f64 / n as f64);
            if !self.substep_split(from, cmd, w, w, 0, &mut report) {
                report.failed = true;
                report.completed_fraction = (i - 1) as f64 / n as f64;
                self.counters.failed_actions += 1;
                break;
            }
            from = cmd;
        }
        self.settle_membranes();
        report.dropped = self.dropped && self.held.is_none();
        self.last_action = report;
        Ok(report)
    }

    /// The report of the last [`World::execute`].
    pub fn last_action(&self) -> ActionReport {
        self.last_action
    }

    /// Largest commanded width at which the held tool (at its in-hand pose) does not reach a
    /// finger plate: beyond it the fingers stall on the tool, the membranes squeezed flat.
    fn plate_stop_width_m(&self) -> f64 {
        let Some(held) = &self.held else {
            return f64::INFINITY;
        };
        let pose = held.q.to_pose();
        let extent = support_point(&held.support_tool, &pose, &Vector3::x())
            .x
            .max(-support_point(&held.support_tool, &pose, &-Vector3::x()).x);
        let g = &self.gripper;
        // Plate at apex_gap / 2 + apex_height from the grasp centre: stop where it meets the tool.
        let gap_needed = 2.0 * (extent - g.bubble.apex_height_m);
        if g.apex_gap_per_width < 0.0 {
            (gap_needed - g.apex_gap_at_zero_width_m) / g.apex_gap_per_width
        } else {
            f64::INFINITY
        }
    }

    fn substep_split(
        &mut self,
        from: Pose3,
        to: Pose3,
        w_from: f64,
        w_to: f64,
        depth: usize,
        report: &mut ActionReport,
    ) -> bool {
        if self.try_substep(to, w_to, depth >= MAX_SPLITS, report) {
            report.substeps += 1;
            return true;
        }
        if depth >= MAX_SPLITS {
            return false;
        }
        self.counters.splits += 1;
        report.splits += 1;
        let mid = from.lerp_slerp(&to, 0.5);
        let w_mid = 0.5 * (w_from + w_to);
        self.substep_split(from, mid, w_from, w_mid, depth + 1, report)
            && self.substep_split(mid, to, w_mid, w_to, depth + 1, report)
    }

    /// One equilibrium solve at `cmd`; returns `false` and leaves the world as it was when
    /// there is none (on the `last` try, a tool whose grasp slides with nothing supporting
    /// it drops instead).
    fn try_substep(
        &mut self,
        cmd: Pose3,
        width_m: f64,
        last: bool,
        report: &mut ActionReport,
    ) -> bool {
        let (prev_cmd, prev_width) = (self.x_world_cmd, self.width_m);
        self.x_world_cmd = cmd;
        let stop = self.plate_stop_width_m();
        if width_m > stop {
            report.width_stopped = true;
        }
        self.width_m = width_m.min(stop);
        if self.held.is_none() {
            self.lag = Vector6::zeros();
            self.time_ns += (self.config.robot.substep_duration_s * 1e9) as u64;
            return true;
        }
        let saved = [self.membranes[0].snapshot(), self.membranes[1].snapshot()];
        let grip = self.update_membranes();
        if grip < self.config.grasp.min_grip_n {
            self.drop_tool();
            return true;
        }
        let stats = [self.membranes[0].stats(), self.membranes[1].stats()];
        let cfg = &self.config;
        // Elastic stiffness from the membranes (both bubbles in parallel), not from friction.
        let (k_shear, k_torsion) = {
            let a = self.membranes[0].grasp_stiffness(&stats[0]);
            let b = self.membranes[1].grasp_stiffness(&stats[1]);
            (
                cfg.grasp.stiffness_scale * (a.0 + b.0),
                cfg.grasp.stiffness_scale * (a.1 + b.1),
            )
        };
        let Some(held) = self.held.as_mut() else {
            return true;
        };
        let prev_anchor = held.anchor;
        // Contact added by a tighter grasp takes no load: the stored elastic force (not the
        // stored displacement) carries over when the stiffness grows, so squeezing does not
        // unwind a twist. A looser grasp keeps the displacement and so sheds force.
        if let Some((ks0, kr0)) = held.stiffness {
            let q_p = Vector2::new(held.q.y_m, held.q.z_m);
            let q_th = held.q.theta_rad;
            if k_shear > ks0 && k_shear > 0.0 {
                let e = q_p + rot2(q_th, held.anchor.material_tool);
                held.anchor.material_tool = rot2(-q_th, e * (ks0 / k_shear) - q_p);
            }
            if k_torsion > kr0 && k_torsion > 0.0 {
                held.anchor.theta_rad = q_th - (q_th - held.anchor.theta_rad) * (kr0 / k_torsion);
            }
        }
        let tool = &held.support_tool;
        let mu = tool.friction_membrane * cfg.grasp.friction_scale;
        // Torsional friction radius: the pressure-weighted mean distance from the patch
        // centre (2/3 r_c for a uniform disc), weighted by each bubble's grip.
        let r_eff = cfg.grasp.torsion_radius_factor
            * (stats[0].torsion_radius_m * stats[0].grip_n
                + stats[1].torsion_radius_m * stats[1].grip_n)
            / grip;
        let rot_cw = cmd.rotation.inverse();
        let g_c = rot_cw * Vector3::new(0.0, 0.0, -tool.mass_kg * GRAVITY_M_PER_S2);
        let plane = self.surface.as_ref().map(|s| {
            let n_w = s.x_world_surface().rotation * Vector3::z();
            let n_c = rot_cw * n_w;
            let o_c =
                cmd.inverse_transform_point(&Point3::from(s.x_world_surface().translation.vector));
            let n2 = Vector2::new(n_c.y, n_c.z);
            let n2 = if n2.norm() > 1e-9 {
                n2.normalize()
            } else {
                Vector2::new(0.0, 1.0)
            };
            PlaneInC {
                point: Vector2::new(o_c.y, o_c.z),
                normal: n2,
                normal3: n_c,
            }
        });
        let env_start_c = held.env.in_contact.then(|| {
            let q = planar_from_pose(&(cmd.inverse() * held.env.tool_start_world));
            let (y, z, th) = (q.y_m, q.z_m, q.theta_rad);
            (Vector2::new(y, z), th, held.env.elastic_m)
        });
        let problem = SubstepProblem {
            tool,
            grip_n: grip,
            r_eff_m: r_eff,
            mu_membrane: mu,
            // Without a surface there is no environment contact; the value is unused.
            mu_env: self
                .surface
                .as_ref()
                .map_or(tool.friction_environment, |s| s.friction_with(tool)),
            k_shear,
            k_torsion,
            k_robot: [
                cfg.robot.stiffness_y_n_per_m,
                cfg.robot.stiffness_z_n_per_m,
                cfg.robot.stiffness_phi_nm_per_rad,
            ],
            k_env: [
                cfg.environment.normal_stiffness_n_per_m,
                cfg.environment.tangential_stiffness_n_per_m,
            ],
            weight_c: Vector2::new(g_c.y, g_c.z),
            plane,
            anchor: held.anchor,
            env_start_c,
            hand_points_g: &self.hand_points_g,
            env_last: (held.env.in_contact && held.forces.env_normal_n > 0.0)
                .then_some((held.forces.env_normal_n, held.forces.env_material_tool)),
        };
        // The lag is re-expressed in the new command frame: keep the measured pose.
        let x0 = Vector6::new(
            held.q.y_m,
            held.q.z_m,
            held.q.theta_rad,
            self.lag[3],
            self.lag[4],
            self.lag[5],
        );
        let sol = problem.solve(x0, SOLVER_TOLERANCE_N);
        let x = sol.x;
        self.counters.solves += 1;
        report.solves += 1;
        if sol.energy_descent {
            self.counters.energy_descents += 1;
            report.energy_descents += 1;
        }
        let forces = problem.forces(&x);
        let unsupported = forces.env_normal_n == 0.0 && forces.hand_env_c == Vector2::zeros();
        let too_heavy = problem.weight_c.norm() > mu * grip;
        if !sol.converged {
            if unsupported && (too_heavy || (last && forces.slip_translation)) {
                // Gravity beats the grasp's friction with nothing to hold the tool: it falls.
                self.time_ns += (self.config.robot.substep_duration_s * 1e9) as u64;
                self.drop_tool();
                return true;
            }
            if last {
                self.counters.unconverged += 1;
            }
            held.anchor = prev_anchor;
            self.x_world_cmd = prev_cmd;
            self.width_m = prev_width;
            // The membranes as they were (the solve at the restored command and width).
            for (m, s) in self.membranes.iter_mut().zip(&saved) {
                m.restore(s);
            }
            return false;
        }
        self.time_ns += (self.config.robot.substep_duration_s * 1e9) as u64;
        report.worst_residual_n = report.worst_residual_n.max(sol.residual_n);
        // Return mapping: the anchors move so that the elastic forces equal the clipped ones.
        let q_p = Vector2::new(x[0], x[1]);
        let f_g = rot2(-x[5], forces.membrane_c);
        let e = -f_g / k_shear;
        held.anchor.material_tool = rot2(-x[2], e - q_p);
        held.anchor.theta_rad = x[2] + forces.membrane_torque_nm / k_torsion;
        let tool_c = SubstepProblem::tool_in_c(&x);
        if forces.env_normal_n > 0.0 {
            let n = problem.plane.map_or(Vector2::new(0.0, 1.0), |p| p.normal);
            let t = Vector2::new(-n.y, n.x);
            held.env = EnvAnchor {
                elastic_m: -t.dot(&forces.env_c) / cfg.environment.tangential_stiffness_n_per_m,
                tool_start_world: cmd * crate::mechanics::pose_of(tool_c.0, tool_c.1),
                in_contact: true,
            };
        } else {
            held.env = EnvAnchor::default();
        }
        // The in-hand angle is kept in (-pi, pi]: a tool that spins through the grasp (a rod
        // held near its middle can turn over, its far end swinging past the hand) is at the
        // same pose after a full turn. The torsion anchor moves with it, so the stored twist
        // is unchanged.
        let turns = (x[2] / std::f64::consts::TAU).round();
        let wrap = turns * std::f64::consts::TAU;
        held.anchor.theta_rad -= wrap;
        held.q = InHandPose::new(x[0], x[1], x[2] - wrap);
        held.forces = forces;
        held.stiffness = Some((k_shear, k_torsion));
        self.lag = Vector6::new(0.0, 0.0, 0.0, x[3], x[4], x[5]);
        self.deposit_ink();
        true
    }

    fn drop_tool(&mut self) {
        self.held = None;
        self.dropped = true;
        self.lag = Vector6::zeros();
        self.membranes.iter_mut().for_each(Membrane::reset);
    }

    fn deposit_ink(&mut self) {
        let x_world_grasp = self.x_world_grasp();
        let (Some(held), Some(surface)) = (self.held.as_mut(), self.surface.as_mut()) else {
            return;
        };
        let (ToolKind::Marker, Some(tip)) = (held.tool.kind, held.tool.marker) else {
            return;
        };
        let threshold = self.config.environment.ink_force_threshold_n;
        let tip_w = x_world_grasp * held.q.to_pose() * tip.tip_tool;
        let tip_s = surface.x_world_surface().inverse_transform_point(&tip_w);
        let touching = held.forces.env_normal_n > threshold && tip_s.z < 1e-3;
        if !touching {
            held.last_ink = None;
            return;
        }
        let p = Vector2::new(tip_s.x, tip_s.y);
        let a = held.last_ink.unwrap_or(p);
        let width = ink_width_m(
            tip.ink_width_m,
            held.forces.env_normal_n,
            self.config.environment.ink_nominal_force_n,
        );
        surface.ink.stroke(a, p, 0.5 * width);
        held.last_ink = Some(p);
    }

    /// The simulator's ground truth.
    pub fn ground_truth(&self) -> GroundTruth {
        let x_world_grasp = self.x_world_grasp();
        let contact = [self.membranes[0].stats(), self.membranes[1].stats()];
        let mut gt = GroundTruth {
            in_hand: None,
            x_world_tool: None,
            x_world_grasp,
            x_world_grasp_command: self.x_world_cmd,
            grip_n: [contact[0].grip_n, contact[1].grip_n],
            contact,
            env_force_world_n: Vector3::zeros(),
            env_contact_world: None,
            slip_translation: false,
            slip_rotation: false,
            env_sliding: false,
            dropped: self.dropped,
            converged: !self.last_action.failed,
            hand_env_force_world_n: Vector3::zeros(),
            last_action: self.last_action,
        };
        if let Some(h) = &self.held {
            gt.in_hand = Some(h.q);
            gt.x_world_tool = Some(x_world_grasp * h.q.to_pose());
            let f = &h.forces;
            gt.env_force_world_n =
                self.x_world_cmd.rotation * Vector3::new(0.0, f.env_c.x, f.env_c.y);
            if f.env_normal_n > 0.0 {
                gt.env_contact_world =
                    Some(self.x_world_cmd * Point3::new(0.0, f.env_point_c.x, f.env_point_c.y));
            }
            gt.hand_env_force_world_n =
                self.x_world_cmd.rotation * Vector3::new(0.0, f.hand_env_c.x, f.hand_env_c.y);
            gt.slip_translation = f.slip_translation;
            gt.slip_rotation = f.slip_rotation;
            gt.env_sliding = f.env_sliding;
        }
        gt
    }

    /// The noise-free wrench the hand exerts on the wrist, in the `ft_sensor` frame.
    pub fn true_wrench(&self) -> Wrench {
        let x_world_ft = self.x_world_grasp() * self.gripper.x_grasp_ft;
        let x_world_grasp = self.x_world_grasp();
        // The hand's weight (the config's mass) at the gripper URDF's centre of mass.
        let hand_w = Vector3::new(0.0, 0.0, -self.config.ft.hand_mass_kg * GRAVITY_M_PER_S2);
        let hand_com_w = x_world_grasp * Point3::from(self.gripper.hand_com_grasp_m);
        let mut force_w = hand_w;
        let mut torque_w = (hand_com_w.coords - x_world_ft.translation.vector).cross(&hand_w);
        if let Some(h) = &self.held {
            let f = &h.forces;
            let rot = self.x_world_cmd.rotation;
            let f_w = rot * Vector3::new(0.0, -f.membrane_c.x, -f.membrane_c.y);
            let p_w =
                self.x_world_cmd * Point3::new(0.0, f.membrane_point_c.x, f.membrane_point_c.y);
            let t_w = rot * Vector3::new(-f.membrane_torque_nm, 0.0, 0.0);
            force_w += f_w;
            torque_w += t_w + (p_w.coords - x_world_ft.translation.vector).cross(&f_w);
            // The surface pushing on the fingers: a force at the hand's origin plus its moment.
            let h_w = rot * Vector3::new(0.0, f.hand_env_c.x, f.hand_env_c.y);
            force_w += h_w;
            torque_w += rot * Vector3::new(f.hand_env_torque_nm, 0.0, 0.0)
                + (x_world_grasp.translation.vector - x_world_ft.translation.vector).cross(&h_w);
        }
        let r = x_world_ft.rotation.inverse();
        Wrench::new(r * force_w, r * torque_w)
    }

    /// One F/T sample: the true wrench plus the drifting bias and white noise, minus the bias
    /// captured by [`World::bias_ft`] or [`World::bias_ft_averaged`].
    ///
    /// The noise of a read is keyed on the world's state, not on a generator shared by every
    /// read: the `k`-th read of a sensor since the world last changed (an action, a move, a
    /// grasp or release, a reset) draws the same noise whoever reads and however many frames
    /// other sensors rendered meanwhile. So a process that reads the world at its own rate
    /// (the ROS 2 sim bridge publishes at 45 and 500 Hz) serves the episode a direct reader
    /// sees, sample for sample. The drift takes one random-walk step per change of state.
    pub fn read_ft(&mut self) -> WrenchSample {
        let ft = self.config.ft;
        let noise = per_axis(ft.force_noise_n, ft.torque_noise_nm);
        let mut rng = self.noise_rng(NoiseStream::Wrench);
        let mut v = self.true_wrench().to_vector6() + self.ft_drift - self.ft_bias;
        for (i, s) in noise.iter().enumerate() {
            let n: f64 = rng.sample(StandardNormal);
            v[i] += s * n;
        }
        self.ft_seq += 1;
        WrenchSample {
            frame_id: "ft_sensor".to_owned(),
            seq: self.ft_seq,
            stamp_sensor_ns: self.time_ns,
            stamp_host_ns: self.time_ns,
            wrench: Wrench::from_vector6(&v),
        }
    }

    /// Marks a change of the world's state: the sensors' read counts restart under a new
    /// noise key and the F/T drift takes one random-walk step.
    fn state_changed(&mut self) {
        self.epoch += 1;
        self.reads = [0; 4];
        let ft = self.config.ft;
        let scale = per_axis(ft.force_drift_n, ft.torque_drift_nm);
        let mut rng = self.noise_rng(NoiseStream::Drift);
        for (i, s) in scale.iter().enumerate() {
            let n: f64 = rng.sample(StandardNormal);
            self.ft_drift[i] += s * n;
        }
    }

    /// The generator of the next read of `stream`: keyed on the seed, the state's count of
    /// changes, the stream and the read's index since the last change.
    fn noise_rng(&mut self, stream: NoiseStream) -> ChaCha8Rng {
        let s = stream as usize;
        let k = self.reads[s];
        self.reads[s] += 1;
        let mut h = splitmix64(self.noise_seed);
        for word in [self.epoch, s as u64, k] {
            h = splitmix64(h ^ word);
        }
        ChaCha8Rng::seed_from_u64(h)
    }

    /// Zeroes the F/T sensor on the mean of its next `samples` reads (at least one), as a
    /// software bias does on a real sensor: the bias then carries that mean's noise, and
    /// the reads it takes count as reads of the current state.
    pub fn bias_ft_averaged(&mut self, samples: usize) {
        let n = samples.max(1);
        let mut sum = Vector6::zeros();
        for _ in 0..n {
            sum += self.read_ft().wrench.to_vector6();
        }
        self.ft_bias += sum / n as f64;
    }

    /// Zeroes the F/T sensor at the current load and drift.
    pub fn bias_ft(&mut self) {
        self.ft_bias = self.true_wrench().to_vector6() + self.ft_drift;
    }

    /// Renders one bubble's camera: noisy when `noisy`, else the exact deformed surface. The
    /// noise is keyed on the world's state and the read's index, as [`World::read_ft`]'s.
    pub fn render(&mut self, side: Side, noisy: bool) -> DepthFrame {
        let i = side.index();
        let depth = if noisy {
            let mut rng = self.noise_rng(NoiseStream::camera(side));
            self.renderers[i].render(&self.membranes[i], Some(&mut rng))
        } else {
            self.renderers[i].render::<ChaCha8Rng>(&self.membranes[i], None)
        };
        self.frame(side, depth)
    }

    /// Renders both cameras (left, right), noisy, in parallel; each frame is the one
    /// [`World::render`] of that side would give.
    pub fn render_both(&mut self) -> [DepthFrame; 2] {
        let mut rngs = Side::BOTH.map(|side| self.noise_rng(NoiseStream::camera(side)));
        let [ml, mr] = &self.membranes;
        let [rl, rr] = &self.renderers;
        let [gl, gr] = &mut rngs;
        let (dl, dr) = rayon::join(|| rl.render(ml, Some(gl)), || rr.render(mr, Some(gr)));
        [self.frame(Side::Left, dl), self.frame(Side::Right, dr)]
    }

    fn frame(&mut self, side: Side, depth: Vec<f32>) -> DepthFrame {
        let i = side.index();
        let info = &self.renderers[i].info;
        self.camera_seq[i] += 1;
        DepthFrame {
            frame_id: info.frame_id.clone(),
            seq: self.camera_seq[i],
            stamp_sensor_ns: self.time_ns,
            stamp_host_ns: self.time_ns,
            width: info.width,
            height: info.height,
            depth_m: depth,
            noise_m: None,
        }
    }
}

/// The width of the line a marker of nominal ink width `nominal_m` draws when its tip presses
/// with `force_n`: the nominal width up to `nominal_force_n`, then widening as the contact
/// patch of a compliant (felt) tip, `(force / nominal_force)^(1/3)` (Hertz), as the felt
/// splays. More force never stops the ink; too little (the threshold) does.
pub fn ink_width_m(nominal_m: f64, force_n: f64, nominal_force_n: f64) -> f64 {
    if nominal_force_n > 0.0 && force_n > nominal_force_n {
        nominal_m * (force_n / nominal_force_n).cbrt()
    } else {
        nominal_m
    }
}

/// Sets a membrane's obstacle from the tool posed at `x_fp_tool` in the footprint frame:
/// for each node, the lowest point of the tool on the vertical line above it.
pub fn set_obstacle(m: &mut Membrane, tool: &ToolModel, x_fp_tool: &Pose3) {
    let start_z = -0.01;
    let dir = Vector3::z();
    // Nodes outside every shape's footprint-frame AABB cannot be under the tool.
    let boxes: Vec<_> = tool
        .shapes
        .iter()
        .map(|s| s.shape.compute_aabb(&(x_fp_tool * s.x_tool_shape)))
        .collect();
    let grid = &m.grid;
    for &k in &grid.interior {
        let (x, y) = grid.node_xy(k);
        let hit = boxes
            .iter()
            .any(|b| x >= b.mins.x && x <= b.maxs.x && y >= b.mins.y && y <= b.maxs.y)
            .then(|| ray_entry(tool, x_fp_tool, &Point3::new(x, y, start_z), &dir, 0.2))
            .flatten();
        m.obstacle_m[k] = match hit {
            Some(t) => grid.rest_height_m[k] - (start_z + t),
            None => f64::NAN,
        };
    }
}
