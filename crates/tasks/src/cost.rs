//! The task cost of appendix A.4: `J(x) = L_objpose(q, q_goal) + alpha_w MSE(w, w_goal)`.
//!
//! The object-pose loss (the paper's eq. 1) is the mean squared distance between the tool's
//! model points `z_i` placed by the two poses, `1/M sum_i |H(q) z_i - H(q_g) z_i|^2`. Expanded as
//! in the equation's second line, it depends on the points only through their mean `m` and
//! second moment `S = 1/M sum_i z_i z_i^T`:
//! `L = tr(A S A^T) + 2 b . (A m) + |b|^2` with `A = R - R_g`, `b = t - t_g`. [`ObjectPoseLoss`]
//! keeps these 12 numbers, so one evaluation is a few dozen flops whatever the cloud size, and
//! the batched [`TaskCost::cost_batch`] allocates nothing. (The paper's formula ends in `- 1`, a
//! constant that changes neither the minimiser nor MPPI's weights, which subtract the minimum
//! cost; it is left out so that equal poses cost 0.)
//!
//! The goal pose is either in the world frame (drawing: the marker perpendicular to the board,
//! tip on the line) or in the grasp frame (pivoting: the desired in-hand orientation). The goal
//! wrench is a force along the surface normal in the world frame; it is compared with the
//! measured wrench in the F/T sensor frame, through the state's grasp pose.

use crate::error::{Error, Result};
use membrane_core::Wrench;
use membrane_core::math::{Matrix3, Point3, Pose3, Vector3};

pub use crate::config::CostWeights;

/// The frame a goal pose is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseFrame {
    /// The world frame: the state's tool pose is `x_world_grasp * x_grasp_tool`.
    World,
    /// The grasp frame: the state's tool pose is `x_grasp_tool`.
    Grasp,
}

/// One goal of a task: a tool pose and a force on the environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// The frame of [`Goal::x_frame_tool`].
    pub frame: PoseFrame,
    /// The desired tool pose in that frame.
    pub x_frame_tool: Pose3,
    /// The desired force the wrist measures, world frame, N (torque goal: zero).
    pub force_world_n: Vector3,
}

/// The task state `x = (q, w)` of one (measured or predicted) membrane state, with the grasp
/// pose that relates the in-hand pose to the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskState {
    /// The tool pose in the grasp frame (the observation model's estimate).
    pub x_grasp_tool: Pose3,
    /// The wrist wrench in the F/T frame, bias removed.
    pub wrench_ft: Wrench,
    /// The grasp pose in the world.
    pub x_world_grasp: Pose3,
}

/// The object-pose loss of eq. 1 for one tool, through its points' first two moments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectPoseLoss {
    mean: Vector3,
    second: Matrix3,
}

impl ObjectPoseLoss {
    /// The loss for a tool's model points (tool frame); fails on an empty or non-finite cloud.
    pub fn from_points(points_tool: &[Point3]) -> Result<Self> {
        if points_tool.is_empty() {
            return Err(Error::InvalidParameter {
                field: "model points".into(),
                reason: "the tool has no model points".into(),
            });
        }
        let n = points_tool.len() as f64;
        let mut mean = Vector3::zeros();
        let mut second = Matrix3::zeros();
        for p in points_tool {
            if !p.coords.iter().all(|v| v.is_finite()) {
                return Err(Error::InvalidParameter {
                    field: "model points".into(),
                    reason: "non-finite point".into(),
                });
            }
            mean += p.coords;
            second += p.coords * p.coords.transpose();
        }
        Ok(Self {
            mean: mean / n,
            second: second / n,
        })
    }

    /// `1/M sum_i |a z_i - b z_i|^2`, the rotation matrices and translations given.
    #[inline]
    pub fn between_parts(&self, ra: &Matrix3, ta: &Vector3, rb: &Matrix3, tb: &Vector3) -> f64 {
        let a = ra - rb;
        let b = ta - tb;
        let as_ = a * self.second;
        let mut tr = 0.0;
        for i in 0..9 {
            tr += as_[i] * a[i];
        }
        tr + 2.0 * b.dot(&(a * self.mean)) + b.norm_squared()
    }

    /// `1/M sum_i |a z_i - b z_i|^2` for two poses of the tool.
    pub fn between(&self, a: &Pose3, b: &Pose3) -> f64 {
        let ra = a.rotation.to_rotation_matrix().into_inner();
        let rb = b.rotation.to_rotation_matrix().into_inner();
        self.between_parts(&ra, &a.translation.vector, &rb, &b.translation.vector)
    }
}

/// The same loss summed point by point (the definition; tests and checks).
pub fn object_pose_loss_points(points_tool: &[Point3], a: &Pose3, b: &Pose3) -> f64 {
    let n = points_tool.len().max(1) as f64;
    points_tool
        .iter()
        .map(|p| (a * p - b * p).norm_squared())
        .sum::<f64>()
        / n
}

