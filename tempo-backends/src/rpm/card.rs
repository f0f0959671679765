//! The monitor card: the JSON file beside a trained progress monitor (`docs/MONITOR.md`, "Files").

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result, write_atomic};

use crate::files::{file_sha256, hex_sha256, read_card_file, verified_file};
use crate::graph::{Graph, Tensor};
use crate::open::{Exported, open};
use crate::rpm::{Precision, RpmConfig};
use crate::runtime::{Runtime, RuntimeOptions};

/// The `format` every monitor card carries.
pub const MONITOR_FORMAT: &str = "tempowam-monitor-card/1";
/// The card's file name inside a monitor folder.
pub const MONITOR_FILE: &str = "monitor.json";
/// Input names of the one-decision step graph, in order.
pub const STEP_INPUTS: [&str; 7] = ["features", "slice", "first", "v_prev", "t", "task", "state"];
/// Output names of the step graph, in order.
pub const STEP_OUTPUTS: [&str; 2] = ["v", "state_next"];

/// Where the monitor's observation features come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureSource {
    /// The backbone's own features, returned with every chunk (no extra encoding).
    Shared,
    /// The monitor runs the encoder of the model it was trained with on each observation.
    Own,
}

/// The features a monitor was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureInfo {
    /// The default source.
    pub source: FeatureSource,
    /// Name of the model whose encoder gave the training features.
    pub model: String,
    /// SHA-256 of that model's card (what `own` encoding checks the encoder against).
    pub model_card_sha256: String,
    /// That model's folder, for own encoding.
    pub encoder: PathBuf,
}

/// A monitor's weight files, relative to the card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorFiles {
    /// Weights in PyTorch names and layout (burn loads them; the export script reads them).
    pub safetensors: String,
    /// The burn record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub burn: Option<String>,
    /// The TorchScript step graph (tch), once exported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torchscript: Option<String>,
    /// The ONNX step graph (ort), once exported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx: Option<String>,
    /// The ONNX step graph with 8-bit weights (precision `int8`, ort).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx_int8: Option<String>,
    /// The TorchScript step graph in bfloat16 (precision `bf16`, tch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torchscript_bf16: Option<String>,
}

impl MonitorFiles {
    /// The file of `precision` for `runtime` (`None` where the card lists none), with what makes
    /// it; the pair must run ([`Precision::runs_on`]).
    fn of(&self, runtime: Runtime, precision: Precision) -> (Option<&String>, &'static str) {
        const EXPORT: &str = "export it with `python/export_monitor.py --monitor DIR`";
        match (precision, runtime) {
            (Precision::Fp32, Runtime::Burn(_)) => {
                (Some(&self.safetensors), "train it with `tempo monitor train`")
            }
            (Precision::Fp32, Runtime::Tch) => (self.torchscript.as_ref(), EXPORT),
            (Precision::Fp32, Runtime::Ort) => (self.onnx.as_ref(), EXPORT),
            (Precision::Int8, Runtime::Ort) => (self.onnx_int8.as_ref(), EXPORT),
            (Precision::Bf16, Runtime::Tch) => (self.torchscript_bf16.as_ref(), EXPORT),
            // fused quantises the trained weights itself when it opens them
            (_, Runtime::Fused) => (Some(&self.safetensors), "train it with `tempo monitor train`"),
            _ => (None, EXPORT),
        }
    }

    /// Every file the card lists.
    fn all(&self) -> impl Iterator<Item = &String> {
        [
            Some(&self.safetensors),
            self.burn.as_ref(),
            self.torchscript.as_ref(),
            self.onnx.as_ref(),
            self.onnx_int8.as_ref(),
            self.torchscript_bf16.as_ref(),
        ]
        .into_iter()
        .flatten()
    }
}

/// A monitor card. A field it does not know is an error, at every level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorCard {
    /// Always [`MONITOR_FORMAT`].
    pub format: String,
    /// Name used in reports.
    pub name: String,
    /// Network sizes.
    pub config: RpmConfig,
    /// Number of parameters.
    pub parameters: usize,
    /// Instructions of the one-hot task input, in order.
    pub instructions: Vec<String>,
    /// The training features.
    pub features: FeatureInfo,
    /// The unconditional prefix the training decision sequences used.
    pub n_p: usize,
    /// The precision the step graph runs at (`fp32` when absent); a config may override it
    /// ([`MonitorCard::with_precision`]).
    #[serde(default)]
    pub precision: Precision,
    /// Weight files.
    pub files: MonitorFiles,
    /// SHA-256 (hex) of every weight file, by file name.
    #[serde(default)]
    pub sha256: BTreeMap<String, String>,
    /// How the monitor was trained.
    #[serde(default)]
    pub training: serde_json::Value,
    #[serde(skip)]
    dir: PathBuf,
    #[serde(skip)]
    hash: String,
}

