//! Action chunks and everything a model returns with them.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, check_finite};
use crate::spec::ModelSpec;

/// `horizon` future actions of `action_dim` values each, stored flat and row-major.
///
/// The constructor checks the shape and that every value is finite, so a chunk that exists is valid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionChunk {
    data: Vec<f32>,
    horizon: usize,
    action_dim: usize,
}

impl ActionChunk {
    /// Wraps `data` (length `horizon * action_dim`) as a chunk.
    ///
    /// Fails with [`Error::EmptyChunk`] when either size is zero, [`Error::Shape`] when the length
    /// does not match, and [`Error::NonFinite`] on NaN or infinity.
    pub fn new(data: Vec<f32>, horizon: usize, action_dim: usize) -> Result<Self> {
        if horizon == 0 || action_dim == 0 || data.is_empty() {
            return Err(Error::EmptyChunk);
        }
        if data.len() != horizon * action_dim {
            return Err(Error::Shape {
                what: format!("action chunk length for horizon {horizon} x action_dim {action_dim}"),
                expected: horizon * action_dim,
                got: data.len(),
                hint: "return exactly horizon * action_dim values, row-major by step",
            });
        }
        check_finite("action chunk", &data)?;
        Ok(ActionChunk { data, horizon, action_dim })
    }

    /// Number of actions.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Values per action.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Action `i`.
    ///
    /// # Panics
    /// When `i >= horizon()`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.data[i * self.action_dim..(i + 1) * self.action_dim]
    }

    /// Actions `start..end`, flat.
    ///
    /// # Panics
    /// When the range is out of `0..=horizon()`.
    pub fn steps(&self, start: usize, end: usize) -> &[f32] {
        &self.data[start * self.action_dim..end * self.action_dim]
    }

    /// All values, flat.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// The flat values.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }
}

impl<'de> Deserialize<'de> for ActionChunk {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        struct Raw {
            data: Vec<f32>,
            horizon: usize,
            action_dim: usize,
        }
        let raw = Raw::deserialize(d)?;
        ActionChunk::new(raw.data, raw.horizon, raw.action_dim).map_err(serde::de::Error::custom)
    }
}

/// The action-to-action self-attention of a WAM's action decoder: `size x size` weights, row-major,
/// row `i` = query action `i`, column `j` = key action `j`, averaged over layers and heads
/// (post-softmax, sliced to the action keys, not re-normalised). Auto-Horizon reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttentionMap {
    size: usize,
    weights: Vec<f32>,
}

impl AttentionMap {
    /// Wraps `size * size` non-negative, finite weights.
    pub fn new(weights: Vec<f32>, size: usize) -> Result<Self> {
        if weights.len() != size * size || size == 0 {
            return Err(Error::Shape {
                what: format!("attention map of {size} x {size} action tokens"),
                expected: size * size,
                got: weights.len(),
                hint: "return the square action-to-action block of the attention, row-major",
            });
        }
        check_finite("attention map", &weights)?;
        if let Some(index) = weights.iter().position(|w| *w < 0.0) {
            return Err(Error::NonFinite {
                what: "attention map (negative weight)".into(),
                index,
                value: weights[index],
            });
        }
        Ok(AttentionMap { size, weights })
    }

    /// Number of action tokens `p`.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Row `i` (query action `i`).
    pub fn row(&self, i: usize) -> &[f32] {
        &self.weights[i * self.size..(i + 1) * self.size]
    }

    /// All weights, row-major.
    pub fn as_slice(&self) -> &[f32] {
        &self.weights
    }
}

/// How long one model call took, as a remote model measures it: the client's round trip and what the
/// server reported (openpi's `server_timing` and `policy_timing`). Local models leave it out.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[non_exhaustive]
pub struct CallTiming {
    /// Milliseconds from sending the request to having the decoded response, on the client.
    pub round_trip_ms: f64,
    /// The server's `server_timing.infer_ms`: its time in the policy, transport excluded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub server_infer_ms: Option<f64>,
    /// The server's `server_timing.prev_total_ms`: its previous loop on this connection, from before
    /// receiving to after sending (absent on a connection's first response).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub server_prev_total_ms: Option<f64>,
    /// The policy wrapper's `policy_timing.infer_ms`, where the server sends one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy_infer_ms: Option<f64>,
}

impl CallTiming {
    /// A timing with the client's round trip only.
    pub fn new(round_trip_ms: f64) -> Self {
        CallTiming { round_trip_ms, ..CallTiming::default() }
    }

    /// Adds the server's `server_timing` values.
    pub fn with_server(mut self, infer_ms: Option<f64>, prev_total_ms: Option<f64>) -> Self {
        self.server_infer_ms = infer_ms;
        self.server_prev_total_ms = prev_total_ms;
        self
    }

    /// Adds the policy's `policy_timing.infer_ms`.
    pub fn with_policy(mut self, infer_ms: Option<f64>) -> Self {
        self.policy_infer_ms = infer_ms;
        self
    }
}

/// What one WAM call returns: the chunk to execute plus optional signals that monitors and rival
/// schemes read. Build it with [`ChunkOutput::new`] and the `with_*` methods.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct ChunkOutput {
    /// The chunk the executor runs (sample 0 when several were drawn).
    pub actions: ActionChunk,
    /// The model's observation features (a monitor may reuse them instead of encoding again).
    pub features: Option<Vec<f32>>,
    /// Action self-attention of the action decoder (for Auto-Horizon).
    pub attention: Option<AttentionMap>,
    /// Further independent samples for the same observation (for AAC); `actions` is sample 0.
    pub samples: Vec<ActionChunk>,
    /// How long the call took, where the model measures it (remote models do); the executor copies it
    /// into the chunk's record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing: Option<CallTiming>,
}

