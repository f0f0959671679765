//! `tempo monitor train`.

use std::path::PathBuf;

use anyhow::Context;
use clap::ValueEnum;
use tempo_backends::BurnDevice;
use tempo_backends::rpm::{Core, TrainOptions};
use tempowam::monitor::TrainArgs;
use tempowam::output::Table;

use crate::cmd::args::{Cache, Datasets, RuntimeName, SizeName, SourceName};

/// The monitor's recurrent core.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum CoreName {
    // A GRU (the paper's).
    Gru,
    // An LSTM (the paper's ablation).
    Lstm,
}

impl From<CoreName> for Core {
    fn from(c: CoreName) -> Core {
        match c {
            CoreName::Gru => Core::Gru,
            CoreName::Lstm => Core::Lstm,
        }
    }
}

/// Where training runs: a burn device.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceName {
    // burn's flex CPU backend.
    #[value(alias = "burn-flex")]
    Burn,
    // burn's ndarray CPU backend.
    BurnNdarray,
    // burn on wgpu (a GPU, or lavapipe on a CPU).
    BurnWgpu,
}

impl From<DeviceName> for BurnDevice {
    fn from(d: DeviceName) -> BurnDevice {
        match d {
            DeviceName::Burn => BurnDevice::Flex,
            DeviceName::BurnNdarray => BurnDevice::Ndarray,
            DeviceName::BurnWgpu => BurnDevice::Wgpu,
        }
    }
}

/// Trains the RPM on demonstration decision sequences.
#[derive(clap::Args)]
pub struct Train {
    #[command(flatten)]
    datasets: Datasets,
    /// The model whose encoder gives the features.
    #[arg(long, default_value = "zoo/fastwam-s2")]
    wam: PathBuf,
    /// Runtime of the encoder.
    #[arg(long, value_enum, default_value_t = RuntimeName::Burn)]
    encoder_runtime: RuntimeName,
    /// Default feature source of the monitor.
    #[arg(long, value_enum, default_value_t = SourceName::Shared)]
    source: SourceName,
    /// Deployment chunk size (default: the model's).
    #[arg(long)]
    horizon: Option<usize>,
    /// Unconditional prefix n_p.
    #[arg(long, default_value_t = 10)]
    n_p: usize,
    /// Replan probability per decision when laying sequences over demonstrations.
    #[arg(long, default_value_t = 0.2)]
    p_replan: f64,
    /// Sequences per demonstration.
    #[arg(long, default_value_t = 2)]
    variants: usize,
    /// Network size.
    #[arg(long, value_enum, default_value_t = SizeName::Paper)]
    size: SizeName,
    /// Core (lstm: the paper's ablation).
    #[arg(long, value_enum, default_value_t = CoreName::Gru)]
    core: CoreName,
    /// Epochs.
    #[arg(long, default_value_t = TrainOptions::default().epochs)]
    epochs: usize,
    /// Learning rate (Adam).
    #[arg(long, default_value_t = TrainOptions::default().lr)]
    lr: f64,
    /// Episodes per batch.
    #[arg(long, default_value_t = TrainOptions::default().batch_size)]
    batch_size: usize,
    /// Teacher-forcing probability on v_{t-1} (0, 0.5, 1).
    #[arg(long, default_value_t = TrainOptions::default().teacher_forcing)]
    teacher_forcing: f64,
    /// Without the hidden-consistency regulariser.
    #[arg(long)]
    no_hcr: bool,
    /// Without the smoothness term.
    #[arg(long)]
    no_smooth: bool,
    /// Seed.
    #[arg(long, default_value_t = TrainOptions::default().seed)]
    seed: u64,
    /// Device.
    #[arg(long, value_enum, default_value_t = DeviceName::Burn)]
    device: DeviceName,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Replace a trained monitor already in --out (a folder with only the checkpoints of an
    /// interrupted training resumes without it).
    #[arg(long)]
    overwrite: bool,
    /// Monitor name (default: the folder's name).
    #[arg(long)]
    name: Option<String>,
    #[command(flatten)]
    cache: Cache,
}

impl Train {
    /// Trains, writes the monitor folder and prints the epochs.
    pub fn run(self) -> anyhow::Result<()> {
        let defaults = TrainOptions::default();
        let options = TrainOptions {
            epochs: self.epochs,
            lr: self.lr,
            batch_size: self.batch_size,
            teacher_forcing: self.teacher_forcing,
            smooth: if self.no_smooth { 0.0 } else { defaults.smooth },
            hcr: if self.no_hcr { 0.0 } else { defaults.hcr },
            seed: self.seed,
            device: self.device.into(),
            ..defaults
        };
        let name = self.name.unwrap_or_else(|| {
            self.out.file_name().map_or("rpm".into(), |n| n.to_string_lossy().into_owned())
        });
        let args = TrainArgs {
            datasets: self.datasets.datasets,
            wam: self.wam,
            encoder_runtime: tempo_backends::Runtime::from(self.encoder_runtime).name().into(),
            source: self.source.into(),
            horizon: self.horizon,
            n_p: self.n_p,
            p_replan: self.p_replan,
            variants: self.variants,
            size: self.size.name().into(),
            core: self.core.into(),
            options,
            out: self.out,
            name,
            cache: self.cache.cache,
            palindrome: false,
            overwrite: self.overwrite,
            progress: crate::cmd::tty(),
        };
        let s = tempowam::monitor::train::run(&args).context("tempo monitor train failed")?;
        println!(
            "tempo monitor train: {} ({} parameters), {} training / {} held-out sequences, {} epochs in {:.1} s\n",
            s.card.name,
            s.card.parameters,
            s.sequences.0,
            s.sequences.1,
            s.epochs.len(),
            s.seconds
        );
        let mut t = Table::left_right::<&str, _>(
            &[],
            &["epoch", "train loss", "held-out loss", "held-out corr", "s"],
        );
        for e in &s.epochs {
            t.row([
                e.epoch.to_string(),
                format!("{:.4}", e.train_loss),
                format!("{:.4}", e.heldout_loss),
                format!("{:.3}", e.heldout_corr),
                format!("{:.1}", e.seconds),
            ]);
        }
        println!("{}\nwritten to {}", t.finish(), s.card.dir().display());
        Ok(())
    }
}
