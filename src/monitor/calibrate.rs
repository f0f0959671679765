//! `tempo monitor calibrate`: the offline `kappa_task` of every task (DESIGN.md section 3, step 7),
//! written as the calibration file the TempoWAM scheme loads ([`Calibration`], which lives in
//! `tempo-backends` beside the monitor card and is re-exported here).
//!
//! The monitor runs autoregressively over each demonstration at the decision points a deployment
//! visits with every slice accepted; each episode gives `kappa_ep` (least squares of the estimates
//! on `x_u = u / T_bar`), and the task's factor is their median. The file names the monitor it
//! belongs to by its card's hash, so a calibration is never applied to another monitor.

pub use tempo_backends::{CALIBRATION_FORMAT, Calibration, TaskCalibration};
#[cfg(feature = "burn")]
use {
    super::replay::Replay,
    crate::bar::progress_bar,
    anyhow::{Context, bail, ensure},
    std::collections::BTreeMap,
    std::path::PathBuf,
    tempo_adapters::dataset,
    tempo_backends::FeatureSource,
    tempo_core::{fit_kappa_episode, kappa_task},
};

/// What `tempo monitor calibrate` runs.
#[cfg(feature = "burn")]
#[derive(Debug, Clone)]
pub struct CalibrateArgs {
    /// Monitor folder.
    pub monitor: PathBuf,
    /// Demonstration datasets.
    pub datasets: Vec<PathBuf>,
    /// Only these task ids (empty: every task of the datasets).
    pub tasks: Vec<String>,
    /// Deployment chunk size (default: that of the monitor's feature model).
    pub horizon: Option<usize>,
    /// Feature source (default: the card's).
    pub source: Option<FeatureSource>,
    /// Runtime of the encoder.
    pub encoder_runtime: String,
    /// Output file (default `<monitor>/calibration.json`).
    pub out: Option<PathBuf>,
    /// Feature cache.
    pub cache: PathBuf,
    /// Progress bar.
    pub progress: bool,
}

#[cfg(any(feature = "burn", feature = "mujoco"))]
/// The task id of an instruction: the TempoBench task's id where it is one, else the instruction.
pub(crate) fn task_id(instruction: &str) -> (String, Option<f32>) {
    #[cfg(feature = "mujoco")]
    if let Some(def) = tempo_adapters::suite::all().iter().find(|d| d.instruction == instruction) {
        return (def.id.to_string(), Some(def.t_bar));
    }
    (instruction.to_string(), None)
}

/// Fits every task and writes the calibration file and its plot (`<file>.png`, kappa per task);
/// returns the calibration and the file's path.
#[cfg(feature = "burn")]
pub fn run(a: &CalibrateArgs) -> anyhow::Result<(Calibration, PathBuf)> {
    ensure!(!a.datasets.is_empty(), "give at least one --dataset");
    let mut replay = Replay::open(&a.monitor, a.horizon, a.source, &a.encoder_runtime)?;
    let (horizon, source) = (replay.spacing.horizon, replay.spacing.source);

    // task id -> (instruction, T_bar from the benchmark if known, per-episode (points, len))
    type Fits = Vec<(Vec<(usize, f32)>, usize)>;
    let mut per_task: BTreeMap<String, (String, Option<f32>, Fits)> = BTreeMap::new();
    for dir in &a.datasets {
        let data = dataset::read(dir).with_context(|| format!("cannot read dataset {}", dir.display()))?;
        let features = replay.features(&data, dir, &a.cache, a.progress)?;
        let bar = progress_bar(data.episodes.len(), a.progress, "{pos}/{len} demonstrations  eta {eta}");
        for (e, ep) in data.episodes.iter().enumerate() {
            bar.inc(1);
            let instruction = &data.meta.tasks[ep.task_index];
            let (id, t_bar) = task_id(instruction);
            if !a.tasks.is_empty() && !a.tasks.contains(&id) {
                continue;
            }
            let points = replay.episode(&data, &features, e)?;
            if points.is_empty() {
                continue;
            }
            let len = ep.actions.len() / data.meta.action_dim();
            let entry = per_task.entry(id).or_insert_with(|| (instruction.clone(), t_bar, Vec::new()));
            entry.2.push((points, len));
        }
        bar.finish_and_clear();
    }
    for t in &a.tasks {
        if !per_task.contains_key(t) {
            bail!(
                "no dataset has demonstrations of task `{t}`: record them with `tempo demos --task {t}` or drop --task {t}"
            );
        }
    }
    ensure!(!per_task.is_empty(), "the datasets give no decision points to calibrate on");
    let mut tasks = BTreeMap::new();
    for (id, (instruction, t_bar, fits)) in per_task {
        // T_bar: the benchmark's (what deployment uses), else the demonstrations' mean length.
        let t_bar = t_bar.unwrap_or_else(|| fits.iter().map(|f| f.1 as f32).sum::<f32>() / fits.len() as f32);
        let kappas =
            fits.iter().map(|(points, _)| fit_kappa_episode(points, t_bar)).collect::<Result<Vec<_>, _>>()?;
        let kappa = kappa_task(&kappas)?;
        let lo = kappas.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = kappas.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        tasks.insert(
            id,
            TaskCalibration { instruction, t_bar, episodes: kappas.len(), kappa, kappa_ep_range: (lo, hi) },
        );
    }
    let card = &replay.card;
    let cal = Calibration {
        format: CALIBRATION_FORMAT.into(),
        monitor: card.name.clone(),
        monitor_sha256: card.hash().to_string(),
        horizon,
        n_p: card.n_p,
        source,
        datasets: a.datasets.clone(),
        tasks,
        check: None,
    };
    let path = a.out.clone().unwrap_or_else(|| a.monitor.join("calibration.json"));
    cal.save(&path)?;
    let bars: Vec<(String, f64)> = cal.tasks.iter().map(|(t, c)| (t.clone(), c.kappa as f64)).collect();
    crate::plot::bar_chart(
        &path.with_extension("png"),
        &format!("kappa_task per task: {} (chunks of {}, {:?} features)", cal.monitor, horizon, source),
        "kappa_task (median of kappa_ep)",
        &bars,
        1.0,
    )?;
    Ok((cal, path))
}
