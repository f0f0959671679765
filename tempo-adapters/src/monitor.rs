//! The recurrent progress monitor as a [`tempo_core::ProgressMonitor`], on any runtime.
//!
//! The network runs one decision per call as the step graph of `docs/MONITOR.md` (burn, libtorch
//! or ONNX Runtime, from the same trained weights); this adapter builds the step's inputs from the
//! query and carries the recurrent state through the episode, across chunks.
//!
//! Features come from the backbone (`shared`: the chunk's [`tempo_core::ChunkOutput::features`]) or
//! from the encoder of the model the monitor was trained with (`own`), which the monitor then runs
//! on the current observation itself: that is what lets a monitor trained on FastWAM-style features
//! run beside the Motus-style backbone.

use std::path::Path;

use tempo_backends::{
    FeatureSource, Graph, MonitorCard, Precision, Runtime, RuntimeOptions, StepInput, open_monitor_step,
};
use tempo_core::{Error, MonitorQuery, ProgressMonitor, Result, check_finite};

use crate::zoo::FeatureEncoder;

/// A trained RPM with its runtime, its feature source and its recurrent state.
pub struct RpmMonitor {
    card: MonitorCard,
    step: Box<dyn Graph>,
    encoder: Option<FeatureEncoder>,
    state: Vec<f32>,
}

impl RpmMonitor {
    /// Loads the monitor at `dir` on `runtime`, with the feature source its card names; `source`
    /// overrides it (`Own` needs the card's `features.encoder` folder, relative to the working
    /// directory or absolute; the encoder runs on `runtime` too, or on ort, burn or tch where
    /// `runtime` is `fused`, which runs the monitor's step only).
    pub fn open(
        dir: impl AsRef<Path>,
        runtime: Runtime,
        opts: RuntimeOptions,
        source: Option<FeatureSource>,
    ) -> Result<Self> {
        Self::open_at(dir, runtime, opts, source, None)
    }

    /// [`RpmMonitor::open`] with the step graph at `precision` instead of the card's own
    /// (`precision` in `monitor.json`, `fp32` when absent); a precision `runtime` cannot run is an
    /// error naming the runtimes that can.
    pub fn open_at(
        dir: impl AsRef<Path>,
        runtime: Runtime,
        opts: RuntimeOptions,
        source: Option<FeatureSource>,
        precision: Option<Precision>,
    ) -> Result<Self> {
        let mut card = MonitorCard::load(dir)?;
        if let Some(p) = precision {
            card = card.with_precision(p);
        }
        let step = open_monitor_step(&card, runtime, opts)?;
        let encoder = match source.unwrap_or(card.features.source) {
            FeatureSource::Shared => None,
            FeatureSource::Own => {
                let enc = FeatureEncoder::open(&card.features.encoder, encoder_runtime(runtime)?, opts)?;
                if enc.card().hash() != card.features.model_card_sha256 {
                    return Err(Error::model_file(
                        enc.card().dir().join("card.json"),
                        format!(
                            "is not the model monitor `{}` was trained with (its card hash differs from the monitor card's features.model_card_sha256): point features.encoder at that model, or retrain the monitor",
                            card.name
                        ),
                    ));
                }
                Some(enc)
            }
        };
        Self::with_step(card, step, encoder)
    }

    /// Wraps an already loaded step graph (and optional encoder) of `card`.
    pub fn with_step(
        card: MonitorCard,
        step: Box<dyn Graph>,
        encoder: Option<FeatureEncoder>,
    ) -> Result<Self> {
        if let Some(e) = &encoder
            && e.dim() != card.config.feature_dim
        {
            return Err(Error::Shape {
                what: format!("features of encoder `{}` for monitor `{}`", e.card().name, card.name),
                expected: card.config.feature_dim,
                got: e.dim(),
                hint: "the encoder is not the one the monitor was trained with",
            });
        }
        let state = vec![0.0; card.state_dim()];
        Ok(RpmMonitor { card, step, encoder, state })
    }

    /// The monitor card.
    pub fn card(&self) -> &MonitorCard {
        &self.card
    }

