//! Training checkpoints: after each epoch the weights, the Adam state and the reports so far, so
//! that a run resumed from a checkpoint continues exactly as the uninterrupted run would have.

use std::collections::BTreeMap;
use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result};

use super::config::RpmConfig;
use super::model::Rpm;
use super::options::EpochReport;

/// The checkpoint file of a checkpoint directory.
pub(super) const CHECKPOINT_FILE: &str = "checkpoint.json";
/// Its `format`.
const CHECKPOINT_FORMAT: &str = "tempowam-rpm-checkpoint/1";

/// `checkpoint.json`: which epoch files hold the latest good state.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Checkpoint {
    format: String,
    config: RpmConfig,
    /// Epochs done.
    epoch: usize,
    seed: u64,
    /// The model's burn record (with its parameter ids, which key the Adam state).
    model: String,
    /// The Adam state (moments and step counts).
    optimizer: String,
    /// SHA-256 of the two files, so a damaged or replaced one is refused on resume (checkpoints
    /// written before this field are resumed unchecked).
    #[serde(default)]
    sha256: BTreeMap<String, String>,
    pub(super) reports: Vec<EpochReport>,
}

impl Checkpoint {
    /// The checkpoint in `dir`, if any; fails unless it is one of `cfg`.
    pub(super) fn load(dir: &Path, cfg: &RpmConfig) -> Result<Option<Checkpoint>> {
        let path = dir.join(CHECKPOINT_FILE);
        let bytes = match std::fs::read(&path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Error::io("cannot read", path, e)),
        };
        let ck: Checkpoint = serde_json::from_slice(&bytes).map_err(|e| {
            Error::model_file_caused_by(
                &path,
                "is not an RPM checkpoint; delete the directory to start afresh",
                e,
            )
        })?;
        if ck.format != CHECKPOINT_FORMAT || ck.reports.len() != ck.epoch {
            return Err(Error::model_file(
                &path,
                format!("is not a {CHECKPOINT_FORMAT} checkpoint; delete the directory to start afresh"),
            ));
        }
        if ck.config != *cfg {
            let json = |c: &RpmConfig| serde_json::to_string(c).unwrap_or_default();
            return Err(Error::config(
                "monitor.training.checkpoint_dir",
                format!(
                    "{} holds a checkpoint of another monitor config ({}), not of this one ({}); \
                     use another directory or delete it to start afresh",
                    dir.display(),
                    json(&ck.config),
                    json(cfg)
                ),
            ));
        }
        Ok(Some(ck))
    }

    /// Loads the checkpoint's weights and Adam state.
    pub(super) fn restore(
        &self,
        dir: &Path,
        model: Rpm,
        optim: ModuleOptimizer,
    ) -> Result<(Rpm, ModuleOptimizer)> {
        let (mp, op) = (dir.join(&self.model), dir.join(&self.optimizer));
        for (name, path) in [(&self.model, &mp), (&self.optimizer, &op)] {
            if let Some(want) = self.sha256.get(name) {
                let got = crate::files::file_sha256(path)?;
                if got != *want {
                    return Err(Error::model_file(
                        path,
                        format!(
                            "has sha256 {got}, but the checkpoint recorded {want}: it was damaged or replaced since; delete the directory to start afresh"
                        ),
                    ));
                }
            }
        }
        let model = model.try_load_file(&mp).map_err(|e| {
            Error::model_file_caused_by(
                &mp,
                "cannot be loaded as this monitor's weights; delete the directory to start afresh",
                e,
            )
        })?;
        let optim = optim.load(&op).map_err(|e| {
            Error::model_file_caused_by(
                &op,
                "cannot be loaded as Adam state; delete the directory to start afresh",
                e,
            )
        })?;
        Ok((model, optim))
    }

    /// Writes the state after `reports.len()` epochs: epoch-numbered weight and Adam files, then
    /// `checkpoint.json` through a temporary file and a rename, then removes older epoch files.
    /// A crash at any point leaves a consistent checkpoint.
    pub(super) fn save(
        dir: &Path,
        cfg: &RpmConfig,
        seed: u64,
        model: &Rpm,
        optim: &ModuleOptimizer,
        reports: &[EpochReport],
    ) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io("cannot create", dir, e))?;
        let epoch = reports.len();
        let (model_file, optim_file) =
            (format!("epoch-{epoch:04}.bpk"), format!("epoch-{epoch:04}.adam.bpk"));
        let mp = dir.join(&model_file);
        model.clone().save_file(&mp).map_err(|e| Error::model_file_caused_by(&mp, "cannot be written", e))?;
        let op = dir.join(&optim_file);
        optim.save(&op).map_err(|e| Error::model_file_caused_by(&op, "cannot be written", e))?;
        let sha256 = [(&model_file, &mp), (&optim_file, &op)]
            .into_iter()
            .map(|(name, path)| Ok((name.clone(), crate::files::file_sha256(path)?)))
            .collect::<Result<_>>()?;
        let ck = Checkpoint {
            format: CHECKPOINT_FORMAT.into(),
            config: *cfg,
            epoch,
            seed,
            model: model_file.clone(),
            optimizer: optim_file.clone(),
            sha256,
            reports: reports.to_vec(),
        };
        let json = serde_json::to_vec_pretty(&ck).map_err(|e| Error::backend("burn", e))?;
        tempo_core::write_atomic(&dir.join(CHECKPOINT_FILE), &json)?;
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                if name.starts_with("epoch-")
                    && name.ends_with(".bpk")
                    && name != model_file
                    && name != optim_file
                {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
        Ok(())
    }
}
