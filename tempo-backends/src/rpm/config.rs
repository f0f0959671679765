//! The sizes of the recurrent progress monitor (`docs/MONITOR.md`, "Network"), serialised as the
//! monitor card's `config` object.

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result};

/// The recurrent core of the RPM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Core {
    /// A GRU cell (`torch.nn.GRUCell`, gates r, z, n): state `h`, `S = d`.
    #[default]
    Gru,
    /// An LSTM cell (`torch.nn.LSTMCell`, gates i, f, g, o), the ablation: state `concat(h, c)`,
    /// `S = 2d`.
    Lstm,
}

impl Core {
    /// The number of gates, i.e. how many `d`-row blocks the fused weights hold.
    pub fn gates(self) -> usize {
        match self {
            Core::Gru => 3,
            Core::Lstm => 4,
        }
    }

    /// The card's name of the core (`gru`, `lstm`).
    pub fn name(self) -> &'static str {
        match self {
            Core::Gru => "gru",
            Core::Lstm => "lstm",
        }
    }
}

/// The sizes of an RPM: the monitor card's `config` object.
///
/// ```json
/// { "feature_dim": 128, "d": 352, "hh": 704, "n_max": 32, "t_max": 64, "tasks": 8,
///   "action_dim": 5, "core": "gru" }
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RpmConfig {
    /// Observation feature dimension `F`.
    pub feature_dim: usize,
    /// Model width `d`.
    pub d: usize,
    /// Head hidden width `hh`.
    pub hh: usize,
    /// The longest candidate slice `n_max` (`len_emb` has `n_max + 1` rows).
    pub n_max: usize,
    /// Number of position embeddings `t_max` (decision indices are clamped to `t_max - 1`).
    pub t_max: usize,
    /// Number of tasks `T`.
    pub tasks: usize,
    /// Action values per env step `A`.
    pub action_dim: usize,
    /// The recurrent core.
    #[serde(default)]
    pub core: Core,
}

impl RpmConfig {
    /// The paper's monitor: `d = 352`, `hh = 704`, `n_max = 32`, `t_max = 64`, GRU core.
    pub fn paper(feature_dim: usize, tasks: usize, action_dim: usize) -> Self {
        RpmConfig { feature_dim, d: 352, hh: 704, n_max: 32, t_max: 64, tasks, action_dim, core: Core::Gru }
    }

    /// A small monitor for tests: `d = 32`, `hh = 32`, otherwise as [`RpmConfig::paper`].
    pub fn small(feature_dim: usize, tasks: usize, action_dim: usize) -> Self {
        RpmConfig { d: 32, hh: 32, ..Self::paper(feature_dim, tasks, action_dim) }
    }

    /// With model width `d`.
    pub fn with_d(mut self, d: usize) -> Self {
        self.d = d;
        self
    }

    /// With head hidden width `hh`.
    pub fn with_hh(mut self, hh: usize) -> Self {
        self.hh = hh;
        self
    }

    /// With the longest slice `n_max`.
    pub fn with_n_max(mut self, n_max: usize) -> Self {
        self.n_max = n_max;
        self
    }

    /// With `t_max` position embeddings.
    pub fn with_t_max(mut self, t_max: usize) -> Self {
        self.t_max = t_max;
        self
    }

    /// With `tasks` tasks.
    pub fn with_tasks(mut self, tasks: usize) -> Self {
        self.tasks = tasks;
        self
    }

    /// With feature dimension `feature_dim`.
    pub fn with_feature_dim(mut self, feature_dim: usize) -> Self {
        self.feature_dim = feature_dim;
        self
    }

    /// With `action_dim` action values.
    pub fn with_action_dim(mut self, action_dim: usize) -> Self {
        self.action_dim = action_dim;
        self
    }

    /// With the recurrent core `core`.
    pub fn with_core(mut self, core: Core) -> Self {
        self.core = core;
        self
    }

    /// The size `S` of the carried state: `d` for gru, `2d` for lstm (`concat(h, c)`).
    pub fn state_dim(&self) -> usize {
        match self.core {
            Core::Gru => self.d,
            Core::Lstm => 2 * self.d,
        }
    }

