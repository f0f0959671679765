//! Running an evaluation: a pool of workers, one environment and model each, results appended as
//! JSONL so that an interrupted run resumes where it stopped.

use std::collections::{BTreeMap, HashSet};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use tempo_core::testing::DEMO_SEEDS;
use tempo_core::{
    AacScheme, AutoHorizonScheme, BoxScheme, EpisodeReport, Executor, FixedScheme, KappaTable,
    SharedDeltaBook, write_atomic,
};

use super::backbone::{check, instance};
use super::config::{EvalConfig, SchemeSpec};
use crate::bar::progress_bar;
use crate::pool::run_jobs;

/// One line of `results.jsonl`: an episode and where it ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLine {
    /// Backbone name.
    pub backbone: String,
    /// Runtime name.
    pub runtime: String,
    /// The episode (its `scheme` is the name from the config).
    #[serde(flatten)]
    pub report: EpisodeReport,
}

/// The results file of a run folder.
pub fn results_path(dir: &Path) -> PathBuf {
    dir.join("results.jsonl")
}

/// Reads `results.jsonl`; a torn last line (an interrupted write) is dropped and the file rewritten
/// without it. A malformed line elsewhere is an error naming it.
pub fn read_results(dir: &Path) -> anyhow::Result<Vec<EpisodeLine>> {
    let path = results_path(dir);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        match serde_json::from_str::<EpisodeLine>(line) {
            Ok(l) => out.push(l),
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {
                let kept: String = lines[..i].iter().map(|l| format!("{l}\n")).collect();
                write_atomic(&path, kept.as_bytes())?;
            }
            Err(e) => bail!(
                "{} line {} is not an episode record: {e}; fix or delete the file",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(out)
}

/// Evaluation seeds must be disjoint from every demonstration seed range (the toy's and TempoBench's),
/// so no evaluation episode repeats one the monitor or the model was trained or calibrated on.
pub fn check_seeds(cfg: &EvalConfig) -> anyhow::Result<()> {
    let last = cfg.seed + cfg.trials as u64;
    let mut ranges = vec![("the toy's", DEMO_SEEDS)];
    #[cfg(feature = "mujoco")]
    ranges.push(("TempoBench's", tempo_adapters::suite::DEMO_SEEDS));
    for (whose, range) in ranges {
        if cfg.seed < range.end && last > range.start {
            bail!(
                "evaluation seeds {}..{last} overlap {whose} demonstration seeds {}..{}: pick another `seed`",
                cfg.seed,
                range.start,
                range.end
            );
        }
    }
    Ok(())
}

/// One unit of work: every trial of one combination.
struct Job {
    backbone: String,
    runtime: String,
    scheme: String,
    task: String,
    setting: String,
}

#[allow(clippy::too_many_arguments)]
fn build_scheme(
    spec: &SchemeSpec,
    name: &str,
    cfg: &EvalConfig,
    monitor: Option<Box<dyn tempo_core::ProgressMonitor>>,
    kappa: KappaTable,
    backbone: &str,
    default_k: usize,
    book: Option<SharedDeltaBook>,
) -> anyhow::Result<BoxScheme> {
    Ok(match spec {
        SchemeSpec::Fixed(k) => Box::new(FixedScheme::new(k.unwrap_or(default_k))),
        SchemeSpec::Tempo(_) => {
            let book = book.expect("tempowam jobs get a delta' book");
            let Some(monitor) = monitor else {
                bail!(
                    "scheme `{name}` needs a progress monitor, and this build has none for backbone `{backbone}`"
                )
            };
            Box::new(spec.tempo_config(&cfg.core.tempo).build(monitor, kappa, book)?.with_name(name))
        }
        SchemeSpec::Aac => Box::new(AacScheme::new(cfg.core.aac.clone())),
        SchemeSpec::AutoHorizon => Box::new(AutoHorizonScheme::new(cfg.core.auto_horizon)),
    })
}

/// What a run did.
pub struct RunStats {
    /// Episodes run now.
    pub ran: usize,
    /// Episodes found already done.
    pub resumed: usize,
    /// Wall time.
    pub wall_seconds: f64,
}

/// Runs every episode of `cfg` not yet in `out/results.jsonl`.
pub fn run(cfg: &EvalConfig, out: &Path, threads: usize, progress: bool) -> anyhow::Result<RunStats> {
    cfg.validate()?;
    check_seeds(cfg)?;
    for b in &cfg.backbones {
        for r in &cfg.runtimes {
            check(cfg, b, r).with_context(|| format!("backbone `{b}` on runtime `{r}`"))?;
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let resolved = cfg.to_toml();
    let cfg_path = out.join("config.toml");
    match std::fs::read_to_string(&cfg_path) {
        Ok(old) if old != resolved => bail!(
            "{} holds results of another config: resume only with the same config, or pick another --out",
            out.display()
        ),
        Ok(_) => {}
        Err(_) => write_atomic(&cfg_path, resolved.as_bytes())?,
    }
    let done: HashSet<(String, String, String, String, String, u64)> = read_results(out)?
        .into_iter()
        .map(|l| (l.backbone, l.runtime, l.report.scheme, l.report.task, l.report.setting, l.report.seed))
        .collect();

    let mut jobs = Vec::new();
    for backbone in &cfg.backbones {
        for runtime in &cfg.runtimes {
            for scheme in cfg.schemes_of(backbone) {
                for setting in &cfg.settings {
                    for task in &cfg.tasks {
                        jobs.push(Job {
                            backbone: backbone.clone(),
                            runtime: runtime.clone(),
                            scheme: scheme.clone(),
                            task: task.clone(),
                            setting: setting.clone(),
                        });
                    }
                }
            }
        }
    }
    // One delta' book per (backbone, runtime, scheme, setting), persisted after every episode.
    let mut books: BTreeMap<String, SharedDeltaBook> = BTreeMap::new();
    for j in &jobs {
        let key = format!("{}-{}-{}-{}", j.backbone, j.runtime, j.scheme, j.setting);
        if SchemeSpec::parse(&j.scheme)?.is_tempo() && !books.contains_key(&key) {
            let path = out.join("delta").join(format!("{}.json", key.replace([':', '/'], "_")));
            books.insert(key, SharedDeltaBook::open(path)?);
        }
    }
    let resumed = done.len();
    let total = jobs.len() * cfg.trials;
    let bar = progress_bar(total, progress, "{pos}/{len} episodes  SR {msg}  eta {eta}");
    bar.set_position(resumed.min(total) as u64);
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(results_path(out))
        .with_context(|| format!("cannot open {}", results_path(out).display()))?;
    let sink = Mutex::new((file, 0usize, 0usize));
    let start = Instant::now();
    let ran = run_jobs(&jobs, threads, |_, j| -> anyhow::Result<usize> {
        let spec = SchemeSpec::parse(&j.scheme)?;
        let inst = instance(cfg, &j.backbone, &j.runtime, &j.task, &j.setting, spec.is_tempo())?;
        let default_k = inst.model.spec().default_execution;
        let book = books.get(&format!("{}-{}-{}-{}", j.backbone, j.runtime, j.scheme, j.setting)).cloned();
        let scheme =
            build_scheme(&spec, &j.scheme, cfg, inst.monitor, inst.kappa, &j.backbone, default_k, book)?;
        let mut builder = Executor::builder(inst.model).scheme(scheme);
        if let Some(m) = cfg.core.executor.max_steps {
            builder = builder.max_steps(m);
        }
        let mut exec =
            builder.build().with_context(|| format!("{} on {} under {}", j.backbone, j.task, j.scheme))?;
        let mut env = inst.env;
        let mut ran = 0;
        for i in 0..cfg.trials {
            let seed = cfg.seed + i as u64;
            let key = (
                j.backbone.clone(),
                j.runtime.clone(),
                j.scheme.clone(),
                j.task.clone(),
                j.setting.clone(),
                seed,
            );
            if done.contains(&key) {
                continue;
            }
            let mut report = exec
                .run_episode(&mut env, seed)
                .with_context(|| format!("{} / {} / seed {seed}", j.task, j.setting))?;
            report.scheme.clone_from(&j.scheme);
            let line = EpisodeLine { backbone: j.backbone.clone(), runtime: j.runtime.clone(), report };
            let mut text = serde_json::to_string(&line)?;
            text.push('\n');
            let mut s = sink.lock().unwrap_or_else(|e| e.into_inner());
            s.0.write_all(text.as_bytes())
                .and_then(|_| s.0.flush())
                .context("cannot append to results.jsonl")?;
            s.1 += 1;
            s.2 += line.report.success as usize;
            bar.set_message(format!("{:.1}%", 100.0 * s.2 as f64 / s.1 as f64));
            bar.inc(1);
            ran += 1;
        }
        Ok(ran)
    })?;
    bar.finish_and_clear();
    let stats = RunStats { ran: ran.iter().sum(), resumed, wall_seconds: start.elapsed().as_secs_f64() };
    // One line per invocation: what ran, how, and how long (the report's wall time and command).
    let line = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "threads": threads,
        "episodes_run": stats.ran,
        "episodes_resumed": stats.resumed,
        "wall_seconds": stats.wall_seconds,
    });
    let mut runs = OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join("runs.jsonl"))
        .with_context(|| format!("cannot open {}", out.join("runs.jsonl").display()))?;
    writeln!(runs, "{line}").context("cannot append to runs.jsonl")?;
    Ok(stats)
}
