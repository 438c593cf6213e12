//! The evaluated methods of the paper's Table 1.

use crate::bail;
use membrane_tasks::TaskName;
use serde::Serialize;

/// A method: a dynamics model MPPI plans through, or the pseudo-random policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The learned membrane dynamics (ours).
    BubbleDynamics,
    /// The bias-free linear latent dynamics.
    Linear,
    /// The learned object-pose dynamics.
    ObjectPose,
    /// The fixed model: the membrane state and wrench stay, the grasp pose follows the action
    /// (drawing).
    Fixed,
    /// The Jacobian model: the tool stays fixed in the world while in contact (pivoting).
    Jacobian,
    /// Random actions constrained towards the goal by rejection sampling (no model).
    PseudoRandom,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 6] = [
        Self::BubbleDynamics,
        Self::Linear,
        Self::ObjectPose,
        Self::Fixed,
        Self::Jacobian,
        Self::PseudoRandom,
    ];

    /// The name used on the command line, in file names and in the JSON results.
    pub fn name(self) -> &'static str {
        match self {
            Self::BubbleDynamics => "bubble-dynamics",
            Self::Linear => "linear",
            Self::ObjectPose => "object-pose",
            Self::Fixed => "fixed",
            Self::Jacobian => "jacobian",
            Self::PseudoRandom => "pseudo-random",
        }
    }

    /// The row label of the paper's Table 1.
    pub fn paper_label(self) -> &'static str {
        match self {
            Self::BubbleDynamics => "Bubble Dynamics (ours)",
            Self::Linear => "Bubble Linear Dynamics",
            Self::ObjectPose => "Object Pose Dynamics",
            Self::Fixed => "Fixed Model",
            Self::Jacobian => "Jacobian",
            Self::PseudoRandom => "Pseudo-Random",
        }
    }

    /// The method of a name; the error lists the names.
    pub fn parse(name: &str) -> crate::Result<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == name.trim())
            .ok_or_else(|| {
                crate::Error::Invalid(format!(
                    "unknown method {name:?}; the methods are {}",
                    Self::ALL.map(Self::name).join(", ")
                ))
            })
    }

    /// The methods the paper evaluates on `task`, in Table 1's order.
    pub fn defaults(task: TaskName) -> Vec<Self> {
        match task {
            TaskName::Drawing => vec![
                Self::BubbleDynamics,
                Self::Linear,
                Self::ObjectPose,
                Self::Fixed,
                Self::PseudoRandom,
            ],
            TaskName::Pivoting => vec![
                Self::BubbleDynamics,
                Self::Linear,
                Self::ObjectPose,
                Self::Jacobian,
                Self::PseudoRandom,
            ],
        }
    }

    /// Whether the method needs trained models.
    pub fn is_learned(self) -> bool {
        matches!(self, Self::BubbleDynamics | Self::Linear | Self::ObjectPose)
    }

    /// Parses a comma-separated list (`all` for the task's defaults).
    pub fn parse_list(spec: &str, task: TaskName) -> crate::Result<Vec<Self>> {
        if spec.trim() == "all" {
            return Ok(Self::defaults(task));
        }
        let mut out = Vec::new();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let m = Self::parse(item)?;
            if out.contains(&m) {
                bail!("method {item} is listed twice");
            }
            out.push(m);
        }
        if out.is_empty() {
            bail!("--methods {spec:?} selects no method");
        }
        Ok(out)
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_lists_parse() {
        for m in Method::ALL {
            assert_eq!(Method::parse(m.name()).unwrap(), m);
        }
        assert!(Method::parse("ours").is_err());
        assert_eq!(
            Method::parse_list("all", TaskName::Pivoting).unwrap(),
            Method::defaults(TaskName::Pivoting)
        );
        assert_eq!(
            Method::parse_list("fixed, linear", TaskName::Drawing).unwrap(),
            vec![Method::Fixed, Method::Linear]
        );
        assert!(Method::parse_list("fixed,fixed", TaskName::Drawing).is_err());
        assert!(Method::defaults(TaskName::Drawing).contains(&Method::Fixed));
        assert!(!Method::defaults(TaskName::Drawing).contains(&Method::Jacobian));
    }
}
