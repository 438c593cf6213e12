//! Actions and set-up moves in substeps: each substep is one equilibrium solve of the in-hand
//! mechanics ([`crate::mechanics`]) at the commanded pose and width, halved when it finds none.

use super::World;
use crate::error::{Error, Result};
use crate::geometry::support_point;
use crate::mechanics::{EnvAnchor, PlaneInC, SOLVER_TOLERANCE_N, SubstepProblem, rot2};
use membrane_core::GRAVITY_M_PER_S2;
use membrane_core::GripperAction;
use membrane_core::InHandPose;
use membrane_core::math::{Point3, Pose3, Vector3, planar_from_pose};
use membrane_core::robot_model::grasp_motion;
use nalgebra::{Vector2, Vector6};

/// How often a substep without an equilibrium is halved (continuation in the load) before the
/// action is stopped at the last equilibrium and reported as failed.
pub const MAX_SPLITS: usize = 3;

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
    /// Solves whose equilibrium a restart of the search found
    /// ([`crate::mechanics::SubstepProblem::solve_restarting`]).
    pub restarts: usize,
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
    /// The force of the environment on the hand and the tool rose above the force limit of
    /// [`World::execute_within`]: the action stopped where it reached the limit.
    pub force_limited: bool,
    /// The largest force of the environment on the hand and the tool
    /// ([`World::environment_force_n`]) over the equilibria the action settled through, N (a
    /// substep that crossed the limit was retracted and is not among them).
    pub peak_force_n: f64,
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
    /// Solves whose equilibrium a restart of the search found.
    pub restarts: u64,
}

/// How many times an action's substep cap (`max_substeps`) a [`World::move_to`] may take.
pub const MOVE_SUBSTEP_FACTOR: f64 = 50.0;

impl World {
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
    /// the grasp axis), the width goes to `grasp_width_m`. No force limit
    /// ([`World::execute_within`] has one).
    ///
    /// Rejects a non-finite or out-of-range action ([`World::validate_action`]) with an error
    /// and leaves the world as it was. Every substep ends in an equilibrium; one that has none
    /// stops the action (see [`ActionReport`]).
    pub fn execute(&mut self, action: GripperAction) -> Result<ActionReport> {
        self.execute_within(action, f64::INFINITY)
    }

    /// [`World::execute`] under a force limit, as a robot's force guard enforces it: when a
    /// substep raises the force of the environment on the hand and the tool
    /// ([`World::environment_force_n`]) above `max_force_n`, the command goes back along the
    /// action's path to where the force reached the limit (linearly interpolated between the
    /// two substeps; the substep's start if the force is still above there) and the action
    /// stops, reported as [`ActionReport::force_limited`]. A motion that lowers a force
    /// already above the limit goes on.
    pub fn execute_within(
        &mut self,
        action: GripperAction,
        max_force_n: f64,
    ) -> Result<ActionReport> {
        let n = self.validate_action(&action)?;
        self.state_changed();
        let start = self.x_world_cmd;
        let w0 = self.width_m;
        let dw = action.grasp_width_m - w0;
        let at = |s: f64| {
            (
                start
                    * grasp_motion(
                        &start,
                        s * action.dy_m,
                        s * action.dz_m,
                        s * action.dphi_rad,
                    ),
                w0 + s * dw,
            )
        };
        let report = self.run_substeps(n, at, max_force_n);
        Ok(report)
    }

    /// The substeps `1..=n` of a motion whose command at fraction `s` of the way is `at(s)`,
    /// under the force limit `max_force_n` ([`World::execute_within`]); then the final solve.
    fn run_substeps(
        &mut self,
        n: usize,
        at: impl Fn(f64) -> (Pose3, f64),
        max_force_n: f64,
    ) -> ActionReport {
        let mut report = ActionReport {
            completed_fraction: 1.0,
            ..ActionReport::default()
        };
        let (mut from, mut w_from) = (self.x_world_cmd, self.width_m);
        let mut f_from = self.environment_force_n();
        report.peak_force_n = f_from;
        for i in 1..=n {
            let s = i as f64 / n as f64;
            let (cmd, w) = at(s);
            if !self.substep_split(from, cmd, w_from, w, 0, &mut report) {
                report.failed = true;
                report.completed_fraction = (i - 1) as f64 / n as f64;
                self.counters.failed_actions += 1;
                break;
            }
            let f = self.environment_force_n();
            if f > max_force_n && f > f_from {
                // Back to where the force reached the limit, on the motion's own path.
                let t = ((max_force_n - f_from) / (f - f_from)).clamp(0.0, 1.0);
                let s_back = (i as f64 - 1.0 + t) / n as f64;
                let (back, w_back) = at(s_back);
                let mut f_end = f;
                if self.substep_split(cmd, back, w, w_back, 0, &mut report) {
                    f_end = self.environment_force_n();
                    if f_end > max_force_n
                        && t > 0.0
                        && self.substep_split(back, from, w_back, w_from, 0, &mut report)
                    {
                        f_end = self.environment_force_n();
                    }
                }
                report.force_limited = true;
                report.completed_fraction = s_back;
                report.peak_force_n = report.peak_force_n.max(f_end.min(f));
                break;
            }
            report.peak_force_n = report.peak_force_n.max(f);
            from = cmd;
            w_from = w;
            f_from = f;
        }
        // Final solve at the settled pose, for rendering. The last substep's equilibrium may
        // have carried the tool out of the membranes (pushed along its axis through the
        // grasp): with no grip left it is not held.
        self.settle_membranes();
        report.dropped = self.dropped && self.held.is_none();
        self.last_action = report;
        report
    }

    /// The norm of the force the environment (the surface) exerts on the held tool and on the
    /// hand, N: what a wrist sensor biased with the tool held in free air reads, without its
    /// noise, drift and the hand's turn. Zero with nothing held.
    pub fn environment_force_n(&self) -> f64 {
        self.held.as_ref().map_or(0.0, |h| {
            let f = &h.forces;
            (f.env_c + f.hand_env_c).norm()
        })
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
        self.move_to_within(x_world_grasp, f64::INFINITY)
    }

    /// [`World::move_to`] under the force limit `max_force_n`, as [`World::execute_within`]
    /// enforces it.
    pub fn move_to_within(
        &mut self,
        x_world_grasp: Pose3,
        max_force_n: f64,
    ) -> Result<ActionReport> {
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
        Ok(self.run_substeps(n, |s| (start.lerp_slerp(&x_world_grasp, s), w), max_force_n))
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
        // Continuation first (the caller halves a substep without an equilibrium); the
        // restarts only where the last halving found none.
        let sol = if last {
            problem.solve_restarting(x0, SOLVER_TOLERANCE_N)
        } else {
            problem.solve(x0, SOLVER_TOLERANCE_N)
        };
        let x = sol.x;
        self.counters.solves += 1;
        report.solves += 1;
        if sol.energy_descent {
            self.counters.energy_descents += 1;
            report.energy_descents += 1;
        }
        if sol.restarted {
            self.counters.restarts += 1;
            report.restarts += 1;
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
}
