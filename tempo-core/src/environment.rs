//! The environment trait: seeded reset, step, stage labels.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::observation::Observation;
use crate::spec::EnvSpec;

/// The stage of a task a step belongs to (free-space transport is easy; grasp, insertion, alignment
/// and pressing are hard). Reports and plots shade by it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stage {
    /// Label, for example `transport` or `insert`.
    pub name: Cow<'static, str>,
    /// Whether the stage is contact-rich / precision-critical.
    pub hard: bool,
}

impl Stage {
    /// An easy stage called `name`.
    pub const fn easy(name: &'static str) -> Self {
        Stage { name: Cow::Borrowed(name), hard: false }
    }

    /// A hard stage called `name`.
    pub const fn hard(name: &'static str) -> Self {
        Stage { name: Cow::Borrowed(name), hard: true }
    }
}

/// What one environment step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    /// Reward of this step.
    pub reward: f32,
    /// The episode ended (success or unrecoverable failure).
    pub done: bool,
    /// The task is solved.
    pub success: bool,
    /// The stage the environment is in after the step.
    pub stage: Stage,
}

/// An episodic environment. It owns its observation and updates it in place.
pub trait Environment: Send {
    /// Task, dimensions and step limit.
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode; the same seed gives the same episode.
    fn reset(&mut self, seed: u64) -> Result<()>;
    /// The current observation.
    fn observation(&self) -> &Observation;
    /// Applies one action of `spec().action_dim` values.
    fn step(&mut self, action: &[f32]) -> Result<StepOutcome>;
}

impl<E: Environment + ?Sized> Environment for Box<E> {
    fn spec(&self) -> &EnvSpec {
        (**self).spec()
    }
    fn reset(&mut self, seed: u64) -> Result<()> {
        (**self).reset(seed)
    }
    fn observation(&self) -> &Observation {
        (**self).observation()
    }
    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        (**self).step(action)
    }
}