/// A goal prepared for evaluation (rotation as a matrix).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreparedGoal {
    frame: PoseFrame,
    rotation: Matrix3,
    translation: Vector3,
    force_world_n: Vector3,
}

/// The cost of one task and tool: weights, the tool's object-pose loss, the F/T mounting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskCost {
    weights: CostWeights,
    loss: ObjectPoseLoss,
    rot_grasp_ft: Matrix3,
}

impl TaskCost {
    /// A cost with `weights` for a tool with model points `points_tool`, the F/T sensor mounted
    /// at `x_grasp_ft`.
    pub fn new(weights: CostWeights, points_tool: &[Point3], x_grasp_ft: &Pose3) -> Result<Self> {
        Ok(Self {
            weights,
            loss: ObjectPoseLoss::from_points(points_tool)?,
            rot_grasp_ft: x_grasp_ft.rotation.to_rotation_matrix().into_inner(),
        })
    }

    /// The weights.
    pub fn weights(&self) -> CostWeights {
        self.weights
    }

    /// The object-pose loss.
    pub fn loss(&self) -> &ObjectPoseLoss {
        &self.loss
    }

    /// Prepares a goal once for many evaluations.
    pub fn prepare(&self, goal: &Goal) -> PreparedGoal {
        PreparedGoal {
            frame: goal.frame,
            rotation: goal.x_frame_tool.rotation.to_rotation_matrix().into_inner(),
            translation: goal.x_frame_tool.translation.vector,
            force_world_n: goal.force_world_n,
        }
    }

    /// The two terms `(L_objpose, MSE(w, w_goal))` of one state, unweighted.
    #[inline]
    pub fn terms_parts(
        &self,
        goal: &PreparedGoal,
        x_world_grasp: &Pose3,
        x_grasp_tool: &Pose3,
        wrench_ft: &[f64; 6],
    ) -> (f64, f64) {
        let r_wg = x_world_grasp.rotation.to_rotation_matrix().into_inner();
        let r_gt = x_grasp_tool.rotation.to_rotation_matrix().into_inner();
        let (r, t) = match goal.frame {
            PoseFrame::Grasp => (r_gt, x_grasp_tool.translation.vector),
            PoseFrame::World => (
                r_wg * r_gt,
                r_wg * x_grasp_tool.translation.vector + x_world_grasp.translation.vector,
            ),
        };
        let pose = self
            .loss
            .between_parts(&r, &t, &goal.rotation, &goal.translation);
        let f_goal_ft = (r_wg * self.rot_grasp_ft).transpose() * goal.force_world_n;
        let mut mse = 0.0;
        for i in 0..3 {
            let d = wrench_ft[i] - f_goal_ft[i];
            mse += d * d + wrench_ft[i + 3] * wrench_ft[i + 3];
        }
        (pose, mse / 6.0)
    }

    /// `J(x)` of one state.
    pub fn cost(&self, goal: &PreparedGoal, state: &TaskState) -> f64 {
        let w = state.wrench_ft.to_vector6();
        let w = [w[0], w[1], w[2], w[3], w[4], w[5]];
        let (p, m) = self.terms_parts(goal, &state.x_world_grasp, &state.x_grasp_tool, &w);
        self.weights.pose_weight * p + self.weights.wrench_weight * m
    }

    /// `J(x)` of `K x T` states, row-major (sample `k`, step `t` at `k * T + t`), step `t`
    /// against `goals[t]` (`T = goals.len()`), into `out`. No allocation.
    pub fn cost_batch(
        &self,
        goals: &[PreparedGoal],
        x_world_grasp: &[Pose3],
        x_grasp_tool: &[Pose3],
        wrench_ft: &[[f64; 6]],
        out: &mut [f64],
    ) -> Result<()> {
        let n = out.len();
        let t_len = goals.len();
        if t_len == 0 || !n.is_multiple_of(t_len) {
            return Err(Error::SizeMismatch {
                what: "cost batch (a multiple of the goal count)",
                expected: t_len.max(1) * (n / t_len.max(1)).max(1),
                got: n,
            });
        }
        for (what, len) in [
            ("cost batch grasp poses", x_world_grasp.len()),
            ("cost batch tool poses", x_grasp_tool.len()),
            ("cost batch wrenches", wrench_ft.len()),
        ] {
            if len != n {
                return Err(Error::SizeMismatch {
                    what,
                    expected: n,
                    got: len,
                });
            }
        }
        let (wp, ww) = (self.weights.pose_weight, self.weights.wrench_weight);
        for (i, o) in out.iter_mut().enumerate() {
            let (p, m) = self.terms_parts(
                &goals[i % t_len],
                &x_world_grasp[i],
                &x_grasp_tool[i],
                &wrench_ft[i],
            );
            *o = wp * p + ww * m;
        }
        Ok(())
    }
}
