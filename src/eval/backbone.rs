//! What a backbone name builds: the environment, the model and the monitor TempoWAM uses with it.
//!
//! `mock` is the toy's mock WAM on the toy environment (runtime `native`). A `ws://` / `wss://` URL
//! or a key of the config's `remotes` is a remote model (an openpi websocket server, feature
//! `remote`) on TempoBench; its monitor runs here, on the runtime the config names. Any other name
//! is a model of the zoo: a key of the config's `models` table (`fastwam`, `motus` by default) or
//! the folder of a model card, run on TempoBench with the runtime the config names.

use std::path::PathBuf;

use tempo_backends::{ModelCard, Runtime};
use tempo_core::{BoxModel, Environment, Error, KappaTable, ProgressMonitor, Result, ResultExt};

use super::config::{EvalConfig, EvalRuntime, MonitorSpec, SchemeSpec, SettingName};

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

/// What a backbone name stands for, checked and loaded once.
#[derive(Debug, Clone)]
pub enum BackboneKind {
    /// The toy's mock WAM on the toy environment.
    Mock,
    /// A model of the zoo on TempoBench.
    Model {
        /// Its folder.
        dir: PathBuf,
        /// Its card, loaded once.
        card: Box<ModelCard>,
    },
    /// The privileged planner on TempoBench (`planner`, `planner(strength=S)`): it reads the
    /// simulator's state, so it measures the regime and is never a result about a learned WAM.
    #[cfg(feature = "mujoco")]
    Planner {
        /// Its strength.
        params: tempo_adapters::suite::planner::PlannerParams,
    },
    /// A remote model (an openpi websocket server) on TempoBench.
    #[cfg(all(feature = "remote", feature = "mujoco"))]
    Remote {
        /// How to reach it.
        config: Box<tempo_adapters::remote::RemoteConfig>,
        /// What it produces, as its metadata (or the config) said when it was checked.
        spec: tempo_core::ModelSpec,
    },
}

/// One backbone of a plan.
#[derive(Debug, Clone)]
pub struct PlannedBackbone {
    /// Its name in the config (and in `results.jsonl`).
    pub name: String,
    /// The mock, or a model folder with its loaded card.
    pub kind: BackboneKind,
    /// The monitor TempoWAM uses beside it, if the config names one.
    pub monitor: Option<MonitorSpec>,
    /// The schemes it runs (its `backbone_schemes` entry, else `schemes`); the first is its baseline.
    pub schemes: Vec<SchemeSpec>,
}

/// What one job builds: its backbone on a runtime, for a task in a setting, with the backbone's
/// monitor when its scheme is TempoWAM.
#[derive(Debug, Clone, Copy)]
pub struct Build<'a> {
    /// The backbone, resolved.
    pub backbone: &'a PlannedBackbone,
    /// The runtime.
    pub runtime: EvalRuntime,
    /// The task.
    pub task: &'a str,
    /// The setting.
    pub setting: SettingName,
    /// Whether to open the backbone's monitor (the job's scheme is TempoWAM).
    pub with_monitor: bool,
    /// Intra-op threads of the model instance.
    pub intra_threads: usize,
    /// TempoWAM's unconditional prefix (`[core.tempo] n_p`), which a calibration must match.
    pub n_p: usize,
}

/// Checks backbone `name` on every runtime of `cfg` and against its tasks before any episode runs,
/// loading its model card once; errors name the backbone and the runtime.
pub(super) fn resolve(cfg: &EvalConfig, name: &str) -> Result<BackboneKind> {
    if cfg.is_remote(name) {
        return resolve_remote(cfg, name);
    }
    if is_planner(name) {
        return resolve_planner(cfg, name);
    }
    let dir = cfg.model_dir(name);
    let mut card = None;
    for &runtime in &cfg.runtimes {
        let checked = match &dir {
            None => check_mock(cfg, runtime),
            Some(dir) => suite_check(cfg, name, dir, runtime, &mut card),
        };
        checked.context_with(|| format!("backbone `{name}` on runtime `{runtime}`"))?;
    }
    match (dir, card) {
        (None, _) => Ok(BackboneKind::Mock),
        (Some(dir), Some(card)) => Ok(BackboneKind::Model { dir, card: Box::new(card) }),
        (Some(_), None) => Err(Error::config("runtimes", "is empty: list at least one")),
    }
}

