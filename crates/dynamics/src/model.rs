//! The batched dynamics interface and the analytic baselines.

use membrane_core::math::{planar_from_pose, planar_pose};
use membrane_core::robot_model::grasp_motion;

use crate::robot_model::{next_grasp_pose_vector6, pose_from_row};
use crate::{
    ACTION_DIM, Error, LATENT_DIM, POSE_DIM, Result, TOOL_POSE_DIM, ToolCloud, WRENCH_DIM,
};

/// What the first block of a model's state holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StateKind {
    /// The tactile latent (15) and the in-hand tool pose `(y, z, theta)` it implies: state
    /// `[latent | q | wrench | grasp pose]`, 30 values. The tool pose is the learned readout of
    /// the membrane state: measured by the observation model at the start, predicted by the
    /// model after each action (docs/learning.md).
    Latent,
    /// The observation model's in-hand tool pose `(y, z, theta)`: state
    /// `[q | wrench | grasp pose]`, 15 values.
    ToolPose,
}

impl StateKind {
    /// Size of the first block.
    pub fn block_dim(self) -> usize {
        match self {
            Self::Latent => LATENT_DIM + TOOL_POSE_DIM,
            Self::ToolPose => TOOL_POSE_DIM,
        }
    }

    /// Where the in-hand tool pose `(y, z, theta)` starts in a state row.
    pub fn tool_pose_at(self) -> usize {
        match self {
            Self::Latent => LATENT_DIM,
            Self::ToolPose => 0,
        }
    }

    /// Size of a state row: block + wrench + grasp pose.
    pub fn state_dim(self) -> usize {
        self.block_dim() + WRENCH_DIM + POSE_DIM
    }
}

/// A one-step dynamics model queried in batches of K samples.
///
/// Contract: `state` holds `K x state_dim` values (row-major, layout of
/// [`StateKind::state_dim`]), `action` holds `K x 4`, `next_state` holds `K x state_dim` and
/// is fully overwritten; K is `action.len() / 4`. A length that breaks this is an
/// [`Error::BatchShape`] and leaves `next_state` untouched. Row `k` of the output depends only
/// on row `k` of the inputs (up to the rounding of the batched matrix products, which group a
/// row's sums differently at different K). Once a model has seen a batch of size K, further calls with at most
/// K samples allocate nothing.
pub trait DynamicsModel: Send {
    /// The model's name (`bubble-dynamics`, `linear`, `object-pose`, `fixed`, `jacobian`).
    fn name(&self) -> &str;

    /// What the state's first block holds.
    fn state_kind(&self) -> StateKind;

    /// Sets the grasped tool (its model points in the tool frame): computes the tool embedding
    /// once per episode. Models that ignore the tool accept any cloud.
    fn set_tool(&mut self, tool: &ToolCloud) -> Result<()>;

    /// Predicts the next state of every sample (see the trait's contract).
    fn predict(&mut self, state: &[f32], action: &[f32], next_state: &mut [f32]) -> Result<()>;
}

/// Checks the batch contract and returns K.
pub(crate) fn check_batch(
    model: &str,
    state_dim: usize,
    state: &[f32],
    action: &[f32],
    next_state: &[f32],
) -> Result<usize> {
    let shape = |buffer, expected, got| Error::BatchShape {
        model: model.to_string(),
        buffer,
        expected,
        got,
    };
    if !action.len().is_multiple_of(ACTION_DIM) {
        return Err(shape(
            "action",
            action.len().div_ceil(ACTION_DIM) * ACTION_DIM,
            action.len(),
        ));
    }
    let k = action.len() / ACTION_DIM;
    if state.len() != k * state_dim {
        return Err(shape("state", k * state_dim, state.len()));
    }
    if next_state.len() != k * state_dim {
        return Err(shape("next_state", k * state_dim, next_state.len()));
    }
    Ok(k)
}

/// The paper's fixed model: the membrane state (or tool pose) and the wrench stay as they are,
/// the grasp pose follows the robot action model.
#[derive(Debug, Clone, Copy)]
pub struct FixedModel {
    kind: StateKind,
}

