//! `tempo demos`: expert demonstrations of TempoBench as a LeRobot v3 dataset.

use std::path::PathBuf;

use anyhow::{Context, ensure};
use indicatif::ProgressBar;

use tempo_adapters::dataset::{DatasetMeta, DatasetWriter, Episode};
use tempo_adapters::suite::{
    self, BenchEnv, DEMO_SEEDS, Perturbation, Setting, SuiteTask, expert_episode_with,
};
use tempo_core::Image;

use crate::bar::progress_bar;
use crate::dagger::{self, DaggerOptions};
use crate::pool::run_jobs;

/// Names of the observation state's values (see `tempo_adapters::suite::STATE_DIM`).
pub const STATE_NAMES: [&str; 16] = [
    "tcp_x",
    "tcp_y",
    "tcp_z",
    "hand_yaw",
    "finger_opening",
    "a_x",
    "a_y",
    "a_z",
    "a_yaw",
    "b_x",
    "b_y",
    "b_z",
    "b_yaw",
    "goal_x",
    "goal_y",
    "goal_z",
];
/// Names of the action's values.
pub const ACTION_NAMES: [&str; 5] = ["dx", "dy", "dz", "dyaw", "gripper"];

/// What to record.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Dataset folder.
    pub out: PathBuf,
    /// Successful episodes per task.
    pub episodes: usize,
    /// Setting.
    pub setting: String,
    /// Tasks (empty: all).
    pub tasks: Vec<String>,
    /// First seed; must lie in the demonstration seed range.
    pub seed: u64,
    /// Replace an existing dataset.
    pub overwrite: bool,
    /// Record a 64x64 RGB image per frame (needs the `renderer` feature).
    pub images: bool,
    /// Noise on the executed motion values (the recorded actions stay the expert's); the default
    /// records the plain expert.
    pub perturb: Perturbation,
    /// DAgger: a model drives and every episode of the dataset is one labelled chunk (the expert's
    /// nominal-mode actions from a state the model reached; see [`crate::dagger`]). `episodes`
    /// then counts model rollouts per task, failed ones included.
    pub dagger: Option<DaggerOptions>,
    /// Worker threads.
    pub threads: usize,
    /// Progress bar.
    pub progress: bool,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct DemoSummary {
    /// Episodes per task (task id, kept, failed expert episodes skipped).
    pub per_task: Vec<(String, usize, usize)>,
    /// Frames written.
    pub frames: usize,
}

