//! Quasi-static planar mechanics of the grasped tool: elasto-plastic grasp, environment contact
//! with stick/slide, gravity and the robot's Cartesian impedance, solved by damped Newton.
//!
//! Everything is expressed in the *commanded* grasp frame `C`'s y-z plane. Unknowns are the
//! tool's in-hand pose `q = (y, z, theta)` (in the actual grasp frame `G`) and the impedance lag
//! `delta = (dy, dz, dphi)` of `G` in `C`. Equations: force and torque balance on the tool
//! (membrane + environment + gravity) and on the hand (membrane reaction + impedance).
//! Slip enters as a return mapping: trial elastic forces are clipped to their Coulomb limits.
//!
//! The balance equations are the stationarity conditions of an incremental potential
//! ([`SubstepProblem::energy`]): elastic grasp springs whose energy grows linearly beyond the
//! friction limit (the work of sliding), penalty contacts, gravity and the impedance springs.
//! [`SubstepProblem::solve`] first runs Levenberg-Marquardt on the balance residual from the
//! last state; when that does not converge (a snap-through: the tool tips over in the hand, a
//! contact opens or closes), it descends the potential with a line-searched modified Newton
//! method (which follows the physical path of a quasi-static snap to the next stable
//! equilibrium, friction dissipating on the way) and polishes the result on the residual.
//! A point is only ever returned as converged when its balance residual is below the tolerance.

use crate::geometry::support_point;
use membrane_core::math::{Pose3, Vector3};
use membrane_scene::ToolModel;
use nalgebra::{Matrix6, Vector2, Vector6};

/// Rotates a y-z vector by `theta` about x.
pub fn rot2(theta: f64, v: Vector2<f64>) -> Vector2<f64> {
    let (s, c) = theta.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Planar cross product (torque about +x of force `f` at `r`).
pub fn cross2(r: Vector2<f64>, f: Vector2<f64>) -> f64 {
    r.x * f.y - r.y * f.x
}

/// A 3D pose from a planar one.
pub fn pose_of(p: Vector2<f64>, theta: f64) -> Pose3 {
    membrane_core::math::planar_pose(p.x, p.y, theta)
}

/// The grasp's elasto-plastic state: where the membranes hold the tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspAnchor {
    /// The tool-frame point (y, z) the membranes stick to.
    pub material_tool: Vector2<f64>,
    /// Tool angle at which the torsional spring is relaxed, radians.
    pub theta_rad: f64,
}

/// The environment contact's stick state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EnvAnchor {
    /// Elastic tangential displacement carried over from earlier substeps, metres.
    pub elastic_m: f64,
    /// The tool's pose at the end of the last substep, world frame: sliding is the motion of
    /// the material point now at the contact since then (so rolling and rocking do not count).
    pub tool_start_world: Pose3,
    /// Whether there was contact at the end of the last substep.
    pub in_contact: bool,
}

/// A planar environment surface seen from the commanded grasp frame.
#[derive(Debug, Clone, Copy)]
pub struct PlaneInC {
    /// A point of the plane (y, z).
    pub point: Vector2<f64>,
    /// Unit normal out of the surface (y, z).
    pub normal: Vector2<f64>,
    /// The plane's full 3D normal in C, for support queries.
    pub normal3: Vector3,
}

/// Inputs of one substep's equilibrium solve.
#[derive(Debug, Clone)]
pub struct SubstepProblem<'a> {
    /// The tool.
    pub tool: &'a ToolModel,
    /// Total grip force of both membranes, N.
    pub grip_n: f64,
    /// Torsional friction radius, metres.
    pub r_eff_m: f64,
    /// Membrane friction coefficient.
    pub mu_membrane: f64,
    /// Environment friction coefficient.
    pub mu_env: f64,
    /// Shear stiffness, N/m.
    pub k_shear: f64,
    /// Torsional stiffness, N m/rad.
    pub k_torsion: f64,
    /// Impedance stiffness (y N/m, z N/m, phi N m/rad).
    pub k_robot: [f64; 3],
    /// Environment penalty stiffness (normal, tangential), N/m.
    pub k_env: [f64; 2],
    /// Gravity on the tool in C (y, z), N (mass times g).
    pub weight_c: Vector2<f64>,
    /// The environment, if any.
    pub plane: Option<PlaneInC>,
    /// The previous grasp anchor.
    pub anchor: GraspAnchor,
    /// The previous environment anchor in C at this substep: the tool's start position and
    /// angle, and the carried elastic displacement.
    pub env_start_c: Option<(Vector2<f64>, f64, f64)>,
    /// Points of the hand (finger plates and fingertips) in the grasp plane of G (y, z): they
    /// meet the environment with the same penalty stiffness, and the force goes to the hand.
    pub hand_points_g: &'a [Vector2<f64>],
    /// The environment contact of the last equilibrium, if there was one: the normal force
    /// and the tool-frame material point at its centre of pressure. It seeds the friction lag
    /// of the energy descent ([`FrictionLag`]).
    pub env_last: Option<(f64, Vector2<f64>)>,
}

