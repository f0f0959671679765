//! Running an evaluation: a pool of workers, one environment and model each, results appended as
//! JSONL so that an interrupted run resumes where it stopped.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::OpenOptions;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use tempo_core::{
    AacScheme, AutoHorizonScheme, BoxScheme, DeltaBook, DeltaParams, EpisodeReport, Error, Executor,
    FixedScheme, Result, ResultExt, SharedDeltaBook, write_atomic,
};

use super::backbone::{Instance, instance};
use super::config::SchemeSpec;
use super::folder::{RunLock, claim, results_path};
use super::plan::{EvalPlan, JobKey};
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

/// Reads `results.jsonl`; a torn last line (an interrupted write) is dropped and the file rewritten
/// without it. A line elsewhere that is not an episode record is reported on standard error with
/// its number and skipped, so the valid episodes of every other line stay usable (a resume runs
/// the skipped episode again); the file itself is left as it is.
pub fn read_results(dir: &Path) -> Result<Vec<EpisodeLine>> {
    Ok(read_result_lines(dir)?.into_iter().map(|(_, l)| l).collect())
}

/// [`read_results`] with each episode's line as it is in the file (its checksum included).
pub(super) fn read_result_lines(dir: &Path) -> Result<Vec<(String, EpisodeLine)>> {
    let path = results_path(dir);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).context_with(|| format!("cannot read {}", path.display())),
    };
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        match verified(line)
            .and_then(|body| serde_json::from_str::<EpisodeLine>(&body).map_err(|e| e.to_string()))
        {
            Ok(l) => out.push((line.to_string(), l)),
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {
                let kept: String = lines[..i].iter().map(|l| format!("{l}\n")).collect();
                write_atomic(&path, kept.as_bytes())?;
            }
            Err(e) => eprintln!(
                "warning: {} line {} is not an episode record ({e}); it is skipped, the other lines are used",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(out)
}

/// What ends every results line: its checksum, the first 16 hex digits of the SHA-256 of the
/// line without it, so a line damaged on disk is told apart from a valid record.
const CHECK: &str = ",\"check\":\"";

/// `json` (one object) with its checksum as the last field.
fn with_check(json: &str) -> String {
    let body = json.strip_suffix('}').expect("an episode line is a JSON object");
    format!("{body}{CHECK}{}\"}}", digest(json))
}

/// The record of `line` without its checksum; an error when the checksum does not match. Lines
/// written before checksums existed are taken as they are.
fn verified(line: &str) -> Result<std::borrow::Cow<'_, str>, String> {
    let Some(at) = line.rfind(CHECK) else { return Ok(line.into()) };
    let (body, tail) = (&line[..at], &line[at + CHECK.len()..]);
    let Some(want) = tail.strip_suffix("\"}") else { return Ok(line.into()) };
    let json = format!("{body}}}");
    if digest(&json) == want {
        Ok(json.into())
    } else {
        Err("its checksum does not match: the line was damaged".into())
    }
}

fn digest(json: &str) -> String {
    tempo_backends::hex_sha256(json.as_bytes())[..16].to_string()
}

/// The names a job's episodes carry in `results.jsonl`: backbone, runtime, scheme, task, setting.
type JobNames = (String, String, String, String, String);

fn job_names(plan: &EvalPlan, key: JobKey) -> JobNames {
    (
        plan.backbone(key).name.clone(),
        plan.runtime(key).to_string(),
        plan.scheme(key).to_string(),
        plan.task(key).to_string(),
        plan.setting(key).name().to_string(),
    )
}

/// The delta' book of a job's (backbone, runtime, scheme, setting): its key is the job's with the
/// task left out.
fn book_key(key: JobKey) -> JobKey {
    JobKey { task: 0, ..key }
}

