//! The model card: the JSON file beside an exported model that says what it is and how to feed it.
//!
//! The format is documented in `docs/ZOO.md`. [`ModelCard::load`] validates the card itself;
//! [`ModelCard::weights`] checks that a weight file exists and matches the hash the card recorded,
//! so a missing or truncated file is reported before a runtime tries to parse it.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result};

use crate::files::{hex_sha256, read_card_file, verified_file};
use crate::graph::Part;
use crate::runtime::Runtime;

/// The `format` every card this crate reads carries.
pub const CARD_FORMAT: &str = "tempowam-model-card/1";
/// The card's file name inside a model folder.
pub const CARD_FILE: &str = "card.json";

/// A model family: the architecture and I/O convention a card follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    /// FastWAM-style: flow-matching action decoder with attention, features, samples.
    Fastwam,
    /// Motus-style: latent-action model with a GRU decoder, deterministic.
    Motus,
}

impl Family {
    /// Output tensor names of the full model, in order.
    pub fn outputs(self) -> &'static [&'static str] {
        match self {
            Family::Fastwam => &["actions", "features", "attention", "future_states"],
            Family::Motus => &["actions", "features", "latent"],
        }
    }
}

impl fmt::Display for Family {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Family::Fastwam => "fastwam",
            Family::Motus => "motus",
        })
    }
}

/// Mean and standard deviation per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stats {
    /// Mean per dimension.
    pub mean: Vec<f32>,
    /// Standard deviation per dimension (population).
    pub std: Vec<f32>,
}

/// How states and actions are scaled around the graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    /// Lower bound of the scale (dimensions that never vary would divide by zero).
    pub std_floor: f32,
    /// State statistics.
    pub state: Stats,
    /// Action statistics.
    pub action: Stats,
}

impl Normalization {
    /// `(state - mean) / max(std, std_floor)` into `out`.
    pub fn normalize_state(&self, state: &[f32], out: &mut [f32]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = (state[i] - self.state.mean[i]) / self.state.std[i].max(self.std_floor);
        }
    }

    /// `(action - mean) / max(std, std_floor)`, in place, over a flat `[.., action_dim]` buffer:
    /// the inverse of [`denormalize_actions`](Self::denormalize_actions).
    pub fn normalize_actions(&self, actions: &mut [f32]) {
        let d = self.action.mean.len();
        for (i, a) in actions.iter_mut().enumerate() {
            let j = i % d;
            *a = (*a - self.action.mean[j]) / self.action.std[j].max(self.std_floor);
        }
    }

    /// `action_n * max(std, std_floor) + mean`, in place, over a flat `[.., action_dim]` buffer.
    pub fn denormalize_actions(&self, actions: &mut [f32]) {
        let d = self.action.mean.len();
        for (i, a) in actions.iter_mut().enumerate() {
            let j = i % d;
            *a = *a * self.action.std[j].max(self.std_floor) + self.action.mean[j];
        }
    }
}

/// Weight files of one part, relative to the card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardFiles {
    /// TorchScript module (tch).
    pub torchscript: String,
    /// Single-file ONNX graph, opset 17 (ort).
    pub onnx: String,
    /// Safetensors weights with PyTorch `state_dict` names (burn).
    pub safetensors: String,
}

impl CardFiles {
    /// The file `runtime` loads (`None` for `fused`, which runs no model).
    pub fn for_runtime(&self, runtime: Runtime) -> Option<&str> {
        match runtime {
            Runtime::Tch => Some(&self.torchscript),
            Runtime::Ort => Some(&self.onnx),
            Runtime::Burn(_) => Some(&self.safetensors),
            Runtime::Fused => None,
        }
    }
}

/// The separately exported observation encoder (FastWAM-style only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderCard {
    /// Input tensor names (`state`, `task`).
    pub inputs: Vec<String>,
    /// Output tensor names (`features`).
    pub outputs: Vec<String>,
    /// Its weight files.
    pub files: CardFiles,
}