/// The environment friction frozen for one round of the energy descent (lagged Coulomb, as
/// in incremental-potential contact): the friction limit `mu_env N` and the tool-frame
/// material point that carries the friction force, both taken at the round's start.
///
/// The friction term of [`SubstepProblem::energy`] follows that material point whether or not
/// it touches the surface at the evaluated pose, so the energy stays smooth where the contact
/// opens or where the centre of pressure moves between support points; the rounds update
/// the lag until the limit and the point agree with the solution, and only the balance
/// residual (with the current normal force and centre of pressure) accepts a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionLag {
    /// The friction limit, N.
    pub cap_n: f64,
    /// The tool-frame point (y, z) the friction force acts on; `None`: no friction term.
    pub material_tool: Option<Vector2<f64>>,
}

/// The largest balance residual accepted as equilibrium, N (torques divided by [`LEVER_M`]).
pub const SOLVER_TOLERANCE_N: f64 = 1e-6;

/// The result of one substep's equilibrium solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// The unknowns `[q_y, q_z, q_theta, d_y, d_z, d_phi]` at the best point found.
    pub x: Vector6<f64>,
    /// Norm of the balance residual there, N.
    pub residual_n: f64,
    /// Whether the residual is below the tolerance.
    pub converged: bool,
    /// Whether the energy descent was needed (the residual Newton alone did not converge).
    pub energy_descent: bool,
    /// Whether the root was found by a restart of the search
    /// ([`SubstepProblem::solve_restarting`]).
    pub restarted: bool,
}

/// Forces found at an evaluation point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Forces {
    /// Membrane force on the tool, in C (y, z), N.
    pub membrane_c: Vector2<f64>,
    /// Where it acts (the held material point), in C.
    pub membrane_point_c: Vector2<f64>,
    /// Membrane torque on the tool about x, N m.
    pub membrane_torque_nm: f64,
    /// Environment force on the tool, in C (y, z), N.
    pub env_c: Vector2<f64>,
    /// Environment normal force magnitude, N.
    pub env_normal_n: f64,
    /// Centre of pressure of the environment contact, in C.
    pub env_point_c: Vector2<f64>,
    /// Trial tangential displacement at the environment this substep, metres.
    pub env_slide_m: f64,
    /// Whether the translational grasp limit is active.
    pub slip_translation: bool,
    /// Whether the torsional grasp limit is active.
    pub slip_rotation: bool,
    /// Whether the environment contact slides.
    pub env_sliding: bool,
    /// The tool point at the contact, tool frame (y, z).
    pub env_material_tool: Vector2<f64>,
    /// Force of the environment on the hand (fingers, plates), in C (y, z), N.
    pub hand_env_c: Vector2<f64>,
    /// Torque of that force about the hand's origin (the grasp frame G's origin), N m.
    pub hand_env_torque_nm: f64,
}

/// Reference lever arm that scales torques into forces in the residual, metres.
pub const LEVER_M: f64 = 0.05;

