//! An ensemble of learned dynamics models of one kind: the mean of its members' predictions.
//!
//! Members differ only in their initialisation and the order they saw the training rows in
//! (`cargo xtask train` with `[dynamics] ensemble` above 1, docs/learning.md); they share the
//! data, the normalisation's source and, for the latent models, the codec. The mean of K
//! independently trained members has the same expected prediction and less of the variance
//! that one member's initialisation adds, which a planner would otherwise exploit by picking
//! the actions where one member happens to promise the most.

use crate::data::ToolCloud;
use crate::error::{Error, Result};
use crate::learned::LearnedDynamics;
use crate::model::{DynamicsModel, StateKind};

/// The mean prediction of several [`LearnedDynamics`] of one kind.
#[derive(Debug, Clone)]
pub struct EnsembleDynamics {
    members: Vec<LearnedDynamics>,
    /// One further member's predictions.
    scratch: Vec<f32>,
    /// The first member's predicted angles, one per row.
    base: Vec<f32>,
}

impl EnsembleDynamics {
    /// An ensemble of `members`, all of one kind; at least one.
    pub fn new(members: Vec<LearnedDynamics>) -> Result<Self> {
        let Some(first) = members.first() else {
            return Err(Error::Checkpoint {
                path: "ensemble".into(),
                reason: "an ensemble needs at least one member".into(),
            });
        };
        let name = first.name().to_string();
        if let Some(other) = members.iter().find(|m| m.name() != name) {
            return Err(Error::Checkpoint {
                path: "ensemble".into(),
                reason: format!("members must be of one kind: {name} and {}", other.name()),
            });
        }
        Ok(Self {
            members,
            scratch: Vec::new(),
            base: Vec::new(),
        })
    }

    /// The members.
    pub fn members(&self) -> &[LearnedDynamics] {
        &self.members
    }
}

impl DynamicsModel for EnsembleDynamics {
    fn name(&self) -> &str {
        self.members[0].name()
    }

    fn state_kind(&self) -> StateKind {
        self.members[0].state_kind()
    }

    fn set_tool(&mut self, tool: &ToolCloud) -> Result<()> {
        self.members.iter_mut().try_for_each(|m| m.set_tool(tool))
    }

    fn predict(&mut self, state: &[f32], action: &[f32], next_state: &mut [f32]) -> Result<()> {
        let (first, rest) = self.members.split_first_mut().expect("at least one member");
        first.predict(state, action, next_state)?;
        if rest.is_empty() {
            return Ok(());
        }
        let sk = first.state_kind();
        let sd = sk.state_dim();
        let theta_at = sk.tool_pose_at() + 2;
        // The first member's angles: the others' are averaged as offsets from them, wrapped,
        // so that members on either side of +-pi average near it rather than near 0.
        self.base.clear();
        self.base
            .extend(next_state.iter().skip(theta_at).step_by(sd).copied());
        self.scratch.resize(next_state.len(), 0.0);
        for m in rest.iter_mut() {
            m.predict(state, action, &mut self.scratch)?;
            for ((row, other), &t0) in next_state
                .chunks_exact_mut(sd)
                .zip(self.scratch.chunks_exact(sd))
                .zip(&self.base)
            {
                for (a, b) in row.iter_mut().zip(other) {
                    *a += b;
                }
                row[theta_at] += wrap_f32(other[theta_at] - t0) - (other[theta_at] - t0);
            }
        }
        let n = self.members.len() as f32;
        for v in next_state.iter_mut() {
            *v /= n;
        }
        Ok(())
    }
}

/// `a` wrapped into `(-pi, pi]` ([`membrane_core::math::wrap_angle`]).
fn wrap_f32(a: f32) -> f32 {
    membrane_core::math::wrap_angle(f64::from(a)) as f32
}

/// The file stem of member `i` of the learned model `name` in a models directory: `name` for
/// the first (the single model), `name.i` for the further members of an ensemble.
pub fn member_stem(name: &str, i: usize) -> String {
    match i {
        0 => name.to_string(),
        i => format!("{name}.{i}"),
    }
}

#[cfg(test)]
mod tests {
    use super::wrap_f32;
    use std::f32::consts::PI;

    #[test]
    fn offsets_wrap_into_the_half_open_turn() {
        // Members at 179 and -179 deg: the second's offset from the first is +2 deg, not -358.
        let d = wrap_f32((-179.0f32).to_radians() - 179.0f32.to_radians());
        assert!((d - 2.0f32.to_radians()).abs() < 1e-5, "{d}");
        assert!((wrap_f32(1.5 * PI) + 0.5 * PI).abs() < 1e-5);
        assert!((wrap_f32(-0.25) + 0.25).abs() < 1e-6);
    }
}