    /// Whether this monitor computes its own features.
    pub fn own_encoding(&self) -> bool {
        self.encoder.is_some()
    }
}

/// The runtime a monitor's own encoder runs on: the monitor's, unless that runs no model (`fused`,
/// which runs the step only); then the first of ort, burn and tch this build contains.
fn encoder_runtime(runtime: Runtime) -> Result<Runtime> {
    if runtime.runs_models() {
        return Ok(runtime);
    }
    [Runtime::Ort, Runtime::Burn(tempo_backends::BurnDevice::Flex), Runtime::Tch]
        .into_iter()
        .find(|r| r.compiled_in())
        .ok_or_else(|| {
            Error::config(
                "source",
                format!("is own with the {runtime} runtime, whose step needs the encoder on ort, burn or tch, and this build has none: rebuild with `--features ort`, or use shared features"),
            )
        })
}

impl ProgressMonitor for RpmMonitor {
    fn reset(&mut self) {
        self.state.fill(0.0);
    }

    fn estimate(&mut self, q: &MonitorQuery<'_>) -> Result<f32> {
        let cfg = &self.card.config;
        let features = match &mut self.encoder {
            Some(enc) => enc.encode(q.obs)?,
            None => q
                .features
                .ok_or_else(|| Error::Capability {
                    scheme: "tempowam".into(),
                    model: "(backbone)".into(),
                    need: format!(
                        "observation features for monitor `{}` (shared source); attach the monitor with own encoding instead",
                        self.card.name
                    ),
                })?
                .to_vec(),
        };
        if features.len() != cfg.feature_dim {
            return Err(Error::Shape {
                what: format!("observation features for monitor `{}`", self.card.name),
                expected: cfg.feature_dim,
                got: features.len(),
                hint: "the backbone's features are not the ones the monitor was trained on: use own encoding (features.source = \"own\") or retrain the monitor on this backbone",
            });
        }
        if q.action_dim != cfg.action_dim || q.n_t == 0 || q.n_t > cfg.n_max {
            return Err(Error::Shape {
                what: format!(
                    "candidate slice for monitor `{}` (n_t = {}, action_dim {})",
                    self.card.name, q.n_t, q.action_dim
                ),
                expected: cfg.action_dim,
                got: q.action_dim,
                hint: "the monitor takes slices of 1..=n_max actions of the action_dim it was trained on",
            });
        }
        let task = self.card.task_index(&q.task.instruction)?;
        let inputs = StepInput {
            features,
            slice: q.slice().to_vec(),
            n_t: q.n_t,
            v_prev: q.v_prev,
            t: q.t,
            task,
            state: self.state.clone(),
        }
        .tensors(cfg);
        let mut out = self.step.run(&inputs)?;
        if out.len() != 2 {
            return Err(Error::Shape {
                what: format!("outputs of monitor `{}`'s step graph", self.card.name),
                expected: 2,
                got: out.len(),
                hint: "the step graph must return v and state_next (docs/MONITOR.md)",
            });
        }
        out[0].expect_shape("v", &[1, 1])?;
        out[1].expect_shape("state_next", &[1, inputs[6].data.len()])?;
        check_finite(&format!("state_next of monitor `{}`", self.card.name), &out[1].data)?;
        self.state = std::mem::take(&mut out[1].data);
        Ok(out[0].data[0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tempo_backends::BurnDevice;

    #[test]
    fn the_encoder_runs_on_the_monitor_s_runtime_unless_that_runs_no_model() {
        for r in [Runtime::Ort, Runtime::Tch, Runtime::Burn(BurnDevice::Ndarray)] {
            assert_eq!(encoder_runtime(r).unwrap(), r);
        }
        let first = [Runtime::Ort, Runtime::Burn(BurnDevice::Flex), Runtime::Tch]
            .into_iter()
            .find(|r| r.compiled_in());
        match (encoder_runtime(Runtime::Fused), first) {
            (Ok(r), Some(want)) => assert_eq!(r, want),
            (Err(e), None) => assert!(e.to_string().contains("rebuild with `--features ort`"), "{e}"),
            (got, want) => panic!("{got:?} for {want:?}"),
        }
    }
}
