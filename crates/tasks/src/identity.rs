//! The one task identity: [`TaskName`] says which of the paper's tasks, [`AnyTask`] is that task
//! loaded from its shipped configuration (`assets/config/tasks/TASK.toml`).
//!
//! Every crate and command that names a task uses these two: the controller, the episode
//! runner, data collection, the evaluation and the command lines.

use crate::config::{DrawingConfig, GripConfig, PivotingConfig, tasks_config_dir};
use crate::drawing::DrawingTask;
use crate::error::{Error, Result};
use crate::pivoting::PivotingTask;
use crate::task::Task;
use membrane_core::ActionBounds;
use membrane_scene::{Surface, ToolKind};
use std::path::PathBuf;

/// A task of the paper.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum TaskName {
    /// Drawing a line with a grasped marker.
    Drawing,
    /// Pivoting a tool in hand against a table.
    Pivoting,
}

impl TaskName {
    /// Both tasks, drawing first.
    pub const ALL: [TaskName; 2] = [Self::Drawing, Self::Pivoting];

    /// `drawing` or `pivoting` (command lines, file names, the JSON results).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Drawing => "drawing",
            Self::Pivoting => "pivoting",
        }
    }

    /// The kind of tool the task grasps.
    pub fn tool_kind(self) -> ToolKind {
        match self {
            Self::Drawing => ToolKind::Marker,
            Self::Pivoting => ToolKind::Pivot,
        }
    }

    /// The task's shipped configuration file, `assets/config/tasks/TASK.toml`.
    pub fn config_path(self) -> PathBuf {
        tasks_config_dir().join(format!("{}.toml", self.as_str()))
    }

    /// The action space of the task's shipped configuration (its `[action_bounds]`).
    pub fn action_bounds(self) -> Result<ActionBounds> {
        Ok(match self {
            Self::Drawing => DrawingConfig::load(&self.config_path())?.action_bounds,
            Self::Pivoting => PivotingConfig::load(&self.config_path())?.action_bounds,
        })
    }

    /// The task loaded from its shipped configuration.
    pub fn load(self) -> Result<AnyTask> {
        Ok(match self {
            Self::Drawing => AnyTask::Drawing(DrawingTask::load_default()?),
            Self::Pivoting => AnyTask::Pivoting(PivotingTask::load_default()?),
        })
    }
}

impl std::fmt::Display for TaskName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for TaskName {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|t| t.as_str() == s.trim())
            .ok_or_else(|| Error::InvalidParameter {
                field: "task".into(),
                reason: format!("unknown task {s:?}; the tasks are drawing, pivoting"),
            })
    }
}

/// A loaded task of either kind.
#[derive(Debug, Clone)]
pub enum AnyTask {
    /// Drawing.
    Drawing(DrawingTask),
    /// Pivoting.
    Pivoting(PivotingTask),
}

impl AnyTask {
    /// Which task this is.
    pub fn name(&self) -> TaskName {
        match self {
            Self::Drawing(_) => TaskName::Drawing,
            Self::Pivoting(_) => TaskName::Pivoting,
        }
    }

    /// The environment surface.
    pub fn surface(&self) -> &Surface {
        match self {
            Self::Drawing(t) => t.surface(),
            Self::Pivoting(t) => t.surface(),
        }
    }

    /// The action space.
    pub fn action_bounds(&self) -> ActionBounds {
        match self {
            Self::Drawing(t) => t.action_bounds(),
            Self::Pivoting(t) => t.action_bounds(),
        }
    }

    /// The grip floor of planning.
    pub fn grip(&self) -> GripConfig {
        match self {
            Self::Drawing(t) => t.config().grip,
            Self::Pivoting(t) => t.config().grip,
        }
    }

    /// Samples per collect block (the unit of `--shard` and `--resume`).
    pub fn block_samples(&self) -> usize {
        match self {
            Self::Drawing(t) => t.config().collect.block_samples,
            Self::Pivoting(t) => t.config().collect.block_samples,
        }
    }

    /// Samples collected per train tool by default.
    pub fn samples_per_tool(&self) -> usize {
        match self {
            Self::Drawing(t) => t.config().collect.samples_per_tool,
            Self::Pivoting(t) => t.config().collect.samples_per_tool,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bounds_are_the_configs() {
        for t in TaskName::ALL {
            assert_eq!(t.as_str().parse::<TaskName>().unwrap(), t);
            assert_eq!(t.to_string(), t.as_str());
            let loaded = t.load().unwrap();
            assert_eq!(loaded.name(), t);
            assert_eq!(t.action_bounds().unwrap(), loaded.action_bounds());
        }
        let err = "painting".parse::<TaskName>().unwrap_err().to_string();
        assert!(err.contains("drawing, pivoting"), "{err}");
        // The shipped drawing action space (appendix A): dy only forward along the line.
        let b = TaskName::Drawing.action_bounds().unwrap();
        assert_eq!(b.low().dy_m, 0.0);
        assert!(b.high().dy_m > 0.0);
    }
}