/// Connects to the remote backbone `name` once: it must answer, and with TempoBench's action size;
/// its monitor's runtimes must be compiled in.
#[cfg(all(feature = "remote", feature = "mujoco"))]
fn resolve_remote(cfg: &EvalConfig, name: &str) -> Result<BackboneKind> {
    let config = cfg.remote(name).expect("a remote backbone has a remote config");
    for &runtime in &cfg.runtimes {
        model_runtime(runtime).and_then(|r| r.ensure_compiled_in()).context_with(|| {
            format!("backbone `{name}` on runtime `{runtime}` (the runtime of its monitor)")
        })?;
    }
    let model = tempo_adapters::remote::RemoteWam::connect(&config)
        .context_with(|| format!("backbone `{name}`: start its server, or fix its `remotes` entry"))?;
    let spec = tempo_core::WorldActionModel::spec(&model).clone();
    if spec.action_dim != tempo_adapters::suite::ACTION_DIM {
        return Err(Error::Shape {
            what: format!("action size of remote backbone `{name}` ({})", config.url),
            expected: tempo_adapters::suite::ACTION_DIM,
            got: spec.action_dim,
            hint: "serve a model trained on TempoBench's actions",
        });
    }
    Ok(BackboneKind::Remote { config: Box::new(config), spec })
}

#[cfg(not(all(feature = "remote", feature = "mujoco")))]
fn resolve_remote(_cfg: &EvalConfig, name: &str) -> Result<BackboneKind> {
    Err(Error::refused(format!(
        "backbone `{name}` is a remote model on TempoBench, which needs the `remote` and `mujoco` features: rebuild with `--features remote,mujoco`"
    )))
}

/// Whether backbone `name` is the privileged planner (`planner` or `planner(...)`).
pub fn is_planner(name: &str) -> bool {
    name == "planner" || name.starts_with("planner(")
}

/// The planner's strength from its backbone name: `planner` (1) or `planner(strength=S)`.
#[cfg(feature = "mujoco")]
pub fn planner_params(name: &str) -> Result<tempo_adapters::suite::planner::PlannerParams> {
    use tempo_adapters::suite::planner::PlannerParams;
    let grammar = "name it `planner` (strength 1) or `planner(strength=S)` with S in [0, 1]";
    let syntax = super::grammar::CallSyntax::new("backbone", "planner, planner(strength=0.9)");
    let (head, args) = syntax.parse(name)?;
    let strength = match (head.as_str(), args.as_slice()) {
        ("planner", []) => 1.0,
        ("planner", [(key, value)]) if key == "strength" => value.parse::<f64>().map_err(|_| {
            Error::config("backbone", format!("`{name}`: strength `{value}` is not a number: {grammar}"))
        })?,
        _ => return Err(Error::config("backbone", format!("`{name}`: {grammar}"))),
    };
    let params = PlannerParams::new(strength)?;
    if params.name() != name {
        return Err(Error::config(
            "backbone",
            format!("`{name}`: write it as `{}`, its canonical name (results carry it)", params.name()),
        ));
    }
    Ok(params)
}

/// Checks the planner backbone `name`: its strength, the runtimes of its monitor, its tasks.
#[cfg(feature = "mujoco")]
fn resolve_planner(cfg: &EvalConfig, name: &str) -> Result<BackboneKind> {
    let params = planner_params(name)?;
    if let Some(s) = cfg.schemes_of(name).iter().find(|s| matches!(s, SchemeSpec::AutoHorizon(_))) {
        return Err(Error::Capability {
            model: params.name(),
            scheme: s.to_string(),
            need: "the action self-attention map (the planner has none: list the scheme for the learned backbones only, in `backbone_schemes`)".into(),
        });
    }
    for &runtime in &cfg.runtimes {
        model_runtime(runtime).and_then(|r| r.ensure_compiled_in()).context_with(|| {
            format!("backbone `{name}` on runtime `{runtime}` (the runtime of its monitor)")
        })?;
    }
    for t in &cfg.tasks {
        tempo_adapters::suite::find(t)?;
    }
    Ok(BackboneKind::Planner { params })
}

#[cfg(not(feature = "mujoco"))]
fn resolve_planner(_cfg: &EvalConfig, name: &str) -> Result<BackboneKind> {
    Err(Error::refused(format!(
        "backbone `{name}` is the privileged planner on TempoBench, which needs the `mujoco` feature: rebuild with `--features mujoco`"
    )))
}