impl MonitorCard {
    /// A new card for a monitor folder `dir` (written by [`MonitorCard::save`]).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: impl Into<String>,
        config: RpmConfig,
        parameters: usize,
        instructions: Vec<String>,
        features: FeatureInfo,
        n_p: usize,
        files: MonitorFiles,
        training: serde_json::Value,
        dir: impl Into<PathBuf>,
    ) -> Self {
        MonitorCard {
            format: MONITOR_FORMAT.into(),
            name: name.into(),
            config,
            parameters,
            instructions,
            features,
            n_p,
            precision: Precision::Fp32,
            files,
            sha256: BTreeMap::new(),
            training,
            dir: dir.into(),
            hash: String::new(),
        }
    }

    /// Reads and validates the card at `path` (the `monitor.json` itself or its folder).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (file, bytes) = read_card_file(path.as_ref(), MONITOR_FILE, "cannot read monitor card")?;
        let mut card: MonitorCard = serde_json::from_slice(&bytes).map_err(|e| {
            Error::model_file_caused_by(
                &file,
                "is not a valid monitor card; see docs/MONITOR.md for the format",
                e,
            )
        })?;
        card.dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
        card.hash = card.sha256.get(&card.files.safetensors).cloned().unwrap_or_else(|| hex_sha256(&bytes));
        card.validate(&file)?;
        Ok(card)
    }

    /// Hashes every weight file present, then writes the card atomically into its folder.
    pub fn save(&mut self) -> Result<PathBuf> {
        let names: Vec<String> = self.files.all().cloned().collect();
        for name in &names {
            let path = self.dir.join(name);
            if path.exists() {
                self.sha256.insert(name.clone(), file_sha256(&path)?);
            }
        }
        let path = self.dir.join(MONITOR_FILE);
        let text = serde_json::to_string_pretty(self).expect("a monitor card serialises");
        write_atomic(&path, text.as_bytes())?;
        self.hash =
            self.sha256.get(&self.files.safetensors).cloned().unwrap_or_else(|| hex_sha256(text.as_bytes()));
        Ok(path)
    }

    /// The folder the card lives in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The identity of the trained weights: SHA-256 of `rpm.safetensors` as the card records it (of
    /// the card file when it records none). Calibration files name their monitor by it, so exporting
    /// the step graph for other runtimes, which rewrites the card, keeps calibrations valid.
    pub fn hash(&self) -> &str {
        &self.hash
    }

    /// Size of the step graph's `state` input: `d` for a GRU core, `2d` for an LSTM core.
    pub fn state_dim(&self) -> usize {
        self.config.state_dim()
    }

    /// Index of `instruction` in the one-hot task input.
    pub fn task_index(&self, instruction: &str) -> Result<usize> {
        self.instructions.iter().position(|i| i == instruction).ok_or_else(|| {
            Error::config(
                "task",
                format!(
                    "instruction {instruction:?} is not one monitor `{}` was trained on ({:?}); retrain it with demonstrations of that task",
                    self.name, self.instructions
                ),
            )
        })
    }

    /// The same card with its step graph at `precision` (a config's override of the card's own).
    pub fn with_precision(mut self, precision: Precision) -> Self {
        self.precision = precision;
        self
    }

    /// The file `runtime` loads at the card's precision, checked against its recorded hash; a
    /// precision the runtime cannot run is [`Error::Config`] naming the runtimes that can.
    pub fn weights(&self, runtime: Runtime) -> Result<PathBuf> {
        self.precision.ensure_runs_on(runtime, &self.name)?;
        let (name, how) = self.files.of(runtime, self.precision);
        let card = self.dir.join(MONITOR_FILE);
        let what = match self.precision {
            Precision::Fp32 => runtime.to_string(),
            p => format!("{runtime} at precision {p}"),
        };
        let name = name.ok_or_else(|| {
            Error::model_file(&card, format!("lists no weight file for the {what} runtime: {how}"))
        })?;
        let missing = format!("is missing (listed in {MONITOR_FILE} for {what}): {how}");
        verified_file(self.dir.join(name), self.sha256.get(name), &missing, how)
    }

    fn validate(&self, file: &Path) -> Result<()> {
        let bad = |reason: String| Err(Error::model_file(file, reason));
        if self.format != MONITOR_FORMAT {
            return bad(format!("has format {:?}; this version reads {MONITOR_FORMAT:?}", self.format));
        }
        self.config.validate().map_err(|e| {
            Error::model_file_caused_by(
                file,
                "has a `config` no monitor can have: fix it to the sizes the weights were trained with (docs/MONITOR.md)",
                e,
            )
        })?;
        if self.instructions.len() != self.config.tasks {
            return bad(format!(
                "lists {} instructions but config.tasks is {}",
                self.instructions.len(),
                self.config.tasks
            ));
        }
        if self.n_p == 0 || self.n_p > self.config.n_max {
            return bad(format!("n_p {} must be in 1..={}", self.n_p, self.config.n_max));
        }
        Ok(())
    }
}

