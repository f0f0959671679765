//! What a backbone name builds: the environment, the model and the monitor TempoWAM uses with it.
//!
//! `mock` is the toy's mock WAM on the toy environment (runtime `native`). Any other name is a
//! model of the zoo: a key of the config's `models` table (`fastwam`, `motus` by default) or the
//! folder of a model card, run on TempoBench with the runtime the config names.

use std::path::PathBuf;

use anyhow::{Context, bail};
use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{BoxModel, Environment, KappaTable, ProgressMonitor};

use super::config::{EvalConfig, MonitorSpec};

/// One worker's environment, model and (where one exists) monitor.
pub struct Instance {
    /// The environment.
    pub env: Box<dyn Environment>,
    /// The model.
    pub model: BoxModel,
    /// The progress monitor TempoWAM uses, if this backbone has one.
    pub monitor: Option<Box<dyn ProgressMonitor>>,
    /// Its offline calibration (`kappa_task` per task).
    pub kappa: KappaTable,
}

/// The backbone names every build knows besides the config's `models`.
pub const BACKBONES: [&str; 1] = ["mock"];

/// The model folder a backbone name stands for, if it is not the mock.
pub fn model_dir(cfg: &EvalConfig, backbone: &str) -> Option<PathBuf> {
    if backbone == "mock" {
        return None;
    }
    Some(cfg.models.get(backbone).cloned().unwrap_or_else(|| PathBuf::from(backbone)))
}

/// Checks a backbone's runtime, tasks and settings before any episode runs.
pub fn check(cfg: &EvalConfig, backbone: &str, runtime: &str) -> anyhow::Result<()> {
    let settings = ["clean", "randomized"];
    if let Some(s) = cfg.settings.iter().find(|s| !settings.contains(&s.as_str())) {
        bail!("unknown setting `{s}`: valid settings are {}", settings.join(", "));
    }
    match model_dir(cfg, backbone) {
        None => {
            if runtime != "native" {
                bail!("backbone `mock` runs on runtime `native` only (got `{runtime}`)");
            }
            if let Some(t) = cfg.tasks.iter().find(|t| !["traverse", "thread"].contains(&t.as_str())) {
                bail!("backbone `mock` has no task `{t}`: its toy tasks are traverse, thread");
            }
            Ok(())
        }
        Some(dir) => suite_check(cfg, backbone, &dir, runtime),
    }
}

#[cfg(feature = "mujoco")]
fn suite_check(cfg: &EvalConfig, backbone: &str, dir: &std::path::Path, runtime: &str) -> anyhow::Result<()> {
    let card = tempo_backends::ModelCard::load(dir).with_context(|| {
        format!(
            "backbone `{backbone}` is neither `mock`, a key of `models` ({}) nor a model folder",
            cfg.models.keys().cloned().collect::<Vec<_>>().join(", ")
        )
    })?;
    card.check_env(tempo_adapters::suite::STATE_DIM, tempo_adapters::suite::ACTION_DIM)?;
    if let Some(side) = card.image_side() {
        if !cfg!(feature = "renderer") {
            bail!(
                "backbone `{backbone}` ({}) reads {side}x{side} camera images: rebuild with `--features renderer` so that TempoBench renders them",
                dir.display()
            );
        }
        #[cfg(feature = "renderer")]
        if side != tempo_adapters::suite::camera::SIZE {
            bail!(
                "backbone `{backbone}` ({}) reads {side}x{side} images, but TempoBench renders {n}x{n}: retrain it on `tempo demos --images` data",
                dir.display(),
                n = tempo_adapters::suite::camera::SIZE
            );
        }
    }
    let runtime: tempo_backends::Runtime = runtime.parse()?;
    runtime.ensure_compiled_in()?;
    for t in &cfg.tasks {
        let def = tempo_adapters::suite::find(t)?;
        card.task_index(def.instruction)?;
    }
    Ok(())
}

#[cfg(not(feature = "mujoco"))]
fn suite_check(
    _cfg: &EvalConfig,
    backbone: &str,
    _dir: &std::path::Path,
    _runtime: &str,
) -> anyhow::Result<()> {
    bail!(
        "backbone `{backbone}` runs on TempoBench, which needs the `mujoco` feature: rebuild with `--features mujoco`"
    )
}