impl ChunkOutput {
    /// An output with actions only.
    pub fn new(actions: ActionChunk) -> Self {
        ChunkOutput { actions, features: None, attention: None, samples: Vec::new(), timing: None }
    }

    /// Adds observation features.
    pub fn with_features(mut self, features: Vec<f32>) -> Self {
        self.features = Some(features);
        self
    }

    /// Adds the action self-attention map.
    pub fn with_attention(mut self, attention: AttentionMap) -> Self {
        self.attention = Some(attention);
        self
    }

    /// Adds extra samples (beyond `actions`).
    pub fn with_samples(mut self, samples: Vec<ActionChunk>) -> Self {
        self.samples = samples;
        self
    }

    /// Adds the call's timing.
    pub fn with_timing(mut self, timing: CallTiming) -> Self {
        self.timing = Some(timing);
        self
    }

    /// Number of samples, `actions` included.
    pub fn num_samples(&self) -> usize {
        1 + self.samples.len()
    }

    /// Checks the output against the model's spec: action dim, horizon, samples' shapes, the attention
    /// map's size and finite features. The executor calls it on every output.
    pub fn validate(&self, spec: &ModelSpec) -> Result<()> {
        let a = &self.actions;
        if a.action_dim() != spec.action_dim {
            return Err(Error::Shape {
                what: format!("action dim of a chunk from model `{}`", spec.name),
                expected: spec.action_dim,
                got: a.action_dim(),
                hint: "the model must return actions of the dimension its spec declares",
            });
        }
        if a.horizon() > spec.horizon {
            return Err(Error::Shape {
                what: format!("horizon of a chunk from model `{}` (at most the spec's)", spec.name),
                expected: spec.horizon,
                got: a.horizon(),
                hint: "return at most spec.horizon actions per chunk",
            });
        }
        for s in &self.samples {
            if s.horizon() != a.horizon() || s.action_dim() != a.action_dim() {
                return Err(Error::Shape {
                    what: "length of an extra sample (must match sample 0)".into(),
                    expected: a.as_slice().len(),
                    got: s.as_slice().len(),
                    hint: "every sample must have the same horizon and action dim",
                });
            }
        }
        if let Some(att) = &self.attention
            && att.size() != a.horizon()
        {
            return Err(Error::Shape {
                what: "attention map size (one row per action)".into(),
                expected: a.horizon(),
                got: att.size(),
                hint: "slice the attention to the action tokens of this chunk",
            });
        }
        if let Some(f) = &self.features {
            check_finite("model features", f)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(action_dim: usize, horizon: usize) -> ModelSpec {
        ModelSpec::new("m", action_dim, horizon, horizon)
    }

    #[test]
    fn chunk_constructor_checks_shape_and_values() {
        let c = ActionChunk::new(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3, 2).unwrap();
        assert_eq!(c.action(1), &[3.0, 4.0]);
        assert_eq!(c.steps(1, 3), &[3.0, 4.0, 5.0, 6.0]);
        assert!(matches!(ActionChunk::new(vec![], 0, 2), Err(Error::EmptyChunk)));
        assert!(matches!(
            ActionChunk::new(vec![1.0; 5], 3, 2),
            Err(Error::Shape { expected: 6, got: 5, .. })
        ));
        assert!(matches!(
            ActionChunk::new(vec![1.0, f32::NAN], 1, 2),
            Err(Error::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            ActionChunk::new(vec![f32::INFINITY, 0.0], 2, 1),
            Err(Error::NonFinite { index: 0, .. })
        ));
    }

    #[test]
    fn deserialising_a_bad_chunk_fails() {
        let ok: ActionChunk = serde_json::from_str(r#"{"data":[1,2],"horizon":1,"action_dim":2}"#).unwrap();
        assert_eq!(ok.horizon(), 1);
        assert!(serde_json::from_str::<ActionChunk>(r#"{"data":[1,2],"horizon":2,"action_dim":2}"#).is_err());
    }

    #[test]
    fn validate_rejects_wrong_action_dim_and_bad_samples() {
        let out = ChunkOutput::new(ActionChunk::new(vec![0.0; 6], 3, 2).unwrap());
        assert!(out.validate(&spec(2, 3)).is_ok());
        let err = out.validate(&spec(3, 3)).unwrap_err();
        assert!(matches!(err, Error::Shape { expected: 3, got: 2, .. }), "{err}");
        assert!(out.validate(&spec(2, 2)).is_err());
        let bad = out.clone().with_samples(vec![ActionChunk::new(vec![0.0; 4], 2, 2).unwrap()]);
        assert!(bad.validate(&spec(2, 3)).is_err());
        let nan = out.clone().with_features(vec![f32::NAN]);
        assert!(matches!(nan.validate(&spec(2, 3)), Err(Error::NonFinite { .. })));
        let att = out.with_attention(AttentionMap::new(vec![0.25; 4], 2).unwrap());
        assert!(att.validate(&spec(2, 3)).is_err());
    }

    #[test]
    fn attention_map_checks_shape_and_sign() {
        assert!(AttentionMap::new(vec![0.5; 4], 2).is_ok());
        assert!(AttentionMap::new(vec![0.5; 3], 2).is_err());
        assert!(AttentionMap::new(vec![0.5, -0.1, 0.0, 1.0], 2).is_err());
    }
}
