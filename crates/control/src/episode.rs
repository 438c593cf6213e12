//! One closed-loop episode of a task on the simulated backend: the start protocol, then per
//! step measure, plan (a [`Method`]), act, until the task ends; the score at the end.
//!
//! [`Runner`] holds what stays the same across episodes of one task (the task, the loaded
//! models, the controller settings); [`Runner::run`] plays one episode of one tool with one
//! method and returns an [`EpisodeOutcome`] with the score and the trace the evaluation plots
//! (the loop itself is in [`crate::run_loop`]).

use crate::controller::{ControllerConfig, StageTimes};
use crate::methods::Method;
use crate::models::Models;
use membrane_tasks::TaskName;
use membrane_tasks::path::DrawingPath;
use membrane_tasks::score::BoardMask;
use serde::Serialize;
use std::path::PathBuf;

/// What varies between episodes of the same tool and method.
#[derive(Debug, Clone, Default)]
pub struct EpisodeOptions {
    /// Seed of the episode: the simulated world's noise, the pivoting feed and goal angles, the
    /// controller's sampling. The evaluation derives it from its seed, the tool and the trial,
    /// not the method, so every method meets the same trials.
    pub seed: u64,
    /// Write an episode MCAP here (every channel of the formats, plus the chosen actions and
    /// the predicted states).
    pub record: Option<PathBuf>,
    /// Stop after this many actions instead of the task's own budget (tests).
    pub max_actions: Option<usize>,
    /// The clock of the episode log's records that carry no sensor stamp (the episode's info,
    /// the static camera transforms, the chosen actions and the controller's steps): each takes
    /// this clock's time when it is written. A live backend stamps its sensors with the host
    /// clock, so it passes one here and the whole log is on that clock. `None`: those records
    /// take the stamp of the state they belong to, and the info and the static transforms are
    /// at 0, the start of the simulated backend's clock.
    pub log_clock: Option<std::sync::Arc<dyn membrane_core::clock::Clock>>,
}

/// One control step as the live display and the episode log show it.
#[derive(Debug, Clone, Serialize)]
pub struct StepLine {
    /// Step index, from 0.
    pub step: usize,
    /// The action sent to the robot `[width (m), dy (m), dz (m), dphi (rad)]`.
    pub action: [f64; 4],
    /// The planner's expected cost of the chosen sequence (NaN for policies without a cost).
    pub cost: f64,
    /// The in-hand tool angle the plan predicted for the state this action reaches, radians
    /// (`None` for policies without a model).
    pub predicted_theta_rad: Option<f64>,
    /// The in-hand tool angle estimated from the state the action reached, radians.
    pub measured_theta_rad: f64,
    /// The estimate's fit residual (`membrane_observation::Estimate::fit_residual_m`), m.
    pub estimate_fit_residual_m: f64,
    /// Whether the estimate was ambiguous (`membrane_observation::Estimate::ambiguous`).
    pub estimate_ambiguous: bool,
    /// Whether the estimate found the tool touching the environment.
    pub estimate_in_contact: bool,
    /// The force the wrist measured along the surface normal after the action, N.
    pub force_n: f64,
    /// The robot stopped the action where the wrist force reached its limit
    /// (`membrane_core::RobotLimits::max_wrist_force_n`, [`membrane_core::StepReport`]).
    pub force_limited: bool,
    /// The largest wrist force the robot saw during the action (the norm after the bias), N;
    /// `None` where the robot does not say.
    pub peak_wrist_force_n: Option<f64>,
    /// The true in-hand tool angle after the action, radians (a simulated world's ground
    /// truth; `None` on a robot). Never seen by the controller.
    pub true_theta_rad: Option<f64>,
    /// Drawing in a simulated world: the true marker tip after the action in the board frame
    /// `[x, y, height above the board]`, metres. Never seen by the controller.
    pub true_tip_board_m: Option<[f64; 3]>,
    /// Time per stage of the step.
    pub times: StageTimes,
}