impl SubstepProblem<'_> {
    /// Tool pose in C for unknowns `x = [q_y, q_z, q_theta, d_y, d_z, d_phi]`.
    pub fn tool_in_c(x: &Vector6<f64>) -> (Vector2<f64>, f64) {
        let d = Vector2::new(x[3], x[4]);
        (d + rot2(x[5], Vector2::new(x[0], x[1])), x[5] + x[2])
    }

    /// Evaluates all forces at `x`.
    pub fn forces(&self, x: &Vector6<f64>) -> Forces {
        let mut out = Forces::default();
        let (p_c, th_c) = Self::tool_in_c(x);
        let q_p = Vector2::new(x[0], x[1]);
        let q_th = x[2];
        let d_p = Vector2::new(x[3], x[4]);
        let d_phi = x[5];
        // Membrane: material point vs the patch centre (the grasp origin).
        let m_g = q_p + rot2(q_th, self.anchor.material_tool);
        let mut f_g = -self.k_shear * m_g;
        let cap_t = self.mu_membrane * self.grip_n;
        if f_g.norm() > cap_t {
            f_g *= cap_t / f_g.norm();
            out.slip_translation = true;
        }
        let mut tau = -self.k_torsion * (q_th - self.anchor.theta_rad);
        let cap_r = self.mu_membrane * self.grip_n * self.r_eff_m;
        if tau.abs() > cap_r {
            tau = cap_r * tau.signum();
            out.slip_rotation = true;
        }
        out.membrane_c = rot2(d_phi, f_g);
        out.membrane_point_c = d_p + rot2(d_phi, m_g);
        out.membrane_torque_nm = tau;
        // Environment.
        if let Some(plane) = &self.plane {
            let pose = pose_of(p_c, th_c);
            let n = plane.normal;
            let eps = 3.0f64.to_radians();
            let mut total_n = 0.0;
            let mut cop = Vector2::zeros();
            for s in [-eps, eps] {
                let dir2 = rot2(s, -n);
                let dir = Vector3::new(0.0, dir2.x, dir2.y);
                let p = support_point(self.tool, &pose, &dir);
                let p2 = Vector2::new(p.y, p.z);
                let gap = n.dot(&(p2 - plane.point));
                if gap < 0.0 {
                    let f = 0.5 * self.k_env[0] * (-gap);
                    total_n += f;
                    cop += f * p2;
                }
            }
            if total_n > 0.0 {
                cop /= total_n;
                let t = Vector2::new(-n.y, n.x);
                let mut f_t = 0.0;
                if let Some((p_start, th_start, elastic)) = self.env_start_c {
                    let m_now = rot2(-th_c, cop - p_c);
                    let was = p_start + rot2(th_start, m_now);
                    let slide = t.dot(&(cop - was));
                    out.env_slide_m = slide;
                    f_t = -self.k_env[1] * (elastic + slide);
                }
                let cap = self.mu_env * total_n;
                if f_t.abs() > cap {
                    out.env_sliding = true;
                }
                f_t = smooth_clip(f_t, cap);
                out.env_normal_n = total_n;
                out.env_c = total_n * n + f_t * t;
                out.env_point_c = cop;
                out.env_material_tool = rot2(-th_c, cop - p_c);
            }
            for p_g in self.hand_points_g {
                let arm = rot2(d_phi, *p_g);
                let gap = n.dot(&(d_p + arm - plane.point));
                if gap < 0.0 {
                    let f = self.k_env[0] * (-gap) * n;
                    out.hand_env_c += f;
                    out.hand_env_torque_nm += cross2(arm, f);
                }
            }
        }
        out
    }

    /// The incremental potential at `x` whose stationary points are the balance equations'
    /// roots, with the environment's friction lagged (`lag`: its limit and the material point
    /// it acts on frozen; the caller updates them from the solution and re-solves).
    ///
    /// Terms: the grasp's shear and torsion springs (quadratic up to the friction limit, then
    /// linear: the work of sliding), the environment's penalty normal force and its smooth
    /// stick spring, the hand's penalty contacts, gravity and the impedance springs.
    pub fn energy(&self, x: &Vector6<f64>, lag: &FrictionLag) -> f64 {
        let (p_c, th_c) = Self::tool_in_c(x);
        let q_p = Vector2::new(x[0], x[1]);
        let q_th = x[2];
        let d_p = Vector2::new(x[3], x[4]);
        let d_phi = x[5];
        let m_g = q_p + rot2(q_th, self.anchor.material_tool);
        let cap_t = self.mu_membrane * self.grip_n;
        let cap_r = cap_t * self.r_eff_m;
        let mut e = huber(m_g.norm(), self.k_shear, cap_t)
            + huber((q_th - self.anchor.theta_rad).abs(), self.k_torsion, cap_r);
        e += 0.5
            * (self.k_robot[0] * x[3] * x[3]
                + self.k_robot[1] * x[4] * x[4]
                + self.k_robot[2] * d_phi * d_phi);
        let com = p_c
            + rot2(
                th_c,
                Vector2::new(self.tool.com_tool.y, self.tool.com_tool.z),
            );
        e -= self.weight_c.dot(&com);
        if let Some(plane) = &self.plane {
            let pose = pose_of(p_c, th_c);
            let n = plane.normal;
            let eps = 3.0f64.to_radians();
            for s in [-eps, eps] {
                let dir2 = rot2(s, -n);
                let dir = Vector3::new(0.0, dir2.x, dir2.y);
                let p = support_point(self.tool, &pose, &dir);
                let p2 = Vector2::new(p.y, p.z);
                let gap = n.dot(&(p2 - plane.point));
                if gap < 0.0 {
                    e += 0.25 * self.k_env[0] * gap * gap;
                }
            }
            if let (Some(m), Some((p_start, th_start, elastic))) =
                (lag.material_tool, self.env_start_c)
            {
                // The lagged material point, wherever it is now (in contact or not).
                let t = Vector2::new(-n.y, n.x);
                let now = p_c + rot2(th_c, m);
                let was = p_start + rot2(th_start, m);
                let v = elastic + t.dot(&(now - was));
                let k = self.k_env[1];
                e += smooth_clip_energy(k * v, lag.cap_n) / k;
            }
            for p_g in self.hand_points_g {
                let gap = n.dot(&(d_p + rot2(d_phi, *p_g) - plane.point));
                if gap < 0.0 {
                    e += 0.5 * self.k_env[0] * gap * gap;
                }
            }
        }
        e
    }

    /// The balance residual at `x` (forces in N, torques divided by [`LEVER_M`]).
    pub fn residual(&self, x: &Vector6<f64>) -> Vector6<f64> {
        let f = self.forces(x);
        let (p_c, th_c) = Self::tool_in_c(x);
        let com = p_c
            + rot2(
                th_c,
                Vector2::new(self.tool.com_tool.y, self.tool.com_tool.z),
            );
        let d_p = Vector2::new(x[3], x[4]);
        let tool_f = f.membrane_c + f.env_c + self.weight_c;
        let tool_t = cross2(f.membrane_point_c, f.membrane_c)
            + f.membrane_torque_nm
            + cross2(f.env_point_c, f.env_c)
            + cross2(com, self.weight_c);
        let hand_f = -f.membrane_c - Vector2::new(self.k_robot[0] * x[3], self.k_robot[1] * x[4])
            + f.hand_env_c;
        let hand_t = cross2(f.membrane_point_c - d_p, -f.membrane_c) - f.membrane_torque_nm
            + f.hand_env_torque_nm
            - self.k_robot[2] * x[5];
        Vector6::new(
            tool_f.x,
            tool_f.y,
            tool_t / LEVER_M,
            hand_f.x,
            hand_f.y,
            hand_t / LEVER_M,
        )
    }

    /// [`Self::solve`], and where that finds no root, the search restarts
    /// ([`Solution::restarted`]): first a longer Levenberg-Marquardt from the best point, then
    /// from the best point turned in the direction of the tool's unbalanced torque by
    /// [`SNAP_TURNS_DEG`] (a sliding corner whose torque balance has passed a fold: the tool
    /// snaps round to the next equilibrium, as a held tool pushed past it does), then from the
    /// best point turned the other way by [`COUNTER_TURNS_RAD`] and shifted by [`SHIFTS_M`] (a
    /// root on a kink of the residual, where a contact just opens or closes, that the one-sided
    /// Jacobians step over). The first start that converges
    /// is kept; the order is fixed, so the result is deterministic. The world calls it only
    /// where halving the substep has not helped (the last split).
    pub fn solve_restarting(&self, x0: Vector6<f64>, tol_n: f64) -> Solution {
        let first = self.solve(x0, tol_n);
        if first.converged {
            return first;
        }
        let restarted = |s: Solution| Solution {
            restarted: true,
            energy_descent: true,
            ..s
        };
        let (x, ok) = self.newton_residual(first.x, tol_n, POLISH_ITERATIONS);
        if ok {
            return restarted(self.solution(x, tol_n, true));
        }
        let torque_sign = if self.residual(&first.x)[2] >= 0.0 {
            1.0
        } else {
            -1.0
        };
        let snaps = SNAP_TURNS_DEG
            .iter()
            .map(|deg| (2, torque_sign * deg.to_radians()));
        let counter_turns = COUNTER_TURNS_RAD.iter().map(|&d| (2, -torque_sign * d));
        for (i, d) in snaps.chain(counter_turns).chain(SHIFTS_M) {
            let mut y = first.x;
            y[i] += d;
            let s = self.solve(y, tol_n);
            if s.converged {
                return restarted(s);
            }
        }
        first
    }

    /// Finds the equilibrium from `x0`: Levenberg-Marquardt on the residual; when that stalls,
    /// a descent of [`Self::energy`] (lagged friction limit, updated between rounds) followed
    /// by Levenberg-Marquardt again from the descent's end. Converged only when the residual
    /// is below `tol_n`.
    pub fn solve(&self, x0: Vector6<f64>, tol_n: f64) -> Solution {
        let (x, ok) = self.newton_residual(x0, tol_n, 30);
        if ok {
            return self.solution(x, tol_n, false);
        }
        let mut best = self.solution(x, tol_n, true);
        let mut y = x0;
        // The first lag from the last equilibrium's contact: the start point `x0` has the
        // hand already moved, so its penetration (and normal force) is not the contact's.
        let mut lag = match self.env_last {
            Some((normal_n, m)) if self.env_start_c.is_some() => FrictionLag {
                cap_n: self.mu_env * normal_n,
                material_tool: Some(m),
            },
            _ => self.friction_lag(&y, None),
        };
        for _ in 0..LAG_ROUNDS {
            y = self.descend_energy(y, &lag, tol_n, 60);
            let (z, ok) = self.newton_residual(y, tol_n, 30);
            let sol = self.solution(z, tol_n, true);
            if ok {
                return sol;
            }
            if sol.residual_n < best.residual_n {
                best = sol;
            }
            lag = self.friction_lag(&y, lag.material_tool);
            y = z;
        }
        best
    }

    /// The friction lag at `x`: the limit `mu_env N` and the material point at the centre of
    /// pressure there; where there is no contact, the limit is zero and the point `previous`.
    pub fn friction_lag(&self, x: &Vector6<f64>, previous: Option<Vector2<f64>>) -> FrictionLag {
        let f = self.forces(x);
        if f.env_normal_n > 0.0 {
            FrictionLag {
                cap_n: self.mu_env * f.env_normal_n,
                material_tool: Some(f.env_material_tool),
            }
        } else {
            FrictionLag {
                cap_n: 0.0,
                material_tool: previous,
            }
        }
    }

    fn solution(&self, x: Vector6<f64>, tol_n: f64, energy_descent: bool) -> Solution {
        let residual_n = self.residual(&x).norm();
        Solution {
            x,
            residual_n,
            converged: residual_n < tol_n,
            energy_descent,
            restarted: false,
        }
    }

    /// Gradient of [`Self::energy`] by central differences.
    fn energy_gradient(&self, x: &Vector6<f64>, lag: &FrictionLag) -> Vector6<f64> {
        let mut g = Vector6::zeros();
        for i in 0..6 {
            let h = FD_GRADIENT_STEP[i];
            let mut a = *x;
            let mut b = *x;
            a[i] += h;
            b[i] -= h;
            g[i] = (self.energy(&a, lag) - self.energy(&b, lag)) / (2.0 * h);
        }
        g
    }

    /// Hessian of [`Self::energy`] at `x` (where the energy is `e`) by second differences of
    /// the energy itself: 72 evaluations, half of what differencing the gradient takes.
    fn energy_hessian(&self, x: &Vector6<f64>, e: f64, lag: &FrictionLag) -> Matrix6<f64> {
        let h = FD_HESSIAN_STEP;
        let at = |i: usize, si: f64, j: usize, sj: f64| {
            let mut y = *x;
            y[i] += si * h[i];
            y[j] += sj * h[j];
            self.energy(&y, lag)
        };
        let mut hess = Matrix6::zeros();
        for i in 0..6 {
            let mut yp = *x;
            yp[i] += h[i];
            let mut ym = *x;
            ym[i] -= h[i];
            hess[(i, i)] =
                (self.energy(&yp, lag) - 2.0 * e + self.energy(&ym, lag)) / (h[i] * h[i]);
            for j in 0..i {
                let v = (at(i, 1.0, j, 1.0) - at(i, 1.0, j, -1.0) - at(i, -1.0, j, 1.0)
                    + at(i, -1.0, j, -1.0))
                    / (4.0 * h[i] * h[j]);
                hess[(i, j)] = v;
                hess[(j, i)] = v;
            }
        }
        hess
    }

    /// Minimises [`Self::energy`] (friction lagged at `lag`) from `x0` with a modified Newton
    /// method: a finite-difference Hessian, shifted until positive definite (an unstable
    /// branch is left along its descent directions), each step capped at 2 mm and 0.05 rad and
    /// backtracked until the energy decreases (Armijo). Stops when the residual is below
    /// `tol_n`, the step vanishes, or after `max_iter` steps.
    fn descend_energy(
        &self,
        x0: Vector6<f64>,
        lag: &FrictionLag,
        tol_n: f64,
        max_iter: usize,
    ) -> Vector6<f64> {
        let limits = [0.002, 0.002, 0.05, 0.002, 0.002, 0.05];
        let mut x = x0;
        let mut e = self.energy(&x, lag);
        for _ in 0..max_iter {
            if self.residual(&x).norm() < tol_n {
                break;
            }
            let g = self.energy_gradient(&x, lag);
            let hess = self.energy_hessian(&x, e, lag);
            let scale: Vector6<f64> = Vector6::from_fn(|i, _| hess[(i, i)].abs().max(1e-9));
            let mut shift = 0.0;
            let mut dir = None;
            for _ in 0..40 {
                let mut a = hess;
                for i in 0..6 {
                    a[(i, i)] += shift * scale[i];
                }
                if let Some(ch) = a.cholesky() {
                    dir = Some(-ch.solve(&g));
                    break;
                }
                shift = (shift * 4.0).max(1e-6);
            }
            let Some(mut d) = dir else { break };
            let mut s: f64 = 1.0;
            for i in 0..6 {
                if d[i].abs() > limits[i] {
                    s = s.min(limits[i] / d[i].abs());
                }
            }
            d *= s;
            let slope = g.dot(&d);
            // A NaN slope stops the descent too.
            if slope.is_nan() || slope >= 0.0 {
                break;
            }
            let mut t = 1.0;
            let mut moved = false;
            for _ in 0..30 {
                let xt = x + d * t;
                let et = self.energy(&xt, lag);
                if et.is_finite() && et <= e + 1e-4 * t * slope {
                    x = xt;
                    e = et;
                    moved = true;
                    break;
                }
                t *= 0.5;
            }
            if !moved || (d * t).amax() < 1e-12 {
                break;
            }
        }
        x
    }

    /// Levenberg-Marquardt on the residual from `x0` (a plain Newton step first, more damping
    /// when it fails); returns the best point found and whether its residual is below `tol_n`.
    pub fn newton_residual(
        &self,
        x0: Vector6<f64>,
        tol_n: f64,
        max_iter: usize,
    ) -> (Vector6<f64>, bool) {
        let mut x = x0;
        let mut r = self.residual(&x);
        let mut rn = r.norm();
        let steps = [1e-8, 1e-8, 1e-7, 1e-8, 1e-8, 1e-7];
        let limits = [0.002, 0.002, 0.05, 0.002, 0.002, 0.05];
        let mut lambda = 0.0;
        for _ in 0..max_iter {
            if rn < tol_n {
                return (x, true);
            }
            let mut jac = Matrix6::zeros();
            for i in 0..6 {
                let mut xp = x;
                xp[i] += steps[i];
                let col = (self.residual(&xp) - r) / steps[i];
                jac.set_column(i, &col);
            }
            let jtj = jac.transpose() * jac;
            let jtr = jac.transpose() * r;
            let mut accepted = false;
            for _ in 0..16 {
                let mut a = jtj;
                for i in 0..6 {
                    a[(i, i)] += lambda * jtj[(i, i)] + 1e-12;
                }
                let Some(dx) = a.lu().solve(&(-jtr)) else {
                    lambda = (lambda * 10.0).max(1e-6);
                    continue;
                };
                let mut scale: f64 = 1.0;
                for i in 0..6 {
                    if dx[i].abs() > limits[i] {
                        scale = scale.min(limits[i] / dx[i].abs());
                    }
                }
                let xt = x + dx * scale;
                let rt = self.residual(&xt);
                let rtn = rt.norm();
                if rtn.is_finite() && rtn < rn {
                    x = xt;
                    r = rt;
                    rn = rtn;
                    lambda *= 0.2;
                    if lambda < 1e-9 {
                        lambda = 0.0;
                    }
                    accepted = true;
                    break;
                }
                lambda = (lambda * 8.0).max(1e-4);
            }
            if !accepted {
                break;
            }
        }
        (x, rn < tol_n)
    }
}