/// Records the demonstrations.
pub fn run(o: &DemoOptions) -> anyhow::Result<DemoSummary> {
    let setting = Setting::named(&o.setting)?;
    ensure!(o.episodes > 0, "--episodes must be at least 1");
    ensure!(
        o.perturb.sigma.is_finite() && o.perturb.sigma >= 0.0,
        "--perturb {} must be a finite standard deviation >= 0",
        o.perturb.sigma
    );
    ensure!(
        DEMO_SEEDS.contains(&o.seed) && o.seed + (o.episodes as u64) * 4 < DEMO_SEEDS.end,
        "--seed {} is out of range: demonstrations use seeds {}..{} (evaluation seeds lie below), so pick a seed in that range",
        o.seed,
        DEMO_SEEDS.start,
        DEMO_SEEDS.end
    );
    ensure!(
        o.dagger.is_none() || (!o.images && o.perturb.sigma == 0.0),
        "--dagger records states only and drives with the model: it cannot be combined with --images or --perturb"
    );
    ensure!(
        o.overwrite || !o.out.exists(),
        "{} already exists: pass --overwrite to replace it, or pick another --out",
        o.out.display()
    );
    // With --dagger the model's card is read once: it names the tasks the model can run.
    let card = o.dagger.as_ref().map(|d| tempo_backends::ModelCard::load(&d.model)).transpose()?;
    let defs: Vec<_> = if o.tasks.is_empty() {
        match &card {
            Some(card) => suite::known_by(&card.instructions),
            None => suite::all().iter().collect(),
        }
    } else {
        o.tasks.iter().map(|t| suite::find(t)).collect::<Result<_, _>>()?
    };
    if let (Some(d), Some(card)) = (&o.dagger, &card) {
        let known = suite::known_by(&card.instructions);
        let unknown: Vec<&str> =
            defs.iter().filter(|t| !known.iter().any(|k| k.id == t.id)).map(|t| t.id).collect();
        ensure!(
            unknown.is_empty(),
            "the model in {} was not trained on the tasks {}: pass --task for each task it knows",
            d.model.display(),
            unknown.join(", ")
        );
    }
    let bar = progress_bar(defs.len() * o.episodes, o.progress, "{pos}/{len} demonstrations  eta {eta}");
    let recorded = run_jobs(&defs, o.threads, |i, def| -> anyhow::Result<(Vec<Episode>, usize)> {
        let mut env = BenchEnv::with_task(SuiteTask::load(def.id)?, setting.clone())?;
        if let (Some(d), Some(card)) = (&o.dagger, &card) {
            return dagger_labels(&mut env, i, d, card.clone(), o, &bar)
                .with_context(|| format!("{} (--dagger)", def.id));
        }
        let mut camera = Camera::open(&env, o.images)?;
        let (mut kept, mut failed) = (Vec::with_capacity(o.episodes), 0);
        let mut seed = o.seed;
        // Up to 4 tries per wanted episode: a failed expert episode is skipped, never recorded.
        while kept.len() < o.episodes && seed < o.seed + 4 * o.episodes as u64 {
            let mut frames = Vec::new();
            let ep = expert_episode_with(&mut env, seed, true, o.perturb, |env| {
                camera.capture_into(env, &mut frames)
            })
            .with_context(|| format!("{} seed {seed}", def.id))?;
            seed += 1;
            if ep.success {
                let episode = Episode::new(i, ep.states, ep.actions);
                kept.push(if o.images { episode.with_images(frames) } else { episode });
                bar.inc(1);
            } else {
                failed += 1;
            }
        }
        Ok((kept, failed))
    })?;
    bar.finish_and_clear();
    if o.dagger.is_none() && recorded.iter().all(|(eps, _)| eps.is_empty()) {
        let tried: usize = recorded.iter().map(|(_, failed)| failed).sum();
        let cause = if o.perturb.sigma > 0.0 {
            format!(
                " under --perturb {}: lower it (docs/TEMPOBENCH.md records DART demonstrations at 0.3)",
                o.perturb.sigma
            )
        } else {
            String::new()
        };
        anyhow::bail!(
            "every one of the {tried} episodes failed{cause}; nothing was written to {}",
            o.out.display()
        );
    }
    let meta = DatasetMeta {
        fps: (1.0 / (suite::scene::CONTROL_DT)).round() as u32,
        robot_type: "tempobench-gantry".into(),
        state_names: STATE_NAMES.iter().map(|s| s.to_string()).collect(),
        action_names: ACTION_NAMES.iter().map(|s| s.to_string()).collect(),
        tasks: defs.iter().map(|d| d.instruction.to_string()).collect(),
    };
    let mut writer = DatasetWriter::create(&o.out, meta, o.overwrite)?;
    let mut per_task = Vec::new();
    let mut frames = 0;
    for (def, (eps, failed)) in defs.iter().zip(&recorded) {
        for ep in eps {
            frames += ep.actions.len() / ACTION_NAMES.len();
            writer.add_episode(ep)?;
        }
        per_task.push((def.id.to_string(), eps.len(), *failed));
    }
    writer.finish()?;
    Ok(DemoSummary { per_task, frames })
}

/// `o.episodes` model rollouts of one task from `o.seed` on, every label an episode; the second
/// value counts the rollouts the model failed.
fn dagger_labels(
    env: &mut BenchEnv,
    task_index: usize,
    d: &DaggerOptions,
    card: tempo_backends::ModelCard,
    o: &DemoOptions,
    bar: &ProgressBar,
) -> anyhow::Result<(Vec<Episode>, usize)> {
    let (mut model, horizon) = d.open(card)?;
    let (mut kept, mut failed) = (Vec::new(), 0);
    for seed in o.seed..o.seed + o.episodes as u64 {
        let r = dagger::rollout(env, &mut model, horizon, seed, d).with_context(|| format!("seed {seed}"))?;
        failed += usize::from(!r.success);
        kept.extend(r.labels.into_iter().map(|l| Episode::new(task_index, l.states, l.actions)));
        bar.inc(1);
    }
    Ok((kept, failed))
}

/// The optional camera of a recording worker.
struct Camera {
    #[cfg(feature = "renderer")]
    inner: Option<tempo_adapters::suite::camera::Camera>,
}

impl Camera {
    #[cfg(feature = "renderer")]
    fn open(env: &BenchEnv, images: bool) -> tempo_core::Result<Self> {
        let inner = if images { Some(tempo_adapters::suite::camera::Camera::new(env)?) } else { None };
        Ok(Camera { inner })
    }

    #[cfg(not(feature = "renderer"))]
    fn open(_env: &BenchEnv, images: bool) -> tempo_core::Result<Self> {
        if images {
            return Err(tempo_core::Error::FeatureDisabled { backend: "renderer", feature: "renderer" });
        }
        Ok(Camera {})
    }

    #[cfg(feature = "renderer")]
    fn capture_into(&mut self, env: &mut BenchEnv, frames: &mut Vec<Image>) -> tempo_core::Result<()> {
        if let Some(c) = &mut self.inner {
            frames.push(c.capture(env)?);
        }
        Ok(())
    }

    #[cfg(not(feature = "renderer"))]
    fn capture_into(&mut self, _env: &mut BenchEnv, _frames: &mut Vec<Image>) -> tempo_core::Result<()> {
        Ok(())
    }
}
