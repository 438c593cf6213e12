//! The error type of the controller and the episode runner.

use std::fmt::Display;

/// Errors of the controller, its models and the episode runner.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Bad settings or input (a config field out of range, a tool of the wrong kind, an
    /// unknown method name), with the reason.
    #[error("{0}")]
    Invalid(String),
    /// An error with what was being done when it happened (the file, the step).
    #[error(transparent)]
    Context(ContextError),
    /// From the task layer (starting an episode, goals, costs, scores).
    #[error(transparent)]
    Tasks(#[from] membrane_tasks::Error),
    /// From the hardware traits (a sensor or the robot) or the episode log (`membrane-sensors`
    /// shares the core's error type).
    #[error(transparent)]
    Hardware(#[from] membrane_core::Error),
    /// From the scene (the gripper, tools, surfaces).
    #[error(transparent)]
    Scene(#[from] membrane_scene::Error),
    /// From the simulated world.
    #[error(transparent)]
    Sim(#[from] membrane_sim::Error),
    /// From the observation model.
    #[error(transparent)]
    Observation(#[from] membrane_observation::Error),
    /// From the latent codec.
    #[error(transparent)]
    Latent(#[from] membrane_latent::LatentError),
    /// From a dynamics model.
    #[error(transparent)]
    Dynamics(#[from] membrane_dynamics::Error),
    /// From MPPI.
    #[error(transparent)]
    Mppi(#[from] membrane_mppi::MppiError),
    /// Reading a file.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// Writing JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// The result type of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// What was being done, and the error it met. `{}` shows what was being done (the cause is its
/// [`source`](std::error::Error::source), as `anyhow` reports it); `{:#}` shows the whole chain,
/// `context: cause: its cause`.
#[derive(Debug)]
pub struct ContextError {
    /// What was being done.
    pub context: String,
    /// The cause.
    pub source: Box<dyn std::error::Error + Send + Sync + 'static>,
}

impl std::fmt::Display for ContextError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.context)?;
        if f.alternate() {
            let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(&*self.source);
            while let Some(e) = cause {
                write!(f, ": {e}")?;
                cause = e.source();
            }
        }
        Ok(())
    }
}

impl std::error::Error for ContextError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&*self.source)
    }
}

fn with_context(
    context: impl Display,
    source: impl std::error::Error + Send + Sync + 'static,
) -> Error {
    Error::Context(ContextError {
        context: context.to_string(),
        source: Box::new(source),
    })
}

impl Error {
    /// This error with what was being done when it happened.
    pub fn context(self, context: impl Display) -> Self {
        with_context(context, self)
    }
}

/// Adds what was being done to an error (or to a missing value).
pub trait Context<T> {
    /// The error, or `None` as an error, with `context`.
    fn context(self, context: impl Display) -> Result<T>;
    /// [`Context::context`] with the context computed only on error.
    fn with_context<D: Display, F: FnOnce() -> D>(self, f: F) -> Result<T>;
}

impl<T, E: std::error::Error + Send + Sync + 'static> Context<T> for std::result::Result<T, E> {
    fn context(self, context: impl Display) -> Result<T> {
        self.map_err(|e| with_context(context, e))
    }

    fn with_context<D: Display, F: FnOnce() -> D>(self, f: F) -> Result<T> {
        self.map_err(|e| with_context(f(), e))
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, context: impl Display) -> Result<T> {
        self.ok_or_else(|| Error::Invalid(context.to_string()))
    }

    fn with_context<D: Display, F: FnOnce() -> D>(self, f: F) -> Result<T> {
        self.ok_or_else(|| Error::Invalid(f().to_string()))
    }
}

/// Returns early with [`Error::Invalid`] and a formatted reason.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::Error::Invalid(format!($($arg)*)))
    };
}
pub(crate) use bail;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_alternate_form_shows_the_whole_chain() {
        let inner: Result<()> = Err(Error::Invalid("lambda must be positive".into()));
        let err = inner
            .context("my.toml: invalid controller config")
            .unwrap_err()
            .context("loading the controller");
        assert_eq!(err.to_string(), "loading the controller");
        assert_eq!(
            format!("{err:#}"),
            "loading the controller: my.toml: invalid controller config: lambda must be positive"
        );
        // The chain is there for anyhow too.
        let any = anyhow::Error::from(err);
        assert_eq!(any.chain().count(), 3);
        let missing: Result<u8> = None.context("no goal");
        assert_eq!(missing.unwrap_err().to_string(), "no goal");
    }
}
