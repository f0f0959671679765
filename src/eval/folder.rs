//! A run folder's identity and ownership: what its results depend on, checked before a resume
//! appends to them, and the lock that keeps a second `tempo eval` out while one writes.
//!
//! The identity is `config.toml` (the resolved config) and `inputs.json`: the content hash of every
//! model card (which records its weight files' hashes), monitor (its weights' hash) and
//! calibration file the plan uses. A resume with another config, or with a model, monitor or
//! calibration whose content changed, is refused, so old and new episodes never mix in one row.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use tempo_core::{Error, Result, ResultExt, write_atomic};

use super::backbone::BackboneKind;
use super::plan::EvalPlan;

/// The results file of a run folder.
pub fn results_path(dir: &Path) -> PathBuf {
    dir.join("results.jsonl")
}

/// Content hashes by backbone name, then by `model`, `monitor`, `calibration`.
type Inputs = BTreeMap<String, BTreeMap<String, String>>;

/// The content hashes of what `plan` runs.
fn inputs(plan: &EvalPlan) -> Result<Inputs> {
    let mut out = BTreeMap::new();
    for b in plan.backbones() {
        let mut hashes = BTreeMap::new();
        match &b.kind {
            BackboneKind::Mock => {}
            BackboneKind::Model { card, .. } => {
                hashes.insert("model".to_string(), card.hash().to_string());
            }
            // The planner has no weights: its strength and degradation constants define it.
            #[cfg(feature = "mujoco")]
            BackboneKind::Planner { params } => {
                use tempo_adapters::suite::planner as p;
                let what = format!(
                    "{} (horizon {}, sigma_walk {}, sigma_noise {}, hard_gain {})",
                    params.name(),
                    p::HORIZON,
                    p::SIGMA_WALK,
                    p::SIGMA_NOISE,
                    p::HARD_GAIN
                );
                hashes.insert("planner".to_string(), what);
            }
            // A remote model's weights are out of reach: the folder records what the server said it
            // serves, so a resume against another model is refused.
            #[cfg(all(feature = "remote", feature = "mujoco"))]
            BackboneKind::Remote { spec, .. } => {
                let served =
                    format!("{} (horizon {}, action dim {})", spec.name, spec.horizon, spec.action_dim);
                hashes.insert("remote model".to_string(), served);
            }
        }
        if let Some(m) = &b.monitor
            && b.schemes.iter().any(|s| s.is_tempo())
            && !matches!(b.kind, BackboneKind::Mock)
        {
            let card = tempo_backends::MonitorCard::load(&m.dir)
                .context_with(|| format!("the monitor of backbone `{}`", b.name))?;
            hashes.insert("monitor".to_string(), card.hash().to_string());
            if let Some(path) = &m.calibration {
                hashes.insert("calibration".to_string(), tempo_backends::file_sha256(path)?);
            }
        }
        out.insert(b.name.clone(), hashes);
    }
    Ok(out)
}

/// Makes `out` the run folder of `plan`, or checks that it is: a new folder gets `config.toml` and
/// `inputs.json`; an existing one must hold the same config and, where it recorded them, the same
/// inputs. A folder with results but no `config.toml` is refused (it cannot be told apart from
/// another config's).
pub fn claim(plan: &EvalPlan, out: &Path) -> Result<()> {
    let resolved = plan.config().to_toml();
    let (cfg_path, inputs_path) = (out.join("config.toml"), out.join("inputs.json"));
    let now = inputs(plan)?;
    super::shard::claim(out, plan.shard(), !results_path(out).exists())?;
    let inputs = serde_json::to_string_pretty(&now).map_err(|e| Error::backend("serde_json", e))?;
    match std::fs::read_to_string(&cfg_path) {
        Ok(old) if old != resolved => {
            return Err(Error::refused(format!(
                "{} holds results of another config: resume only with the same config, or pick another --out",
                out.display()
            )));
        }
        Ok(_) => {}
        Err(_) if results_path(out).exists() => {
            return Err(Error::refused(format!(
                "{} holds results but no config.toml, so they cannot be matched to this config: restore its config.toml, or pick another --out",
                out.display()
            )));
        }
        Err(_) => write_atomic(&cfg_path, resolved.as_bytes())?,
    }
    match std::fs::read_to_string(&inputs_path) {
        Ok(old) if old != inputs => {
            let old: Inputs = serde_json::from_str(&old)
                .context_with(|| format!("{} is not a run folder's inputs file", inputs_path.display()))?;
            let changed: Vec<String> = now
                .iter()
                .flat_map(|(b, h)| {
                    h.iter()
                        .filter(|(k, v)| old.get(b).and_then(|o| o.get(*k)) != Some(v))
                        .map(move |(k, _)| format!("the {k} of backbone `{b}`"))
                })
                .collect();
            Err(Error::refused(format!(
                "{} holds results made with other inputs ({} changed since): resume only with the same models, monitors and calibrations, or pick another --out",
                out.display(),
                if changed.is_empty() { "the backbones".to_string() } else { changed.join(", ") }
            )))
        }
        Ok(_) => Ok(()),
        // Folders made before inputs were recorded adopt the current ones.
        Err(_) => Ok(write_atomic(&inputs_path, inputs.as_bytes())?),
    }
}