/// The drawing part of an outcome.
#[derive(Debug, Clone)]
pub struct DrawingTrace {
    /// The desired path (the evaluation line unless the runner was given another).
    pub path: DrawingPath,
    /// The desired path as a board mask (the ink's width).
    pub desired: BoardMask,
    /// The ink on the board at the end.
    pub ink: BoardMask,
    /// The true marker tip on the board after each step (board frame x, y), metres.
    pub tip_board_m: Vec<[f64; 2]>,
}

/// The pivoting part of an outcome.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PivotingTrace {
    /// The goal angle, radians.
    pub goal_rad: f64,
    /// The estimated angle when the pivoting actions began, radians.
    pub start_rad: f64,
    /// The last stable estimated angle, radians (what the score compares with the goal).
    pub achieved_rad: f64,
    /// The true in-hand angle at the end, radians (ground truth, for the observation error).
    pub true_rad: Option<f64>,
}

/// The result of one episode.
#[derive(Debug, Clone)]
pub struct EpisodeOutcome {
    /// The task.
    pub task: TaskName,
    /// The tool's name.
    pub tool: String,
    /// The method.
    pub method: Method,
    /// The episode's seed.
    pub seed: u64,
    /// The score: drawing coverage in [0, 1] (higher is better), pivoting angle error in
    /// degrees (lower is better).
    pub score: f64,
    /// Drawing: the precision of the ink (the fraction of the ink on the desired line).
    pub precision: Option<f64>,
    /// Why the episode ended (`done`, `dropped`, ...).
    pub end: &'static str,
    /// Actions executed.
    pub actions: usize,
    /// Actions the simulated world could not bring to equilibrium (rejected, the hand kept
    /// where it was).
    pub failed_actions: usize,
    /// Every step.
    pub steps: Vec<StepLine>,
    /// Drawing trace.
    pub drawing: Option<DrawingTrace>,
    /// Pivoting trace.
    pub pivoting: Option<PivotingTrace>,
    /// Wall time of the episode, seconds.
    pub wall_s: f64,
}

/// What runs episodes of one task: the task, the models and the controller settings.
pub struct Runner {
    pub(crate) task: TaskName,
    pub(crate) models: Models,
    pub(crate) config: ControllerConfig,
    pub(crate) observation: Option<membrane_observation::ObservationSettings>,
    pub(crate) path: Option<DrawingPath>,
}

impl Runner {
    /// A runner of `task` with `models` and controller settings `config` (with the task's
    /// table applied, [`ControllerConfig::for_task`]).
    pub fn new(task: TaskName, models: Models, config: ControllerConfig) -> Self {
        Self {
            task,
            models,
            config: config.for_task(task),
            observation: None,
            path: None,
        }
    }

    /// The same runner drawing `path` instead of the evaluation line (drawing only; the path
    /// must lie on the board, `membrane_tasks::drawing::DrawingTask::with_path`).
    pub fn with_path(mut self, path: DrawingPath) -> crate::Result<Self> {
        if self.task != TaskName::Drawing {
            return Err(crate::Error::Invalid(format!(
                "a path ({}) is for the drawing task, not {}",
                path.name, self.task
            )));
        }
        if let membrane_tasks::identity::AnyTask::Drawing(t) = self.task.load()? {
            t.with_path(path.clone())?;
        }
        self.path = Some(path);
        Ok(self)
    }

    /// The drawing path, if the runner was given one.
    pub fn path(&self) -> Option<&DrawingPath> {
        self.path.as_ref()
    }

    /// The runner's task with its path applied.
    pub(crate) fn load_task(&self) -> crate::Result<membrane_tasks::identity::AnyTask> {
        let task = self.task.load()?;
        Ok(match (task, &self.path) {
            (membrane_tasks::identity::AnyTask::Drawing(t), Some(p)) => {
                membrane_tasks::identity::AnyTask::Drawing(t.with_path(p.clone())?)
            }
            (t, _) => t,
        })
    }

    /// The same runner with these observation-model settings instead of the shipped
    /// `assets/config/observation.toml`.
    pub fn with_observation_settings(
        mut self,
        settings: membrane_observation::ObservationSettings,
    ) -> Self {
        self.observation = Some(settings);
        self
    }

    /// The task.
    pub fn task(&self) -> TaskName {
        self.task
    }

    /// The controller settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The loaded models.
    pub fn models(&self) -> &Models {
        &self.models
    }
}