/// Rounds of the energy descent, each with the friction lag updated from the last.
const LAG_ROUNDS: usize = 6;

/// Levenberg-Marquardt iterations of the first restart, from the best point found.
const POLISH_ITERATIONS: usize = 200;

/// Turns of the restarts in the direction of the tool's unbalanced torque, degrees.
pub const SNAP_TURNS_DEG: [f64; 7] = [0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0];

/// Turns of the restarts against the tool's unbalanced torque, after [`SNAP_TURNS_DEG`], radians.
pub const COUNTER_TURNS_RAD: [f64; 3] = [
    0.25 * std::f64::consts::PI / 180.0,
    std::f64::consts::PI / 180.0,
    4.0 * std::f64::consts::PI / 180.0,
];

/// The last restarts: `(unknown, shift)` of the in-hand position (`q_z` 1, `q_y` 0), metres.
pub const SHIFTS_M: [(usize, f64); 8] = [
    (1, -5e-5),
    (0, -5e-5),
    (1, 5e-5),
    (0, 5e-5),
    (1, -2e-4),
    (0, -2e-4),
    (1, 2e-4),
    (0, 2e-4),
];

/// Central-difference steps of the energy gradient (metres, radians).
const FD_GRADIENT_STEP: [f64; 6] = [1e-7, 1e-7, 1e-6, 1e-7, 1e-7, 1e-6];
/// Central-difference steps of the energy Hessian (metres, radians).
const FD_HESSIAN_STEP: [f64; 6] = [1e-6, 1e-6, 1e-5, 1e-6, 1e-6, 1e-5];