fn check_mock(cfg: &EvalConfig, runtime: EvalRuntime) -> Result<()> {
    if !cfg!(feature = "demo") {
        return Err(Error::FeatureDisabled { backend: "mock", feature: "demo" });
    }
    if runtime != EvalRuntime::Native {
        return Err(Error::refused(format!(
            "backbone `mock` runs on runtime `native` only (got `{runtime}`)"
        )));
    }
    if let Some(t) = cfg.tasks.iter().find(|t| !["traverse", "thread"].contains(&t.as_str())) {
        return Err(Error::refused(format!(
            "backbone `mock` has no task `{t}`: its toy tasks are traverse, thread"
        )));
    }
    Ok(())
}

/// The model runtime of a model backbone (`native` is the mock's only).
pub(crate) fn model_runtime(runtime: EvalRuntime) -> tempo_core::Result<Runtime> {
    match runtime {
        EvalRuntime::Model(r) => Ok(r),
        EvalRuntime::Native => Err(tempo_core::Error::config(
            "runtime",
            format!("is \"native\": pick one of {:?}", Runtime::NAMES),
        )),
    }
}

/// Checks a model backbone on `runtime`; loads its card into `card` the first time.
#[cfg(feature = "mujoco")]
fn suite_check(
    cfg: &EvalConfig,
    backbone: &str,
    dir: &std::path::Path,
    runtime: EvalRuntime,
    card: &mut Option<ModelCard>,
) -> Result<()> {
    let card = match card {
        Some(c) => c,
        None => card.insert(load_card(cfg, backbone, dir)?),
    };
    let runtime = model_runtime(runtime)?;
    runtime.ensure_compiled_in()?;
    for t in &cfg.tasks {
        let def = tempo_adapters::suite::find(t)?;
        card.task_index(def.instruction)?;
    }
    Ok(())
}

/// Loads a backbone's card and checks it against TempoBench's dimensions and camera.
#[cfg(feature = "mujoco")]
fn load_card(cfg: &EvalConfig, backbone: &str, dir: &std::path::Path) -> Result<ModelCard> {
    let card = ModelCard::load(dir).context_with(|| {
        format!(
            "backbone `{backbone}` is neither `mock`, a key of `models` ({}) nor a model folder",
            cfg.models.keys().cloned().collect::<Vec<_>>().join(", ")
        )
    })?;
    card.check_env(tempo_adapters::suite::STATE_DIM, tempo_adapters::suite::ACTION_DIM)?;
    // Without `renderer` the second check compiles away and clippy would merge the first into
    // the `if let`; the two checks read better apart.
    #[allow(clippy::collapsible_if)]
    if let Some(side) = card.image_side() {
        if !cfg!(feature = "renderer") {
            return Err(Error::refused(format!(
                "backbone `{backbone}` ({}) reads {side}x{side} camera images: rebuild with `--features renderer` so that TempoBench renders them",
                dir.display()
            )));
        }
        #[cfg(feature = "renderer")]
        if side != tempo_adapters::suite::camera::SIZE {
            return Err(Error::refused(format!(
                "backbone `{backbone}` ({}) reads {side}x{side} images, but TempoBench renders {n}x{n}: retrain it on `tempo demos --images` data",
                dir.display(),
                n = tempo_adapters::suite::camera::SIZE
            )));
        }
    }
    Ok(card)
}

#[cfg(not(feature = "mujoco"))]
fn suite_check(
    _cfg: &EvalConfig,
    backbone: &str,
    _dir: &std::path::Path,
    _runtime: EvalRuntime,
    _card: &mut Option<ModelCard>,
) -> Result<()> {
    Err(Error::refused(format!(
        "backbone `{backbone}` runs on TempoBench, which needs the `mujoco` feature: rebuild with `--features mujoco`"
    )))
}

/// Builds the job's backbone on its runtime for its task and setting, with the backbone's monitor
/// when the job's scheme is TempoWAM.
pub fn instance(build: &Build<'_>) -> Result<Instance> {
    let (task, setting) = (build.task, build.setting.name());
    match &build.backbone.kind {
        BackboneKind::Mock => mock_instance(task, setting),
        BackboneKind::Model { dir, card } => suite_instance(build, dir, card),
        #[cfg(feature = "mujoco")]
        BackboneKind::Planner { params } => planner_instance(build, *params),
        #[cfg(all(feature = "remote", feature = "mujoco"))]
        BackboneKind::Remote { config, spec } => {
            let r = remote_parts(build, config, spec)?;
            Ok(Instance { env: r.env, model: Box::new(r.model), monitor: r.monitor, kappa: r.kappa })
        }
    }
}