/// One decision of the step graph, batch 1 (`docs/MONITOR.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct StepInput {
    /// The observation's features (`feature_dim` values).
    pub features: Vec<f32>,
    /// The candidate slice: `n_t` actions of `action_dim` values.
    pub slice: Vec<f32>,
    /// Actions in the slice.
    pub n_t: usize,
    /// The previous estimate; `None` at the episode's first decision.
    pub v_prev: Option<f32>,
    /// Step index of the decision.
    pub t: usize,
    /// Index of the one-hot task input.
    pub task: usize,
    /// The core's carried state.
    pub state: Vec<f32>,
}

impl StepInput {
    /// The step graph's input tensors, in [`STEP_INPUTS`] order.
    pub fn tensors(self, cfg: &RpmConfig) -> Vec<Tensor> {
        let mut one_hot = vec![0.0; cfg.tasks];
        one_hot[self.task] = 1.0;
        let first = if self.v_prev.is_none() { 1.0 } else { 0.0 };
        vec![
            Tensor { shape: vec![1, cfg.feature_dim], data: self.features },
            Tensor { shape: vec![1, self.n_t, cfg.action_dim], data: self.slice },
            Tensor { shape: vec![1, 1], data: vec![first] },
            Tensor { shape: vec![1, 1], data: vec![self.v_prev.unwrap_or(0.0)] },
            Tensor { shape: vec![1], data: vec![self.t as f32] },
            Tensor { shape: vec![1, cfg.tasks], data: one_hot },
            Tensor { shape: vec![1, self.state.len()], data: self.state },
        ]
    }
}

/// Loads the one-decision step graph of `card` on `runtime`.
pub fn open_monitor_step(
    card: &MonitorCard,
    runtime: Runtime,
    opts: RuntimeOptions,
) -> Result<Box<dyn Graph>> {
    open(card, runtime, opts)
}

/// The step graph, as [`open`] opens it.
impl Exported for MonitorCard {
    fn weights(&self, runtime: Runtime) -> Result<PathBuf> {
        MonitorCard::weights(self, runtime)
    }

    #[cfg(feature = "tch")]
    fn open_tch(&self, path: &Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>> {
        let outputs = STEP_OUTPUTS.map(String::from);
        Ok(Box::new(crate::tch::TchGraph::open_file(path, &outputs, opts)?))
    }

    #[cfg(feature = "ort")]
    fn open_ort(&self, path: &Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>> {
        let (inputs, outputs) = (STEP_INPUTS.map(String::from), STEP_OUTPUTS.map(String::from));
        Ok(Box::new(crate::ort::OrtGraph::open_file(path, &inputs, &outputs, opts)?))
    }

    #[cfg(feature = "burn")]
    fn open_burn(
        &self,
        device: crate::BurnDevice,
        path: &Path,
        _opts: RuntimeOptions,
    ) -> Result<Box<dyn Graph>> {
        Ok(Box::new(crate::rpm::BurnRpmStep::open(&self.config, path, device)?))
    }

    #[cfg(feature = "fused")]
    fn open_fused(&self, path: &Path) -> Result<Box<dyn Graph>> {
        Ok(Box::new(crate::rpm::FusedRpmStep::open(&self.config, path, self.precision)?))
    }
}