/// Energy of an elastic spring of stiffness `k` at stretch `r >= 0` whose force is capped at
/// `cap` (quadratic, then linear beyond `cap / k`: the work of sliding at the limit).
pub fn huber(r: f64, k: f64, cap: f64) -> f64 {
    if k <= 0.0 {
        return 0.0;
    }
    let r0 = cap / k;
    if r <= r0 {
        0.5 * k * r * r
    } else {
        cap * r - 0.5 * cap * r0
    }
}

/// The integral of [`smooth_clip`] from 0 to `|f|`: the energy whose derivative is the
/// smoothly clipped force.
pub fn smooth_clip_energy(f: f64, cap: f64) -> f64 {
    if cap <= 0.0 {
        return 0.0;
    }
    let a = 0.8;
    let u = f.abs() / cap;
    let s = if u <= a {
        0.5 * u * u
    } else {
        let z = (u - a) / (1.0 - a);
        // ln cosh z, stable for large z.
        let lncosh = z.abs() + (-2.0 * z.abs()).exp().ln_1p() - std::f64::consts::LN_2;
        0.5 * a * a + a * (u - a) + (1.0 - a) * (1.0 - a) * lncosh
    };
    cap * cap * s
}

/// Coulomb saturation of a trial friction force at `cap`, C1-smooth: linear up to 80% of the
/// limit, then a tanh knee reaching it asymptotically. The smooth knee keeps the equilibrium
/// solve's Jacobian meaningful while the contact slides.
pub fn smooth_clip(f: f64, cap: f64) -> f64 {
    if cap <= 0.0 {
        return 0.0;
    }
    let a = 0.8;
    let u = f.abs() / cap;
    let s = if u <= a {
        u
    } else {
        a + (1.0 - a) * ((u - a) / (1.0 - a)).tanh()
    };
    cap * s * f.signum()
}

