//! Static descriptions: what a model produces, what an environment expects, which task runs.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// What a model produces. Schemes and the executor check themselves against it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct ModelSpec {
    /// Name used in reports.
    pub name: String,
    /// Values per action.
    pub action_dim: usize,
    /// Actions per chunk `H`.
    pub horizon: usize,
    /// The family's default execution horizon (fixed-k with this k is its native scheme).
    pub default_execution: usize,
    /// How many independent samples one call can return (1 = no extra samples).
    pub max_samples: usize,
    /// Whether outputs can carry the action self-attention map.
    pub attention: bool,
    /// Dimension of the observation features outputs carry, if any.
    pub feature_dim: Option<usize>,
    /// Whether a call honours [`crate::InferRequest::prefix`]: its chunk starts with the committed
    /// actions and continues them.
    #[serde(default)]
    pub inpainting: bool,
}

impl ModelSpec {
    /// A model that returns one sample, no attention and no features.
    pub fn new(name: impl Into<String>, action_dim: usize, horizon: usize, default_execution: usize) -> Self {
        ModelSpec {
            name: name.into(),
            action_dim,
            horizon,
            default_execution,
            max_samples: 1,
            attention: false,
            feature_dim: None,
            inpainting: false,
        }
    }

    /// Declares that one call can return up to `n` samples.
    pub fn with_max_samples(mut self, n: usize) -> Self {
        self.max_samples = n;
        self
    }

    /// Declares that outputs carry the action self-attention map.
    pub fn with_attention(mut self) -> Self {
        self.attention = true;
        self
    }

    /// Declares that outputs carry `dim` observation features.
    pub fn with_feature_dim(mut self, dim: usize) -> Self {
        self.feature_dim = Some(dim);
        self
    }

    /// Declares that calls honour a committed prefix ([`crate::InferRequest::prefix`]).
    pub fn with_inpainting(mut self) -> Self {
        self.inpainting = true;
        self
    }

    /// Checks that the sizes are usable.
    pub fn validate(&self) -> Result<()> {
        if self.action_dim == 0 {
            return Err(Error::config("model.action_dim", format!("of `{}` is 0: must be >= 1", self.name)));
        }
        if self.horizon == 0 {
            return Err(Error::config("model.horizon", format!("of `{}` is 0: must be >= 1", self.name)));
        }
        if self.default_execution == 0 || self.default_execution > self.horizon {
            return Err(Error::config(
                "model.default_execution",
                format!("of `{}` is {}: must be in 1..={}", self.name, self.default_execution, self.horizon),
            ));
        }
        if self.max_samples == 0 {
            return Err(Error::config("model.max_samples", "is 0: must be >= 1"));
        }
        Ok(())
    }
}

/// The task an episode runs: its id, instruction, setting and mean demonstration length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskInfo {
    /// Task id: the key of per-task calibration (`kappa_task`, `delta'`).
    pub task: String,
    /// Natural-language instruction.
    pub instruction: String,
    /// Evaluation setting (`clean`, `randomized`, ...), reported beside the task.
    pub setting: String,
    /// Mean demonstration length `T_bar`, in env steps.
    pub t_bar: f32,
}

impl TaskInfo {
    /// A task description.
    pub fn new(
        task: impl Into<String>,
        instruction: impl Into<String>,
        setting: impl Into<String>,
        t_bar: f32,
    ) -> Self {
        TaskInfo { task: task.into(), instruction: instruction.into(), setting: setting.into(), t_bar }
    }

    /// Fails with [`Error::InvalidTBar`] unless `t_bar` is positive and finite.
    pub fn validate(&self) -> Result<()> {
        if self.t_bar.is_finite() && self.t_bar > 0.0 {
            Ok(())
        } else {
            Err(Error::InvalidTBar { task: self.task.clone(), value: self.t_bar })
        }
    }
}

/// What an environment expects and shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct EnvSpec {
    /// The task this environment runs.
    pub task: TaskInfo,
    /// Length of `Observation::state`.
    pub state_dim: usize,
    /// Values per action.
    pub action_dim: usize,
    /// Episode step limit.
    pub max_steps: usize,
}

impl EnvSpec {
    /// An environment description.
    pub fn new(task: TaskInfo, state_dim: usize, action_dim: usize, max_steps: usize) -> Self {
        EnvSpec { task, state_dim, action_dim, max_steps }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_bar_must_be_positive_and_finite() {
        for bad in [0.0, -3.0, f32::NAN, f32::INFINITY] {
            let err = TaskInfo::new("t", "i", "clean", bad).validate().unwrap_err();
            assert!(matches!(err, Error::InvalidTBar { .. }));
            assert!(err.to_string().contains("T_bar must be a positive"));
        }
        assert!(TaskInfo::new("t", "i", "clean", 80.0).validate().is_ok());
    }

    #[test]
    fn model_spec_validation_names_the_field() {
        assert!(ModelSpec::new("m", 2, 32, 24).validate().is_ok());
        let err = ModelSpec::new("m", 2, 32, 40).validate().unwrap_err();
        assert!(err.to_string().contains("model.default_execution"), "{err}");
        assert!(ModelSpec::new("m", 0, 32, 24).validate().is_err());
    }
}
