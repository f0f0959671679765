//! `tempo monitor train`: the RPM trained in burn on demonstration decision sequences.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail, ensure};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::json;
use tempo_adapters::dataset;
use tempo_adapters::zoo::FeatureEncoder;
use tempo_backends::rpm::{self, Core, EpisodeSeq, EpochReport, RpmConfig, TrainOptions};
use tempo_backends::{
    FeatureInfo, FeatureSource, ModelCard, MonitorCard, MonitorFiles, Runtime, RuntimeOptions,
};

use super::features::{FrameFeatures, load_or_compute};
use super::sequences::{Spacing, episode_sequence};
use crate::bar::progress_bar;

/// What `tempo monitor train` runs.
#[derive(Debug, Clone, Serialize)]
pub struct TrainArgs {
    /// LeRobot datasets (v3.0 or v2.1).
    pub datasets: Vec<PathBuf>,
    /// The model whose encoder gives the features.
    pub wam: PathBuf,
    /// Runtime of that encoder.
    pub encoder_runtime: String,
    /// The card's default feature source.
    pub source: FeatureSource,
    /// Chunk size of the deployment (default: the model's horizon).
    pub horizon: Option<usize>,
    /// Unconditional prefix.
    pub n_p: usize,
    /// Replan probability per decision when laying sequences over demonstrations.
    pub p_replan: f64,
    /// Sequences drawn per demonstration.
    pub variants: usize,
    /// `paper` or `small`.
    pub size: String,
    /// Core: gru or lstm.
    pub core: Core,
    /// Training options (epochs, lr, teacher forcing, smoothness, HCR, seed, device).
    #[serde(skip)]
    pub options: TrainOptions,
    /// Output folder.
    pub out: PathBuf,
    /// Monitor name.
    pub name: String,
    /// Feature cache folder.
    pub cache: PathBuf,
    /// Train on palindromes: each demonstration followed by its time-reversed copy, with the
    /// standard labels over the doubled length (the paper's appendix diagnostic).
    pub palindrome: bool,
    /// Replace a trained monitor already in `out` (without it, such a folder is refused; a folder
    /// holding only checkpoints of an interrupted training resumes).
    #[serde(skip)]
    pub overwrite: bool,
    /// Progress bars.
    #[serde(skip)]
    pub progress: bool,
}

/// Each episode followed by its time-reversed copy: states and features reversed, actions reversed
/// with the motion values negated (the last value, the gripper, kept).
fn palindrome(data: &mut dataset::Dataset, features: &mut FrameFeatures) {
    let (s_dim, a_dim, f_dim) = (data.meta.state_dim(), data.meta.action_dim(), features.dim);
    for (ep, feats) in data.episodes.iter_mut().zip(&mut features.episodes) {
        let rev = |v: &[f32], d: usize| v.chunks_exact(d).rev().flatten().copied().collect::<Vec<f32>>();
        let (s, f) = (rev(&ep.states, s_dim), rev(feats, f_dim));
        let mut a = rev(&ep.actions, a_dim);
        for row in a.chunks_exact_mut(a_dim) {
            row[..a_dim - 1].iter_mut().for_each(|x| *x = -*x);
        }
        ep.states.extend(s);
        ep.actions.extend(a);
        feats.extend(f);
        ep.images = None;
        ep.timestamps = None;
    }
}

/// What training produced.
pub struct TrainSummary {
    /// The monitor card.
    pub card: MonitorCard,
    /// Per epoch.
    pub epochs: Vec<EpochReport>,
    /// Training and held-out sequences.
    pub sequences: (usize, usize),
    /// Wall time of training (features excluded).
    pub seconds: f64,
}

/// Every 20th demonstration is held out.
pub const HELDOUT_EVERY: usize = 20;