    /// The number of parameters, in closed form (equals the module's count).
    pub fn num_params(&self) -> usize {
        let (f, d, hh, a, g) = (self.feature_dim, self.d, self.hh, self.action_dim, self.core.gates());
        let linear = |i: usize, o: usize| i * o + o;
        let rnn = |i: usize, gates: usize| gates * d * (i + d) + 2 * gates * d;
        linear(f, d) + linear(d, d)            // obs
            + rnn(a, 3)                        // act_gru
            + (self.n_max + 1) * d             // len_emb
            + d                                // e0
            + linear(1, d) + linear(d, d)      // v
            + self.t_max * d                   // pos_emb
            + rnn(d, g)                        // core
            + self.tasks * d                   // task_emb
            + linear(3 * d, hh) + linear(hh, 1) // head
    }

    /// Fails with [`Error::Config`] naming the first size that is zero.
    pub fn validate(&self) -> Result<()> {
        for (field, value) in [
            ("feature_dim", self.feature_dim),
            ("d", self.d),
            ("hh", self.hh),
            ("n_max", self.n_max),
            ("t_max", self.t_max),
            ("tasks", self.tasks),
            ("action_dim", self.action_dim),
        ] {
            if value == 0 {
                return Err(Error::config(format!("monitor.config.{field}"), "is 0; it must be at least 1"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_serialises_as_the_monitor_card_object() {
        let cfg = RpmConfig::paper(128, 8, 5);
        let json = serde_json::to_value(cfg).unwrap();
        assert_eq!(
            json,
            serde_json::json!({ "feature_dim": 128, "d": 352, "hh": 704, "n_max": 32, "t_max": 64, "tasks": 8,
                                "action_dim": 5, "core": "gru" })
        );
        let back: RpmConfig = serde_json::from_value(json).unwrap();
        assert_eq!(back, cfg);
        let lstm: RpmConfig = serde_json::from_str(
            r#"{"feature_dim": 4, "d": 32, "hh": 32, "n_max": 8, "t_max": 16, "tasks": 2, "action_dim": 5, "core": "lstm"}"#,
        )
        .unwrap();
        assert_eq!(lstm, RpmConfig::small(4, 2, 5).with_n_max(8).with_t_max(16).with_core(Core::Lstm));
        assert_eq!(lstm.state_dim(), 64);
        let e = serde_json::from_str::<RpmConfig>(
            r#"{"feature_dim": 4, "d": 32, "hh": 32, "n_max": 8, "t_max": 16, "tasks": 2, "action_dim": 5, "width": 1}"#,
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown field `width`"), "{e}");
    }

    #[test]
    fn validate_names_the_zero_field() {
        assert!(RpmConfig::small(8, 2, 5).validate().is_ok());
        let e = RpmConfig::small(8, 0, 5).validate().unwrap_err().to_string();
        assert!(e.contains("`monitor.config.tasks` is 0"), "{e}");
    }

    #[test]
    fn closed_form_parameter_counts() {
        // small(8, 2, 5), d = 32, hh = 32, n_max = 32, t_max = 64:
        // obs 8*32+32 + 32*32+32 = 1344; act_gru 96*(5+32) + 2*96 = 3744; len_emb 33*32 = 1056;
        // e0 32; v 32+32 + 1056 = 1120; pos_emb 64*32 = 2048; core 96*64 + 192 = 6336;
        // task_emb 2*32 = 64; head 96*32+32 + 32+1 = 3137. Sum 18881.
        assert_eq!(RpmConfig::small(8, 2, 5).num_params(), 18881);
        // The LSTM core has 4 gate blocks: 128*64 + 256 = 8448 instead of 6336.
        assert_eq!(RpmConfig::small(8, 2, 5).with_core(Core::Lstm).num_params(), 18881 - 6336 + 8448);
        // paper(128, 8, 5): 45408 + 124256 + 379104 + 11616 + 352 + 704 + 124256 + 22528 + 745536
        // + 2816 + 744128 + 705.
        assert_eq!(RpmConfig::paper(128, 8, 5).num_params(), 2_201_409);
    }
}