/// Centre of a tool's point in C given its tool-frame coordinates.
pub fn tool_point_c(x: &Vector6<f64>, m_tool: Vector2<f64>) -> Vector2<f64> {
    let (p, th) = SubstepProblem::tool_in_c(x);
    p + rot2(th, m_tool)
}

#[cfg(test)]
mod tests {
    use super::*;
    use membrane_scene::ToolBuilder;

    fn problem(tool: &ToolModel) -> SubstepProblem<'_> {
        SubstepProblem {
            tool,
            grip_n: 10.0,
            r_eff_m: 0.01,
            mu_membrane: 0.8,
            mu_env: 0.5,
            k_shear: 1000.0,
            k_torsion: 0.5,
            k_robot: [4000.0, 2000.0, 200.0],
            k_env: [1e5, 1e5],
            weight_c: Vector2::zeros(),
            plane: None,
            anchor: GraspAnchor {
                material_tool: Vector2::zeros(),
                theta_rad: 0.0,
            },
            env_start_c: None,
            hand_points_g: &[],
            env_last: None,
        }
    }

    #[test]
    fn torsional_slip_exactly_at_the_patch_capacity() {
        let tool = ToolBuilder::cylinder("t", 0.1, 0.007)
            .mass_kg(0.02)
            .build()
            .unwrap();
        let p = problem(&tool);
        let cap = 0.8 * 10.0 * 0.01;
        let theta_at_cap = cap / 0.5;
        for (factor, slips) in [(0.999, false), (1.001, true)] {
            let x = Vector6::new(0.0, 0.0, factor * theta_at_cap, 0.0, 0.0, 0.0);
            let f = p.forces(&x);
            assert_eq!(f.slip_rotation, slips, "{factor}");
            assert!(f.membrane_torque_nm.abs() <= cap + 1e-12);
            assert!(!f.slip_translation);
        }
        // Translational: the same rule with mu N.
        let e_at_cap = 0.8 * 10.0 / 1000.0;
        for (factor, slips) in [(0.999, false), (1.001, true)] {
            let x = Vector6::new(factor * e_at_cap, 0.0, 0.0, 0.0, 0.0, 0.0);
            let f = p.forces(&x);
            assert_eq!(f.slip_translation, slips, "{factor}");
            assert!(f.membrane_c.norm() <= 8.0 + 1e-9);
        }
    }

    #[test]
    fn friction_energy_is_continuous_where_the_contact_opens() {
        // A marker whose tip touches a plane 10 um deep, having slid 2 mm since the last
        // substep: its lagged friction term is the work of sliding, about cap x 2 mm.
        let tool = ToolBuilder::marker("m", 0.13, 0.007, 0.01)
            .mass_kg(0.015)
            .build()
            .unwrap();
        let tip = tool.marker.unwrap().tip_tool;
        let mut p = problem(&tool);
        let pen = 1e-5;
        p.plane = Some(PlaneInC {
            point: Vector2::new(0.0, tip.z - pen),
            normal: Vector2::new(0.0, -1.0),
            normal3: Vector3::new(0.0, 0.0, -1.0),
        });
        p.env_start_c = Some((Vector2::new(-0.002, 0.0), 0.0, 0.0));
        let lag = FrictionLag {
            cap_n: 0.5,
            material_tool: Some(Vector2::new(0.0, tip.z)),
        };
        let touching = Vector6::zeros();
        assert!(p.forces(&touching).env_normal_n > 0.0);
        let mut lifted = touching;
        lifted[1] = -2.0 * pen;
        assert_eq!(p.forces(&lifted).env_normal_n, 0.0);
        let (a, b) = (p.energy(&touching, &lag), p.energy(&lifted, &lag));
        assert!(a > 0.9 * 0.5 * 0.002, "{a}");
        // Across the opening the energy changes by the penalty's share only (below
        // k pen^2 / 2 = 5e-6 J; it dropped by the whole work of sliding when the friction
        // term needed contact at the evaluated pose).
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }

    #[test]
    fn equilibrium_balances_gravity() {
        let tool = ToolBuilder::cylinder("t", 0.1, 0.007)
            .mass_kg(0.1)
            .build()
            .unwrap();
        let mut p = problem(&tool);
        p.weight_c = Vector2::new(0.0, -0.981);
        let sol = p.solve(Vector6::zeros(), 1e-9);
        let x = sol.x;
        assert!(sol.converged && !sol.energy_descent);
        assert!(p.residual(&x).norm() < 1e-9);
        // The tool sags by weight / shear stiffness, the hand by weight / impedance.
        assert!((x[1] + 0.981 / 1000.0).abs() < 1e-6, "{x}");
        assert!((x[4] + 0.981 / 2000.0).abs() < 1e-6, "{x}");
    }
}
