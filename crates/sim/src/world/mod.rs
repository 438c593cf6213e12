//! The simulated world: gripper, two membranes, the grasped tool, an environment surface, the
//! impedance robot and the sensors' noise. [`crate::backend`] wraps it in the sensor traits.
//!
//! - this module: the world's state, set-up (grasp, place, press, release) and ground truth;
//! - `substep`: actions and moves in substeps, each one an equilibrium solve;
//! - `sensors`: the wrist F/T sensor and the ToF cameras, with their keyed noise.

mod sensors;
mod substep;

#[doc(no_inline)]
pub use crate::ink::{InkMask, ink_width_m};
pub use substep::{ActionReport, MAX_SPLITS, MOVE_SUBSTEP_FACTOR, SolverCounters};

use crate::config::SimConfig;
use crate::error::{Error, Result};
use crate::geometry::{ray_entry, support_tool};
use crate::mechanics::{EnvAnchor, Forces, GraspAnchor, rot2};
use crate::membrane::{ContactStats, Membrane};
use crate::render::MembraneRenderer;
use crate::surface::InkedSurface;
use membrane_core::InHandPose;
use membrane_core::Side;
use membrane_core::math::{Point3, Pose3, Vector3, planar_pose};
use membrane_core::robot_model::action_for_motion;
use membrane_core::{CameraInfo, GripperAction};
use membrane_scene::{GripperModel, ToolKind, ToolModel};
use nalgebra::{Vector2, Vector6};

/// How closely the two bubbles' obstacles and deflections must mirror each other for one
/// membrane solve to serve both, metres (rounding of the ray casts, far below the solver's
/// tolerance).
pub const MIRROR_TOLERANCE_M: f64 = 1e-12;

/// Standard gravity, m/s^2 (the core's, which the F/T compensation uses too).
pub use membrane_core::GRAVITY_M_PER_S2;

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
    /// The mechanics' own state beyond the pose: what no sensor reads directly; `None` when
    /// no tool is held.
    pub hidden: Option<HiddenState>,
}

/// The in-hand mechanics' state that the pose does not give: the grasp's elasto-plastic
/// anchor and stiffness and the environment contact's stick spring (issue 26's trace of what
/// decides an action's turn; `docs/simulator.md`, "What the world's state is").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HiddenState {
    /// The tool-frame point `(y, z)` the membranes stick to, metres.
    pub anchor_tool_m: [f64; 2],
    /// The tool angle at which the torsional spring is relaxed, radians (the same turn as
    /// the in-hand angle).
    pub anchor_theta_rad: f64,
    /// The grasp's (shear N/m, torsion N m/rad) stiffness of the last accepted substep;
    /// `None` before the first.
    pub grasp_stiffness: Option<[f64; 2]>,
    /// The environment contact's elastic tangential displacement, metres.
    pub env_elastic_m: f64,
    /// The membranes' shear force on the tool `(y, z)` in the measured grasp frame (the
    /// frame of [`GroundTruth::in_hand`]), N, and their torque about the grasp axis, N m.
    /// The return mapping keeps the anchors where these are the elastic forces: `-k_s e`,
    /// with `e` the anchor point's place in the grasp frame, and `-k_r (theta - theta_a)`.
    pub membrane_force_g: [f64; 3],
}

/// Everything about the grasped tool.
#[derive(Debug, Clone)]
struct Held {
    tool: ToolModel,
    /// The tool with only the convex-hull vertices of its sampled points: the same support
    /// points ([`crate::geometry::support_point`]) for a fraction of the work.
    support_tool: ToolModel,
    q: InHandPose,
    anchor: GraspAnchor,
    env: EnvAnchor,
    forces: Forces,
    last_ink: Option<Vector2<f64>>,
    /// The grasp's (shear, torsion) stiffness of the last accepted substep.
    stiffness: Option<(f64, f64)>,
}

/// The simulated world.
#[derive(Debug, Clone)]
pub struct World {
    config: SimConfig,
    gripper: GripperModel,
    membranes: [Membrane; 2],
    renderers: [MembraneRenderer; 2],
    surface: Option<InkedSurface>,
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
            surface.ink.clear();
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
    pub fn set_surface(&mut self, surface: Option<InkedSurface>) {
        self.state_changed();
        self.surface = surface;
    }

    /// The environment surface and its ink.
    pub fn surface(&self) -> Option<&InkedSurface> {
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
            hidden: None,
        };
        if let Some(h) = &self.held {
            gt.hidden = Some(HiddenState {
                anchor_tool_m: [h.anchor.material_tool.x, h.anchor.material_tool.y],
                anchor_theta_rad: h.anchor.theta_rad,
                grasp_stiffness: h.stiffness.map(|(s, r)| [s, r]),
                env_elastic_m: h.env.elastic_m,
                membrane_force_g: {
                    let f_g = rot2(-self.lag[5], h.forces.membrane_c);
                    [f_g.x, f_g.y, h.forces.membrane_torque_nm]
                },
            });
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