/// Sizes of the FastWAM-style architecture (`docs/ZOO.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FastWamArch {
    /// Model width.
    pub d: usize,
    /// Attention heads.
    pub heads: usize,
    /// Decoder layers.
    pub layers: usize,
    /// Context tokens (observation tokens plus one instruction token).
    pub ctx: usize,
    /// Hidden width of the encoder and the future-state head.
    pub enc_hidden: usize,
    /// Hidden width of the decoder MLPs.
    pub mlp_hidden: usize,
    /// Euler steps of the flow-matching head.
    pub flow_steps: usize,
    /// The (1-based) Euler step whose self-attention is returned.
    pub attention_step: usize,
    /// Predicted future states.
    pub future: usize,
    /// Side in pixels of the square RGB image the encoder also reads through its CNN; 0 (the
    /// default) for a state-only model.
    #[serde(default)]
    pub image: usize,
    /// Channels of the CNN's first convolution (the others have twice as many).
    #[serde(default = "default_cnn")]
    pub cnn: usize,
    /// The most committed actions the model was trained to continue (training-time action
    /// conditioning: a prefix of up to this many actions held clean at flow time 1, the loss on
    /// the rest); 0 (the default) for a model trained without.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub prefix_conditioning: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

fn unit_scale() -> f32 {
    1.0
}

fn is_unit_scale(v: &f32) -> bool {
    *v == 1.0
}

fn default_cnn() -> usize {
    16
}

/// Sizes of the Motus-style architecture (`docs/ZOO.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotusArch {
    /// Hidden width of the encoder.
    pub enc_hidden: usize,
    /// Feature dimension.
    pub feature: usize,
    /// Latent action dimension.
    pub latent: usize,
    /// GRU hidden size.
    pub gru_hidden: usize,
}

/// A model card (see `docs/ZOO.md`). A field it does not know is an error, at every level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    /// Always [`CARD_FORMAT`].
    pub format: String,
    /// Name used in reports.
    pub name: String,
    /// Architecture family.
    pub family: Family,
    /// Actions per chunk.
    pub horizon: usize,
    /// The family's default execution horizon.
    pub default_execution: usize,
    /// Scale of the flow-matching head's initial noise at inference (FastWAM-style only): 1 samples
    /// the training prior `N(0, I)`, smaller values sample closer to the mode, 0 is deterministic.
    /// Every sample of a call uses it, AAC's included.
    #[serde(default = "unit_scale", skip_serializing_if = "is_unit_scale")]
    pub noise_scale: f32,
    /// State values the model reads.
    pub state_dim: usize,
    /// Action values the model writes.
    pub action_dim: usize,
    /// Dimension of the `features` output.
    pub feature_dim: usize,
    /// Instructions of the one-hot task input, in order.
    pub instructions: Vec<String>,
    /// Architecture sizes (family-specific).
    pub arch: serde_json::Value,
    /// Normalisation statistics.
    pub normalization: Normalization,
    /// Input tensor names, in order.
    pub inputs: Vec<String>,
    /// Output tensor names, in order.
    pub outputs: Vec<String>,
    /// Weight files of the full model.
    pub files: CardFiles,
    /// The observation encoder alone, if exported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder: Option<EncoderCard>,
    /// SHA-256 (hex) of every weight file, by file name.
    #[serde(default)]
    pub sha256: BTreeMap<String, String>,
    /// How the model was trained (datasets, seed, time, loss).
    #[serde(default)]
    pub training: serde_json::Value,
    /// The folder the card was read from.
    #[serde(skip)]
    dir: PathBuf,
    /// SHA-256 of the card file's bytes.
    #[serde(skip)]
    hash: String,
}