/// The job's scheme, built around the instance's monitor and calibration (taken out of `inst`).
fn build_scheme(
    plan: &EvalPlan,
    key: JobKey,
    inst: &mut Instance,
    books: &HashMap<JobKey, SharedDeltaBook>,
) -> Result<BoxScheme> {
    let core = &plan.config().core;
    let spec = plan.scheme(key);
    Ok(match spec {
        SchemeSpec::Fixed(k) => Box::new(FixedScheme::new(k.unwrap_or(core.fixed.k))),
        SchemeSpec::Tempo(_) => {
            let book = books.get(&book_key(key)).cloned().expect("tempowam jobs get a delta' book");
            let Some(monitor) = inst.monitor.take() else {
                return Err(Error::refused(format!(
                    "scheme `{spec}` needs a progress monitor, and this build has none for backbone `{}`",
                    plan.backbone(key).name
                )));
            };
            let kappa = std::mem::take(&mut inst.kappa);
            Box::new(spec.tempo_config(&core.tempo).build(monitor, kappa, book)?.with_name(spec.to_string()))
        }
        SchemeSpec::Aac(_) => Box::new(AacScheme::new(spec.aac_params(&core.aac))),
        SchemeSpec::AutoHorizon(_) => {
            Box::new(AutoHorizonScheme::new(spec.auto_horizon_params(&core.auto_horizon)))
        }
    })
}