impl FixedModel {
    /// A fixed model over states of `kind`.
    pub fn new(kind: StateKind) -> Self {
        Self { kind }
    }
}

impl DynamicsModel for FixedModel {
    fn name(&self) -> &str {
        "fixed"
    }

    fn state_kind(&self) -> StateKind {
        self.kind
    }

    fn set_tool(&mut self, _tool: &ToolCloud) -> Result<()> {
        Ok(())
    }

    fn predict(&mut self, state: &[f32], action: &[f32], next_state: &mut [f32]) -> Result<()> {
        let dim = self.kind.state_dim();
        check_batch(self.name(), dim, state, action, next_state)?;
        let pose_at = dim - POSE_DIM;
        for ((s, a), n) in state
            .chunks_exact(dim)
            .zip(action.chunks_exact(ACTION_DIM))
            .zip(next_state.chunks_exact_mut(dim))
        {
            n[..pose_at].copy_from_slice(&s[..pose_at]);
            n[pose_at..].copy_from_slice(&next_grasp_pose_vector6(&s[pose_at..], a));
        }
        Ok(())
    }
}

/// Default force magnitude above which [`JacobianModel`] treats the tool as in contact with the
/// environment, newtons.
pub const DEFAULT_CONTACT_FORCE_N: f32 = 0.5;

/// The paper's Jacobian baseline on tool-pose states: while the tool is in contact (wrench
/// force magnitude at least `contact_force_n`) it stays fixed in the world, so its in-hand pose
/// changes by the inverse of the grasp motion; out of contact it moves with the hand. The
/// wrench stays as it is; the grasp pose follows the robot action model.
#[derive(Debug, Clone, Copy)]
pub struct JacobianModel {
    contact_force_n: f32,
}

impl JacobianModel {
    /// A Jacobian model with the contact threshold `contact_force_n`.
    pub fn new(contact_force_n: f32) -> Self {
        Self { contact_force_n }
    }
}

impl Default for JacobianModel {
    fn default() -> Self {
        Self::new(DEFAULT_CONTACT_FORCE_N)
    }
}

impl DynamicsModel for JacobianModel {
    fn name(&self) -> &str {
        "jacobian"
    }

    fn state_kind(&self) -> StateKind {
        StateKind::ToolPose
    }

    fn set_tool(&mut self, _tool: &ToolCloud) -> Result<()> {
        Ok(())
    }

    fn predict(&mut self, state: &[f32], action: &[f32], next_state: &mut [f32]) -> Result<()> {
        let dim = StateKind::ToolPose.state_dim();
        check_batch(self.name(), dim, state, action, next_state)?;
        let pose_at = dim - POSE_DIM;
        for ((s, a), n) in state
            .chunks_exact(dim)
            .zip(action.chunks_exact(ACTION_DIM))
            .zip(next_state.chunks_exact_mut(dim))
        {
            let w = &s[TOOL_POSE_DIM..TOOL_POSE_DIM + WRENCH_DIM];
            let force = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
            if force >= self.contact_force_n {
                // x_world_tool fixed: H(q') = M(a)^-1 H(q), M(a) the action's grasp motion.
                let h_q = planar_pose(f64::from(s[0]), f64::from(s[1]), f64::from(s[2]));
                let h_a = grasp_motion(
                    &pose_from_row(&s[pose_at..]),
                    f64::from(a[1]),
                    f64::from(a[2]),
                    f64::from(a[3]),
                );
                let q = planar_from_pose(&(h_a.inverse() * h_q));
                n[0] = q.y_m as f32;
                n[1] = q.z_m as f32;
                n[2] = q.theta_rad as f32;
            } else {
                n[..TOOL_POSE_DIM].copy_from_slice(&s[..TOOL_POSE_DIM]);
            }
            n[TOOL_POSE_DIM..pose_at].copy_from_slice(w);
            n[pose_at..].copy_from_slice(&next_grasp_pose_vector6(&s[pose_at..], a));
        }
        Ok(())
    }
}
