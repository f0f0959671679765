//! `tempo demo`: the toy task with the mock WAM under fixed-k and TempoWAM (oracle monitor).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;
use tempo_core::testing::{DEMO_SEEDS, MockWam, ToyEnv, ToyTask};
use tempo_core::{
    BoxScheme, Config, EpisodeReport, Executor, FixedScheme, KappaTable, SharedDeltaBook, Summary,
    write_atomic,
};

use crate::bar::progress_bar;
use crate::pool::run_jobs;

/// What to run.
#[derive(Debug, Clone, Serialize)]
pub struct DemoOptions {
    /// Episodes per task, setting and scheme.
    pub episodes: usize,
    /// Seed of the first episode; episode `i` uses `seed + i` under every scheme.
    pub seed: u64,
    /// Worker threads.
    pub threads: usize,
    /// Where results go (`None`: nowhere).
    pub out: Option<PathBuf>,
    /// Core configuration (scheme constants).
    pub config: Config,
    /// Show a progress bar.
    #[serde(skip)]
    pub progress: bool,
}

/// What came out.
pub struct DemoResult {
    /// Every episode, in job order.
    pub reports: Vec<EpisodeReport>,
    /// The table.
    pub summary: Summary,
    /// Wall time of the episodes.
    pub wall_seconds: f64,
}

const TASKS: [ToyTask; 2] = [ToyTask::Traverse, ToyTask::Thread];
const SETTINGS: [&str; 2] = ["clean", "randomized"];

#[derive(Debug, Clone, Copy)]
enum Kind {
    Fixed(usize),
    Tempo,
}

struct Job {
    task: ToyTask,
    setting: &'static str,
    kind: Kind,
}

/// Runs the demo.
pub fn run(opts: &DemoOptions) -> anyhow::Result<DemoResult> {
    opts.config.validate()?;
    if opts.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let last = opts.seed.checked_add(opts.episodes as u64).context("--seed + --episodes overflows u64")?;
    if opts.seed < DEMO_SEEDS.end && last > DEMO_SEEDS.start {
        bail!(
            "evaluation seeds {}..{} overlap the seeds {}..{} that measure T_bar from expert demonstrations; pick another --seed",
            opts.seed,
            last,
            DEMO_SEEDS.start,
            DEMO_SEEDS.end
        );
    }
    let k = opts.config.fixed.k;
    let mut kinds = vec![Kind::Fixed(k)];
    if k / 2 >= 1 && k / 2 != k {
        kinds.push(Kind::Fixed(k / 2));
    }
    kinds.push(Kind::Tempo);
    let mut jobs = Vec::new();
    for setting in SETTINGS {
        for task in TASKS {
            jobs.extend(kinds.iter().map(|&kind| Job { task, setting, kind }));
        }
    }
    // One delta' book per setting, fresh for every run so the demo replays from its seed.
    let books: Vec<SharedDeltaBook> = SETTINGS.iter().map(|_| SharedDeltaBook::in_memory()).collect();

    let total = jobs.len() * opts.episodes;
    let bar = progress_bar(total, opts.progress, "{pos}/{len} episodes  {per_sec}  eta {eta}  {msg}");
    let start = Instant::now();
    let per_job = run_jobs(&jobs, opts.threads, |_, job| -> anyhow::Result<Vec<EpisodeReport>> {
        let mut env = ToyEnv::new(job.task, job.setting);
        let model = MockWam::for_env(&env);
        let scheme: BoxScheme = match job.kind {
            Kind::Fixed(k) => Box::new(FixedScheme::new(k)),
            Kind::Tempo => {
                let book =
                    books[SETTINGS.iter().position(|s| *s == job.setting).expect("known setting")].clone();
                Box::new(opts.config.tempo.build(env.oracle(), KappaTable::default(), book)?)
            }
        };
        let mut builder = Executor::builder(model).scheme(scheme);
        if let Some(m) = opts.config.executor.max_steps {
            builder = builder.max_steps(m);
        }
        let mut exec = builder.build()?;
        let mut out = Vec::with_capacity(opts.episodes);
        for i in 0..opts.episodes {
            let seed = opts.seed + i as u64;
            let r = exec
                .run_episode(&mut env, seed)
                .with_context(|| format!("{} / {} / seed {seed}", job.task.id(), job.setting))?;
            out.push(r);
            bar.inc(1);
        }
        Ok(out)
    })?;
    bar.finish_and_clear();
    let wall_seconds = start.elapsed().as_secs_f64();
    let reports: Vec<EpisodeReport> = per_job.into_iter().flatten().collect();
    let summary = Summary::from_reports(&reports);

    if let Some(dir) = &opts.out {
        let mut lines = String::new();
        for r in &reports {
            lines.push_str(&serde_json::to_string(r)?);
            lines.push('\n');
        }
        write_atomic(&dir.join("episodes.jsonl"), lines.as_bytes())?;
        write_atomic(&dir.join("summary.json"), summary.to_json().as_bytes())?;
        write_atomic(&dir.join("summary.md"), summary.to_markdown().as_bytes())?;
        let resolved = format!(
            "# tempo demo: resolved configuration (loadable with --config)\n\
             # command: tempo demo --episodes {} --seed {}   (threads do not change results; this run used {})\n\
             # seeds: {}..{}; T_bar from expert seeds {}..{}; wall time {:.2} s\n\n{}",
            opts.episodes,
            opts.seed,
            opts.threads,
            opts.seed,
            last,
            DEMO_SEEDS.start,
            DEMO_SEEDS.end,
            wall_seconds,
            opts.config.to_toml()
        );
        write_atomic(&dir.join("config.toml"), resolved.as_bytes())?;
        for (setting, book) in SETTINGS.iter().zip(&books) {
            book.snapshot().save(&dir.join(format!("delta-{setting}.json")))?;
        }
    }
    Ok(DemoResult { reports, summary, wall_seconds })
}