/// A remote backbone's parts for one job: the connection as itself (a [`RemoteWam`], which is
/// also a [`tempo_core::PipelinedModel`] for the overlapped loops), beside the environment, monitor
/// and calibration an [`Instance`] holds.
///
/// [`RemoteWam`]: tempo_adapters::remote::RemoteWam
#[cfg(all(feature = "remote", feature = "mujoco"))]
pub struct RemoteInstance {
    /// The environment.
    pub env: Box<dyn Environment>,
    /// The connection.
    pub model: tempo_adapters::remote::RemoteWam,
    /// The progress monitor TempoWAM uses, if this backbone has one.
    pub monitor: Option<Box<dyn ProgressMonitor>>,
    /// Its offline calibration (`kappa_task` per task).
    pub kappa: KappaTable,
}

/// What `build` builds when its backbone is remote (`None` otherwise).
#[cfg(all(feature = "remote", feature = "mujoco"))]
pub fn remote_instance(build: &Build<'_>) -> Result<Option<RemoteInstance>> {
    match &build.backbone.kind {
        BackboneKind::Remote { config, spec } => remote_parts(build, config, spec).map(Some),
        _ => Ok(None),
    }
}

/// A remote backbone's connection on TempoBench, with its monitor (run here) when the job's scheme is
/// TempoWAM; a monitor that shares the model's features gets them from the server (`tempo/features`).
#[cfg(all(feature = "remote", feature = "mujoco"))]
fn remote_parts(
    build: &Build<'_>,
    config: &tempo_adapters::remote::RemoteConfig,
    spec: &tempo_core::ModelSpec,
) -> Result<RemoteInstance> {
    use tempo_adapters::suite::{BenchEnv, Setting};
    let backbone = build.backbone;
    let runtime = model_runtime(build.runtime)?;
    let env = BenchEnv::new(build.task, Setting::named(build.setting.name())?)?;
    let opts = tempo_backends::RuntimeOptions { threads: build.intra_threads };
    let mut config = config.clone();
    let (monitor, kappa) = match backbone.monitor.as_ref().filter(|_| build.with_monitor) {
        Some(m) => {
            config.features |= shares_features(m)?;
            let (monitor, kappa) =
                open_monitor(m, runtime, opts, (spec.horizon, build.n_p)).context_with(|| {
                    format!("cannot load the monitor of backbone `{}` ({})", backbone.name, m.dir.display())
                })?;
            (Some(monitor), kappa)
        }
        None => (None, KappaTable::default()),
    };
    let model = tempo_adapters::remote::RemoteWam::connect(&config)
        .context_with(|| format!("backbone `{}`", backbone.name))?;
    Ok(RemoteInstance { env: Box::new(env), model, monitor, kappa })
}

/// Whether monitor `m` reads the backbone's own features (rather than encoding them itself).
#[cfg(all(feature = "remote", feature = "mujoco"))]
fn shares_features(m: &MonitorSpec) -> Result<bool> {
    let card = tempo_backends::MonitorCard::load(&m.dir)?;
    Ok(m.source.unwrap_or(card.features.source) == tempo_backends::FeatureSource::Shared)
}

/// The toy's environment for `task` with its mock WAM and oracle monitor.
#[cfg(feature = "demo")]
fn mock_instance(task: &str, setting: &str) -> Result<Instance> {
    use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
    let task = match task {
        "traverse" => ToyTask::Traverse,
        "thread" => ToyTask::Thread,
        _ => {
            return Err(Error::refused(format!(
                "backbone `mock` has no task `{task}`: its toy tasks are traverse, thread"
            )));
        }
    };
    let env = ToyEnv::new(task, setting);
    let model: BoxModel = Box::new(MockWam::for_env(&env));
    let monitor: Box<dyn ProgressMonitor> = Box::new(env.oracle());
    Ok(Instance { env: Box::new(env), model, monitor: Some(monitor), kappa: KappaTable::default() })
}

#[cfg(not(feature = "demo"))]
fn mock_instance(_task: &str, _setting: &str) -> Result<Instance> {
    Err(Error::FeatureDisabled { backend: "mock", feature: "demo" })
}