/// Builds the sequences, trains and writes the monitor folder.
pub fn run(a: &TrainArgs) -> anyhow::Result<TrainSummary> {
    ensure!(!a.datasets.is_empty(), "give at least one --dataset");
    ensure!(
        a.overwrite || !a.out.join(tempo_backends::rpm::card::MONITOR_FILE).exists(),
        "{} already holds a trained monitor ({}): pick another --out, or pass --overwrite to replace it",
        a.out.display(),
        tempo_backends::rpm::card::MONITOR_FILE
    );
    ensure!(a.variants >= 1, "--variants must be at least 1");
    ensure!((0.0..1.0).contains(&a.p_replan), "--p-replan must be in [0, 1)");
    a.options.validate()?;
    let wam = ModelCard::load(&a.wam).with_context(|| format!("--wam {}", a.wam.display()))?;
    let horizon = a.horizon.unwrap_or(wam.horizon);
    ensure!(
        horizon >= 2,
        "--horizon {horizon}: a chunk needs at least 2 actions (n_p unconditional, then a slice)"
    );
    ensure!(a.n_p >= 1 && a.n_p < horizon, "--n-p {} must be in 1..{horizon} (the chunk size)", a.n_p);
    let runtime: Runtime = a.encoder_runtime.parse()?;
    let mut encoder = FeatureEncoder::open(&a.wam, runtime, RuntimeOptions::default())?;
    let spacing = Spacing { horizon, n_p: a.n_p, p_replan: a.p_replan, source: a.source };

    let mut instructions: Vec<String> = Vec::new();
    let (mut train_set, mut heldout): (Vec<EpisodeSeq>, Vec<EpisodeSeq>) = (Vec::new(), Vec::new());
    let mut rng = ChaCha8Rng::seed_from_u64(a.options.seed);
    let mut counter = 0;
    for dir in &a.datasets {
        let mut data =
            dataset::read(dir).with_context(|| format!("cannot read dataset {}", dir.display()))?;
        if instructions.is_empty() {
            instructions = data.meta.tasks.clone();
        }
        let mut features = load_or_compute(&data, dir, &mut encoder, &a.cache, a.progress)?;
        if a.palindrome {
            palindrome(&mut data, &mut features);
        }
        for (e, ep) in data.episodes.iter().enumerate() {
            let instruction = &data.meta.tasks[ep.task_index];
            let Some(task) = instructions.iter().position(|i| i == instruction) else {
                bail!(
                    "dataset {} has task {instruction:?}, which the first dataset lacks: train on datasets of the same tasks",
                    dir.display()
                );
            };
            let held = counter % HELDOUT_EVERY == HELDOUT_EVERY - 1;
            counter += 1;
            // Held-out episodes are scored the way calibration runs them: every slice accepted.
            let variants = if held { 1 } else { a.variants };
            for _ in 0..variants {
                let s = if held { Spacing { p_replan: 0.0, ..spacing } } else { spacing };
                let (seq, _) = episode_sequence(&data, &features, e, task, &s, &mut rng);
                if seq.decisions.is_empty() {
                    continue;
                }
                if held { heldout.push(seq) } else { train_set.push(seq) }
            }
        }
    }
    ensure!(
        counter >= HELDOUT_EVERY,
        "the datasets hold {counter} demonstrations; every {HELDOUT_EVERY}th is held out to score training, so give at least {HELDOUT_EVERY}"
    );
    ensure!(
        !train_set.is_empty() && !heldout.is_empty(),
        "the datasets give no decisions: are the demonstrations longer than n_p = {}?",
        a.n_p
    );

    let (f, t, act) = (wam.feature_dim, instructions.len(), encoder.card().action_dim);
    let config = match a.size.as_str() {
        "paper" => RpmConfig::paper(f, t, act),
        "small" => RpmConfig::small(f, t, act),
        other => bail!("--size {other:?}: use paper or small"),
    }
    .with_core(a.core);
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut options = a.options.clone();
    options.checkpoint_dir.get_or_insert_with(|| a.out.join("checkpoints"));

    let batches = train_set.len().div_ceil(options.batch_size);
    let bar = progress_bar(options.epochs * batches, a.progress, "epoch {msg}  eta {eta}");
    let start = Instant::now();
    let (model, epochs) = rpm::train(&config, &train_set, &heldout, &options, &mut |p| {
        bar.set_position((p.epoch * p.batches + p.batch) as u64);
        bar.set_message(format!(
            "{}/{}  batch {}/{}  loss {:.4}",
            p.epoch + 1,
            p.epochs,
            p.batch + 1,
            p.batches,
            p.loss
        ));
    })?;
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    model.save(&a.out)?;
    let last = epochs.last().context("training ran no epoch")?;
    let features = FeatureInfo {
        source: a.source,
        model: wam.name.clone(),
        model_card_sha256: wam.hash().to_string(),
        encoder: a.wam.clone(),
    };
    let files = MonitorFiles {
        safetensors: rpm::SAFETENSORS_FILE.into(),
        burn: Some(rpm::BURN_FILE.into()),
        torchscript: None,
        onnx: None,
        onnx_int8: None,
        torchscript_bf16: None,
    };
    let training = json!({
        "datasets": a.datasets,
        "args": a,
        "seed": options.seed,
        "epochs": options.epochs,
        "teacher_forcing": options.teacher_forcing,
        "smooth": options.smooth,
        "hcr": options.hcr,
        "hcr_p": options.hcr_p,
        "lr": options.lr,
        "batch_size": options.batch_size,
        "device": Runtime::Burn(options.device).to_string(),
        "train_sequences": train_set.len(),
        "heldout_sequences": heldout.len(),
        "seconds": seconds,
        "train_loss": last.train_loss,
        "heldout_loss": last.heldout_loss,
        "heldout_corr": last.heldout_corr,
        "history": epochs,
    });
    let mut card = MonitorCard::new(
        a.name.clone(),
        config,
        model.num_params(),
        instructions,
        features,
        a.n_p,
        files,
        training,
        &a.out,
    );
    card.save()?;
    Ok(TrainSummary { card, epochs, sequences: (train_set.len(), heldout.len()), seconds })
}