/// The lock of a run folder while a `tempo eval` writes it; removed on drop. A lock left by a
/// process that no longer runs (killed) is taken over.
pub struct RunLock(PathBuf);

impl RunLock {
    /// Takes `out`'s lock, or says which process holds it.
    pub fn take(out: &Path) -> Result<RunLock> {
        let path = out.join("lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id())
                        .context_with(|| format!("cannot write {}", path.display()))?;
                    return Ok(RunLock(path));
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path).unwrap_or_default();
                    match holder.trim().parse::<u32>() {
                        Ok(pid) if alive(pid) => {
                            return Err(Error::refused(format!(
                                "{} is being written by process {pid} (another tempo eval): wait for it to finish or pick another --out; if no such process runs, delete {}",
                                out.display(),
                                path.display()
                            )));
                        }
                        // A stale lock: its writer is gone.
                        _ => std::fs::remove_file(&path)
                            .context_with(|| format!("cannot remove the stale lock {}", path.display()))?,
                    }
                }
                Err(e) => return Err(e).context_with(|| format!("cannot create {}", path.display())),
            }
        }
        Err(Error::refused(format!(
            "cannot take the lock {}: delete it if no tempo eval writes {}",
            path.display(),
            out.display()
        )))
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Whether process `pid` runs (where `/proc` tells; elsewhere every lock counts as held).
fn alive(pid: u32) -> bool {
    !Path::new("/proc/self").exists() || Path::new(&format!("/proc/{pid}")).exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_holder_keeps_the_lock_and_a_dead_one_loses_it() {
        let dir = tempfile::tempdir().unwrap();
        let lock = dir.path().join("lock");
        // Process 1 always runs.
        std::fs::write(&lock, "1\n").unwrap();
        let e = RunLock::take(dir.path()).err().unwrap().to_string();
        assert!(e.contains("process 1") && e.contains("pick another --out"), "{e}");
        // Above the kernel's pid_max: no such process.
        std::fs::write(&lock, "4194305\n").unwrap();
        let held = RunLock::take(dir.path()).unwrap();
        assert_eq!(std::fs::read_to_string(&lock).unwrap().trim(), std::process::id().to_string());
        assert!(RunLock::take(dir.path()).is_err(), "a second writer in this process is refused too");
        drop(held);
        assert!(!lock.exists());
    }

    #[test]
    fn results_without_a_config_are_not_adopted() {
        let dir = tempfile::tempdir().unwrap();
        let plan = EvalPlan::resolve(&super::super::EvalConfig { trials: 1, ..Default::default() }).unwrap();
        claim(&plan, dir.path()).unwrap();
        claim(&plan, dir.path()).unwrap();
        std::fs::write(results_path(dir.path()), "").unwrap();
        std::fs::remove_file(dir.path().join("config.toml")).unwrap();
        let e = claim(&plan, dir.path()).unwrap_err().to_string();
        assert!(e.contains("no config.toml"), "{e}");
    }
}