/// Makes the delta' book at `path` hold what the results say it must: the results' outcomes
/// folded in order. A book that disagrees (missing, edited, copied from another setting, or
/// holding an episode whose results line an interrupt lost) is rebuilt from them, with a note on
/// standard error.
fn reconcile(path: &Path, params: &DeltaParams, outcomes: &[(String, bool)]) -> Result<()> {
    let want = DeltaBook::replay(params, outcomes.iter().map(|(t, s)| (t.as_str(), *s)));
    let have = match DeltaBook::load(path) {
        Ok(book) => Some(book),
        Err(e) => {
            eprintln!("warning: {e}");
            None
        }
    };
    if have.as_ref() != Some(&want) {
        eprintln!(
            "warning: {} disagrees with results.jsonl ({} episodes); rebuilt from the results",
            path.display(),
            outcomes.len()
        );
        want.save(path)?;
    }
    Ok(())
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

/// Runs every episode of `plan` not yet in `out/results.jsonl`.
pub fn run(plan: &EvalPlan, out: &Path, threads: usize, progress: bool) -> Result<RunStats> {
    let cfg = plan.config();
    std::fs::create_dir_all(out).context_with(|| format!("cannot create {}", out.display()))?;
    let _lock = RunLock::take(out)?;
    claim(plan, out)?;
    // The seeds already run, by the names their lines carry, and each delta' book's outcomes in
    // the order they were folded.
    let mut done: HashMap<JobNames, HashSet<u64>> = HashMap::new();
    let mut outcomes: HashMap<String, Vec<(String, bool)>> = HashMap::new();
    for l in read_results(out)? {
        let book = format!("{}-{}-{}-{}", l.backbone, l.runtime, l.report.scheme, l.report.setting);
        outcomes.entry(book).or_default().push((l.report.task.clone(), l.report.success));
        let names = (l.backbone, l.runtime, l.report.scheme, l.report.task, l.report.setting);
        done.entry(names).or_default().insert(l.report.seed);
    }
    let jobs = plan.jobs();
    // One delta' book per (backbone, runtime, scheme, setting), persisted after every episode; jobs
    // whose names coincide share the file's book.
    let mut by_file: BTreeMap<String, SharedDeltaBook> = BTreeMap::new();
    let mut books: HashMap<JobKey, SharedDeltaBook> = HashMap::new();
    for &key in jobs {
        if !plan.scheme(key).is_tempo() || books.contains_key(&book_key(key)) {
            continue;
        }
        let (b, r, s, _, setting) = job_names(plan, key);
        let name = format!("{b}-{r}-{s}-{setting}");
        let book = match by_file.get(&name) {
            Some(book) => book.clone(),
            None => {
                let path = out.join("delta").join(format!("{}.json", name.replace([':', '/'], "_")));
                let params = plan.scheme(key).tempo_config(&cfg.core.tempo).delta;
                reconcile(&path, &params, outcomes.get(&name).map_or(&[][..], Vec::as_slice))?;
                let book = SharedDeltaBook::open(path)?;
                by_file.insert(name, book.clone());
                book
            }
        };
        books.insert(book_key(key), book);
    }
    let resumed = done.values().map(HashSet::len).sum::<usize>();
    let total = jobs.len() * cfg.trials;
    let bar = progress_bar(total, progress, "{pos}/{len} episodes  SR {msg}  eta {eta}");
    bar.set_position(resumed.min(total) as u64);
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(results_path(out))
        .context_with(|| format!("cannot open {}", results_path(out).display()))?;
    let sink = Mutex::new((file, 0usize, 0usize));
    let start = Instant::now();
    let ran = run_jobs(jobs, threads, |_, &key| -> Result<usize> {
        let names = job_names(plan, key);
        let (backbone, runtime, scheme, task, setting) = &names;
        let done = done.get(&names);
        let build = plan.build(key);
        // A calibration fitted for another n_p is refused: say which scheme asked for which.
        let mut inst = if build.with_monitor {
            instance(&build)
                .context_with(|| format!("scheme `{scheme}` runs TempoWAM with n_p = {}", build.n_p))?
        } else {
            instance(&build)?
        };
        let scheme_box = build_scheme(plan, key, &mut inst, &books)?;
        let mut builder = Executor::builder(inst.model).scheme(scheme_box);
        if let Some(m) = cfg.core.executor.max_steps {
            builder = builder.max_steps(m);
        }
        let mut exec = builder.build().context_with(|| format!("{backbone} on {task} under {scheme}"))?;
        let mut env = inst.env;
        let mut ran = 0;
        for i in 0..cfg.trials {
            let seed = cfg.seed + i as u64;
            if done.is_some_and(|d| d.contains(&seed)) {
                continue;
            }
            let mut report = exec
                .run_episode(&mut env, seed)
                .context_with(|| format!("{task} / {setting} / seed {seed}"))?;
            report.scheme.clone_from(scheme);
            let line = EpisodeLine { backbone: backbone.clone(), runtime: runtime.clone(), report };
            let mut text =
                with_check(&serde_json::to_string(&line).map_err(|e| Error::backend("serde_json", e))?);
            text.push('\n');
            let mut s = sink.lock().unwrap_or_else(|e| e.into_inner());
            s.0.write_all(text.as_bytes())
                .and_then(|_| s.0.flush())
                .context_with(|| "cannot append to results.jsonl".into())?;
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
        .context_with(|| format!("cannot open {}", out.join("runs.jsonl").display()))?;
    writeln!(runs, "{line}").context_with(|| "cannot append to runs.jsonl".into())?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(seed: u64) -> String {
        let report = EpisodeReport { seed, ..EpisodeReport::default() };
        let l = EpisodeLine { backbone: "mock".into(), runtime: "native".into(), report };
        serde_json::to_string(&l).unwrap()
    }

    #[test]
    fn an_unusable_line_is_skipped_and_the_others_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let text = format!("{}\n{{\"backbone\": 3}}\n{}\n", line(1), line(2));
        std::fs::write(results_path(dir.path()), &text).unwrap();
        let seeds: Vec<u64> = read_results(dir.path()).unwrap().iter().map(|l| l.report.seed).collect();
        assert_eq!(seeds, [1, 2]);
        assert_eq!(
            std::fs::read_to_string(results_path(dir.path())).unwrap(),
            text,
            "the file is left as it is"
        );
        // A torn last line is still dropped from the file.
        std::fs::write(results_path(dir.path()), format!("{}\n{{\"backb", line(1))).unwrap();
        assert_eq!(read_results(dir.path()).unwrap().len(), 1);
        assert_eq!(std::fs::read_to_string(results_path(dir.path())).unwrap(), format!("{}\n", line(1)));
    }

    /// The calls of every episode of `scheme` on the toy with `[core.fixed] k = 12`.
    fn calls_under(scheme: SchemeSpec) -> Vec<usize> {
        let mut cfg = super::super::EvalConfig { trials: 3, schemes: vec![scheme], ..Default::default() };
        cfg.core.fixed.k = 12;
        let plan = EvalPlan::resolve(&cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        run(&plan, dir.path(), 1, false).unwrap();
        read_results(dir.path()).unwrap().iter().map(|l| l.report.calls).collect()
    }

    #[test]
    fn plain_fixed_runs_the_config_s_k() {
        let fixed = calls_under(SchemeSpec::Fixed(None));
        assert_eq!(fixed, calls_under(SchemeSpec::Fixed(Some(12))));
        assert_ne!(fixed, calls_under(SchemeSpec::Fixed(Some(24))));
    }

    #[test]
    #[cfg(all(feature = "mujoco", feature = "ort"))]
    fn a_calibration_for_another_n_p_is_refused_naming_the_scheme() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut cfg = super::super::EvalConfig {
            trials: 1,
            backbones: vec!["fastwam".into()],
            runtimes: vec!["ort".parse().unwrap()],
            schemes: vec!["tempowam(n_p=8)".parse().unwrap()],
            tasks: vec!["reach".into()],
            settings: vec![super::super::SettingName::Clean],
            ..Default::default()
        };
        for dir in cfg.models.values_mut() {
            *dir = root.join(&*dir);
        }
        for m in cfg.monitors.values_mut() {
            m.dir = root.join(&m.dir);
            m.calibration = m.calibration.as_ref().map(|c| root.join(c));
        }
        let plan = EvalPlan::resolve(&cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let Err(err) = run(&plan, dir.path(), 1, false) else {
            panic!("a calibration for n_p = 10 ran n_p = 8")
        };
        let err = err.chain();
        assert!(err.contains("scheme `tempowam(n_p=8)` runs TempoWAM with n_p = 8"), "{err}");
        assert!(err.contains("fitted for chunks of 32 actions with n_p = 10"), "{err}");
    }

    #[test]
    fn a_scheme_s_own_delta_constants_update_and_replay_its_book() {
        let scheme: SchemeSpec = "tempowam(eta=0.2, target=0.5)".parse().unwrap();
        let cfg = super::super::EvalConfig { trials: 4, schemes: vec![scheme], ..Default::default() };
        let plan = EvalPlan::resolve(&cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        run(&plan, dir.path(), 1, false).unwrap();
        let path = dir.path().join("delta/mock-native-tempowam(target=0.5, eta=0.2)-clean.json");
        let made = std::fs::read(&path).unwrap();
        // The results replay to the same book under the scheme's constants, so a resume keeps it.
        let outcomes: Vec<(String, bool)> = read_results(dir.path())
            .unwrap()
            .into_iter()
            .filter(|l| l.report.setting == "clean")
            .map(|l| (l.report.task, l.report.success))
            .collect();
        let want = DeltaBook::replay(
            &scheme.tempo_config(&cfg.core.tempo).delta,
            outcomes.iter().map(|(t, s)| (t.as_str(), *s)),
        );
        assert_eq!(DeltaBook::load(&path).unwrap(), want);
        assert_ne!(
            DeltaBook::replay(&cfg.core.tempo.delta, outcomes.iter().map(|(t, s)| (t.as_str(), *s))),
            want,
            "the base constants would fold the outcomes into another book"
        );
        assert_eq!(run(&plan, dir.path(), 1, false).unwrap().ran, 0);
        assert_eq!(std::fs::read(&path).unwrap(), made);
    }

    #[test]
    fn a_delta_book_that_disagrees_with_the_results_is_rebuilt_from_them() {
        let cfg =
            super::super::EvalConfig { trials: 4, schemes: vec![SchemeSpec::TEMPOWAM], ..Default::default() };
        let plan = EvalPlan::resolve(&cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        run(&plan, dir.path(), 1, false).unwrap();
        let path = dir.path().join("delta/mock-native-tempowam-clean.json");
        let made = std::fs::read(&path).unwrap();
        for spoil in [
            |p: &Path| std::fs::remove_file(p).unwrap(),
            |p: &Path| {
                std::fs::write(p, r#"{"tasks": {"traverse": {"delta": 50.0, "s_hat": 0.5, "episodes": 4}}}"#)
                    .unwrap()
            },
            |p: &Path| {
                let other = p.with_file_name("mock-native-tempowam-randomized.json");
                std::fs::copy(other, p).unwrap();
            },
        ] {
            spoil(&path);
            let stats = run(&plan, dir.path(), 1, false).unwrap();
            assert_eq!(stats.ran, 0);
            assert_eq!(std::fs::read(&path).unwrap(), made);
        }
    }

    #[test]
    fn a_results_line_carries_its_checksum_and_a_damaged_one_is_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (with_check(&line(1)), with_check(&line(2)));
        assert!(a.ends_with("\"}") && a.contains(",\"check\":\""), "{a}");
        assert_eq!(verified(&a).unwrap(), line(1));
        // One digit of the seed changed: still JSON, still an episode, but not what was written.
        let damaged = b.replacen("\"seed\":2", "\"seed\":7", 1);
        assert!(verified(&damaged).is_err());
        // Lines from before checksums read as they are.
        let text = format!("{a}\n{damaged}\n{}\n", line(3));
        std::fs::write(results_path(dir.path()), text).unwrap();
        let seeds: Vec<u64> = read_results(dir.path()).unwrap().iter().map(|l| l.report.seed).collect();
        assert_eq!(seeds, [1, 3]);
    }
}