#[cfg(feature = "mujoco")]
fn suite_instance(build: &Build<'_>, dir: &std::path::Path, card: &ModelCard) -> Result<Instance> {
    use tempo_adapters::suite::{BenchEnv, Setting};
    let backbone = build.backbone;
    let runtime = model_runtime(build.runtime)?;
    let env = BenchEnv::new(build.task, Setting::named(build.setting.name())?)?;
    let opts = tempo_backends::RuntimeOptions { threads: build.intra_threads };
    let env: Box<dyn Environment> = if card.image_side().is_some() { rendered(env)? } else { Box::new(env) };
    let model = tempo_adapters::zoo::open(card.clone(), runtime, opts)
        .context_with(|| format!("cannot load the model in {}", dir.display()))?;
    let (monitor, kappa) = match backbone.monitor.as_ref().filter(|_| build.with_monitor) {
        Some(m) => {
            let deployment = (card.horizon, build.n_p);
            let (monitor, kappa) = open_monitor(m, runtime, opts, deployment).context_with(|| {
                format!("cannot load the monitor of backbone `{}` ({})", backbone.name, m.dir.display())
            })?;
            (Some(monitor), kappa)
        }
        None => (None, KappaTable::default()),
    };
    Ok(Instance { env, model, monitor, kappa })
}

/// The planner and the environment it reads, with the backbone's monitor when the job's scheme is
/// TempoWAM. The planner returns no features, so the monitor encodes each observation itself
/// (feature source `own`); a spec that asks for `shared` features is refused.
#[cfg(feature = "mujoco")]
fn planner_instance(
    build: &Build<'_>,
    params: tempo_adapters::suite::planner::PlannerParams,
) -> Result<Instance> {
    use tempo_adapters::suite::{Setting, SuiteTask, planner};
    let backbone = build.backbone;
    let task = SuiteTask::load(build.task)?;
    let (env, model) = planner::privileged_pair(task, Setting::named(build.setting.name())?, params)?;
    let (monitor, kappa) = match backbone.monitor.as_ref().filter(|_| build.with_monitor) {
        Some(m) => {
            if m.source == Some(tempo_backends::FeatureSource::Shared) {
                return Err(Error::config(
                    format!("monitors.{}.source", backbone.name),
                    "= \"shared\": the planner returns no features; use \"own\" (the monitor runs its encoder)",
                ));
            }
            let m = MonitorSpec { source: Some(tempo_backends::FeatureSource::Own), ..m.clone() };
            let runtime = model_runtime(build.runtime)?;
            let opts = tempo_backends::RuntimeOptions { threads: build.intra_threads };
            let (monitor, kappa) = open_monitor(&m, runtime, opts, (planner::HORIZON, build.n_p))
                .context_with(|| {
                    format!("cannot load the monitor of backbone `{}` ({})", backbone.name, m.dir.display())
                })?;
            (Some(monitor), kappa)
        }
        None => (None, KappaTable::default()),
    };
    Ok(Instance { env: Box::new(env), model: Box::new(model), monitor, kappa })
}

/// `env` with the camera frame in every observation (for a model that reads images).
#[cfg(feature = "renderer")]
fn rendered(env: tempo_adapters::suite::BenchEnv) -> Result<Box<dyn Environment>> {
    let env = tempo_adapters::suite::camera::RenderedEnv::new(env)
        .context_with(|| "cannot open the offscreen renderer (EGL) that the model's images need".into())?;
    Ok(Box::new(env))
}

#[cfg(all(feature = "mujoco", not(feature = "renderer")))]
fn rendered(_env: tempo_adapters::suite::BenchEnv) -> Result<Box<dyn Environment>> {
    Err(Error::refused("this model reads camera images: rebuild with `--features renderer`"))
}

/// The monitor a spec names, with its calibration; it runs on `runtime` unless the spec names one.
/// The calibration must have been fitted for the deployment `(horizon, n_p)`.
pub fn open_monitor(
    m: &MonitorSpec,
    runtime: Runtime,
    opts: tempo_backends::RuntimeOptions,
    (horizon, n_p): (usize, usize),
) -> Result<(Box<dyn ProgressMonitor>, KappaTable)> {
    let runtime = m.runtime.unwrap_or(runtime);
    let monitor = tempo_adapters::monitor::RpmMonitor::open_at(&m.dir, runtime, opts, m.source, m.precision)?;
    let kappa = match &m.calibration {
        Some(path) => {
            let cal = crate::monitor::Calibration::load(path, monitor.card())?;
            cal.check_deployment(path, horizon, n_p)?;
            cal.kappa_table()?
        }
        None => KappaTable::default(),
    };
    Ok((Box::new(monitor), kappa))
}

#[cfg(not(feature = "mujoco"))]
fn suite_instance(_build: &Build<'_>, dir: &std::path::Path, _card: &ModelCard) -> Result<Instance> {
    Err(Error::refused(format!(
        "model {} runs on TempoBench, which needs the `mujoco` feature: rebuild with `--features mujoco`",
        dir.display()
    )))
}
