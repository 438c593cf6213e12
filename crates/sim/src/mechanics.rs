//! Quasi-static planar mechanics of the grasped tool: elasto-plastic grasp, environment contact
//! with stick/slide, gravity and the robot's Cartesian impedance, solved by damped Newton.
//!
//! Everything is expressed in the *commanded* grasp frame `C`'s y-z plane. Unknowns are the
//! tool's in-hand pose `q = (y, z, theta)` (in the actual grasp frame `G`) and the impedance lag
//! `delta = (dy, dz, dphi)` of `G` in `C`. Equations: force and torque balance on the tool
//! (membrane + environment + gravity) and on the hand (membrane reaction + impedance).
//! Slip enters as a return mapping: trial elastic forces are clipped to their Coulomb limits.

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
        }
        out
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
        let hand_f = -f.membrane_c - Vector2::new(self.k_robot[0] * x[3], self.k_robot[1] * x[4]);
        let hand_t = cross2(f.membrane_point_c - d_p, -f.membrane_c)
            - f.membrane_torque_nm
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

    /// Levenberg-Marquardt from `x0` (a plain Newton step first, more damping when it fails);
    /// returns the best point found and whether its residual is below `tol_n`.
    pub fn solve(&self, x0: Vector6<f64>, tol_n: f64, max_iter: usize) -> (Vector6<f64>, bool) {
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
    use crate::tools::cylinder_tool;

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
        }
    }

    #[test]
    fn torsional_slip_exactly_at_the_patch_capacity() {
        let tool = cylinder_tool("t", 0.1, 0.007, 0.02);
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
    fn equilibrium_balances_gravity() {
        let tool = cylinder_tool("t", 0.1, 0.007, 0.1);
        let mut p = problem(&tool);
        p.weight_c = Vector2::new(0.0, -0.981);
        let (x, ok) = p.solve(Vector6::zeros(), 1e-9, 40);
        assert!(ok);
        assert!(p.residual(&x).norm() < 1e-9);
        // The tool sags by weight / shear stiffness, the hand by weight / impedance.
        assert!((x[1] + 0.981 / 1000.0).abs() < 1e-6, "{x}");
        assert!((x[4] + 0.981 / 2000.0).abs() < 1e-6, "{x}");
    }
}