/// Builds `backbone` on `runtime` for `task` in `setting`, with its monitor when `with_monitor`.
pub fn instance(
    cfg: &EvalConfig,
    backbone: &str,
    runtime: &str,
    task: &str,
    setting: &str,
    with_monitor: bool,
) -> anyhow::Result<Instance> {
    match model_dir(cfg, backbone) {
        None => {
            let task = match task {
                "traverse" => ToyTask::Traverse,
                "thread" => ToyTask::Thread,
                _ => bail!("backbone `mock` has no task `{task}`: its toy tasks are traverse, thread"),
            };
            let env = ToyEnv::new(task, setting);
            let model: BoxModel = Box::new(MockWam::for_env(&env));
            let monitor: Box<dyn ProgressMonitor> = Box::new(env.oracle());
            Ok(Instance { env: Box::new(env), model, monitor: Some(monitor), kappa: KappaTable::default() })
        }
        Some(dir) => suite_instance(cfg, backbone, &dir, runtime, task, setting, with_monitor),
    }
}

#[cfg(feature = "mujoco")]
fn suite_instance(
    cfg: &EvalConfig,
    backbone: &str,
    dir: &std::path::Path,
    runtime: &str,
    task: &str,
    setting: &str,
    with_monitor: bool,
) -> anyhow::Result<Instance> {
    use tempo_adapters::suite::{BenchEnv, Setting};
    let env = BenchEnv::new(task, Setting::named(setting)?)?;
    let opts = tempo_backends::RuntimeOptions { threads: cfg.intra_threads };
    let card = tempo_backends::ModelCard::load(dir)?;
    let env: Box<dyn Environment> = if card.image_side().is_some() { rendered(env)? } else { Box::new(env) };
    let model = tempo_adapters::zoo::open(card, runtime.parse()?, opts)
        .with_context(|| format!("cannot load the model in {}", dir.display()))?;
    let (monitor, kappa) = match cfg.monitors.get(backbone).filter(|_| with_monitor) {
        Some(m) => {
            let (monitor, kappa) = open_monitor(m, runtime, opts).with_context(|| {
                format!("cannot load the monitor of backbone `{backbone}` ({})", m.dir.display())
            })?;
            (Some(monitor), kappa)
        }
        None => (None, KappaTable::default()),
    };
    Ok(Instance { env, model, monitor, kappa })
}

/// `env` with the camera frame in every observation (for a model that reads images).
#[cfg(feature = "renderer")]
fn rendered(env: tempo_adapters::suite::BenchEnv) -> anyhow::Result<Box<dyn Environment>> {
    let env = tempo_adapters::suite::camera::RenderedEnv::new(env)
        .context("cannot open the offscreen renderer (EGL) that the model's images need")?;
    Ok(Box::new(env))
}

#[cfg(all(feature = "mujoco", not(feature = "renderer")))]
fn rendered(_env: tempo_adapters::suite::BenchEnv) -> anyhow::Result<Box<dyn Environment>> {
    bail!("this model reads camera images: rebuild with `--features renderer`")
}

/// The monitor a spec names, with its calibration.
pub fn open_monitor(
    m: &MonitorSpec,
    runtime: &str,
    opts: tempo_backends::RuntimeOptions,
) -> anyhow::Result<(Box<dyn ProgressMonitor>, KappaTable)> {
    use tempo_backends::FeatureSource;
    let source = match m.source.as_deref() {
        None => None,
        Some("shared") => Some(FeatureSource::Shared),
        Some("own") => Some(FeatureSource::Own),
        Some(other) => bail!("monitor source {other:?}: use shared or own"),
    };
    let runtime = m.runtime.as_deref().unwrap_or(runtime).parse()?;
    let monitor = tempo_adapters::monitor::RpmMonitor::open(&m.dir, runtime, opts, source)?;
    let kappa = match &m.calibration {
        Some(path) => crate::monitor::Calibration::load(path, monitor.card())?.kappa_table()?,
        None => KappaTable::default(),
    };
    Ok((Box::new(monitor), kappa))
}

#[cfg(not(feature = "mujoco"))]
fn suite_instance(
    _cfg: &EvalConfig,
    _backbone: &str,
    dir: &std::path::Path,
    _runtime: &str,
    _task: &str,
    _setting: &str,
    _with_monitor: bool,
) -> anyhow::Result<Instance> {
    bail!(
        "model {} runs on TempoBench, which needs the `mujoco` feature: rebuild with `--features mujoco`",
        dir.display()
    )
}