impl ModelCard {
    /// Reads and validates the card at `path` (the `card.json` itself or its folder).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (file, bytes) = read_card_file(path.as_ref(), CARD_FILE, "cannot read model card")?;
        let mut card: ModelCard = serde_json::from_slice(&bytes).map_err(|e| {
            Error::model_file_caused_by(&file, "is not a valid model card; see docs/ZOO.md for the format", e)
        })?;
        card.dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
        card.hash = hex_sha256(&bytes);
        card.validate().map_err(|reason| Error::model_file(&file, reason))?;
        Ok(card)
    }

    /// The folder the card lives in (weight files are relative to it).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// SHA-256 (hex) of the card file: the key of anything derived from this model (feature caches).
    pub fn hash(&self) -> &str {
        &self.hash
    }

    /// The FastWAM-style sizes; an error for another family.
    pub fn fastwam_arch(&self) -> Result<FastWamArch> {
        self.arch_as(Family::Fastwam)
    }

    /// The Motus-style sizes; an error for another family.
    pub fn motus_arch(&self) -> Result<MotusArch> {
        self.arch_as(Family::Motus)
    }

    fn arch_as<T: for<'de> Deserialize<'de>>(&self, family: Family) -> Result<T> {
        if self.family != family {
            return Err(Error::model_file(
                self.dir.join(CARD_FILE),
                format!("is a {} card, not {family}", self.family),
            ));
        }
        serde_json::from_value(self.arch.clone()).map_err(|e| {
            Error::model_file_caused_by(
                self.dir.join(CARD_FILE),
                format!("`arch` does not describe a {family} model; see docs/ZOO.md for its keys"),
                e,
            )
        })
    }

    /// Checks the card against an environment's state and action sizes.
    pub fn check_env(&self, state_dim: usize, action_dim: usize) -> Result<()> {
        if self.state_dim != state_dim {
            return Err(Error::Shape {
                what: format!("state_dim of model card `{}`", self.name),
                expected: state_dim,
                got: self.state_dim,
                hint: "the model was trained on another environment: retrain it on this environment's demonstrations",
            });
        }
        if self.action_dim != action_dim {
            return Err(Error::Shape {
                what: format!("action_dim of model card `{}`", self.name),
                expected: action_dim,
                got: self.action_dim,
                hint: "the model was trained on another environment: retrain it on this environment's demonstrations",
            });
        }
        Ok(())
    }

    /// Index of `instruction` in the one-hot task input.
    pub fn task_index(&self, instruction: &str) -> Result<usize> {
        self.instructions.iter().position(|i| i == instruction).ok_or_else(|| {
            Error::config(
                "task",
                format!(
                    "instruction {instruction:?} is not one model `{}` was trained on ({:?}); retrain with demonstrations of that task",
                    self.name, self.instructions
                ),
            )
        })
    }

    /// Side of the square RGB image the model reads (input `image`, `[B, 3, side, side]`, values
    /// `byte / 255`), or `None` for a state-only model.
    pub fn image_side(&self) -> Option<usize> {
        match self.family {
            Family::Fastwam => self.fastwam_arch().ok().map(|a| a.image).filter(|&s| s > 0),
            Family::Motus => None,
        }
    }

    /// The observation inputs every part reads first: `state`, `task` and, for an image model,
    /// `image`.
    pub fn observation_inputs(&self) -> &'static [&'static str] {
        if self.image_side().is_some() { &["state", "task", "image"] } else { &["state", "task"] }
    }

    /// Input tensor names of the full model, in order (`docs/ZOO.md`).
    pub fn model_inputs(&self) -> Vec<&'static str> {
        let mut names = self.observation_inputs().to_vec();
        if self.family == Family::Fastwam {
            names.push("noise");
        }
        names
    }

    /// Input and output names and weight files of `part`.
    pub fn part(&self, part: Part) -> Result<(&[String], &[String], &CardFiles)> {
        match part {
            Part::Model => Ok((&self.inputs, &self.outputs, &self.files)),
            Part::Encoder => self.encoder.as_ref().map(|e| (&e.inputs[..], &e.outputs[..], &e.files)).ok_or_else(|| {
                Error::model_file(
                    self.dir.join(CARD_FILE),
                    format!("model `{}` has no separately exported encoder; export it with python/train_wam.py", self.name),
                )
            }),
        }
    }

    /// The weight file `runtime` loads for `part`, after checking that it exists and matches its hash.
    pub fn weights(&self, part: Part, runtime: Runtime) -> Result<PathBuf> {
        let (_, _, files) = self.part(part)?;
        let name = files.for_runtime(runtime).ok_or_else(|| {
            Error::config(
                "runtime",
                format!(
                    "is {runtime} for model `{}`: {runtime} runs a monitor's step graph only; run the model on ort, tch or burn",
                    self.name
                ),
            )
        })?;
        let path = self.dir.join(name);
        verified_file(
            path,
            self.sha256.get(name),
            &format!(
                "is missing; it is listed in {CARD_FILE} for the {runtime} runtime: restore it or re-export the model"
            ),
            "re-export the model",
        )
    }

    fn validate(&self) -> std::result::Result<(), String> {
        if self.format != CARD_FORMAT {
            return Err(format!("has format {:?}; this version reads {CARD_FORMAT:?}", self.format));
        }
        if self.horizon == 0 || self.default_execution == 0 || self.default_execution > self.horizon {
            return Err(format!(
                "horizon {} / default_execution {}: need 1 <= default_execution <= horizon",
                self.horizon, self.default_execution
            ));
        }
        if self.state_dim == 0 || self.action_dim == 0 || self.feature_dim == 0 {
            return Err("state_dim, action_dim and feature_dim must be >= 1".into());
        }
        if !(self.noise_scale.is_finite() && self.noise_scale >= 0.0) {
            return Err(format!("noise_scale is {}: must be finite and >= 0", self.noise_scale));
        }
        if self.noise_scale != 1.0 && self.family != Family::Fastwam {
            return Err(format!(
                "noise_scale is {}: only a flow-matching (fastwam) model samples noise; remove the field",
                self.noise_scale
            ));
        }
        if self.instructions.is_empty() {
            return Err("lists no instructions: a model needs at least one task".into());
        }
        let n = &self.normalization;
        for (what, stats, dim) in
            [("state", &n.state, self.state_dim), ("action", &n.action, self.action_dim)]
        {
            if stats.mean.len() != dim || stats.std.len() != dim {
                return Err(format!(
                    "normalization.{what} has {} means and {} stds, but {what}_dim is {dim}",
                    stats.mean.len(),
                    stats.std.len()
                ));
            }
            if stats.mean.iter().chain(&stats.std).any(|v| !v.is_finite()) {
                return Err(format!("normalization.{what} holds a non-finite value"));
            }
        }
        if !(n.std_floor.is_finite() && n.std_floor > 0.0) {
            return Err(format!("normalization.std_floor is {}: must be positive", n.std_floor));
        }
        fn names(v: &[String]) -> Vec<&str> {
            v.iter().map(String::as_str).collect()
        }
        match self.family {
            Family::Fastwam => {
                let a = self.fastwam_arch().map_err(|e| e.to_string())?;
                if a.image > 0 && (a.image % 16 != 0 || a.cnn == 0) {
                    return Err(format!(
                        "arch.image {} / arch.cnn {}: the image side must be a multiple of 16 (the CNN halves it four times) and cnn >= 1",
                        a.image, a.cnn
                    ));
                }
                if a.d != self.feature_dim || a.heads == 0 || a.d % a.heads != 0 || a.ctx < 2 {
                    return Err(format!(
                        "arch {a:?} is inconsistent: need d = feature_dim, d divisible by heads, ctx >= 2"
                    ));
                }
                if a.attention_step == 0 || a.attention_step > a.flow_steps {
                    return Err(format!(
                        "arch.attention_step {} must be in 1..={}",
                        a.attention_step, a.flow_steps
                    ));
                }
                if a.prefix_conditioning >= self.horizon {
                    return Err(format!(
                        "arch.prefix_conditioning {} must be below the horizon {}",
                        a.prefix_conditioning, self.horizon
                    ));
                }
            }
            Family::Motus => {
                let a = self.motus_arch().map_err(|e| e.to_string())?;
                if a.feature != self.feature_dim {
                    return Err(format!(
                        "arch.feature {} differs from feature_dim {}",
                        a.feature, self.feature_dim
                    ));
                }
            }
        }
        let want_inputs = self.model_inputs();
        if names(&self.inputs) != want_inputs || names(&self.outputs) != self.family.outputs() {
            return Err(format!(
                "lists inputs {:?} and outputs {:?}; this {} model has inputs {want_inputs:?} and outputs {:?} (docs/ZOO.md)",
                self.inputs,
                self.outputs,
                self.family,
                self.family.outputs()
            ));
        }
        let want_inputs = self.observation_inputs();
        if let Some(e) = &self.encoder
            && (names(&e.inputs) != want_inputs || names(&e.outputs) != ["features"])
        {
            return Err(format!(
                "encoder lists inputs {:?} and outputs {:?}; this model's encoder has inputs {want_inputs:?} and outputs [\"features\"]",
                e.inputs, e.outputs
            ));
        }
        Ok(())
    }
}
