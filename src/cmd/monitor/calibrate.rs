//! `tempo monitor calibrate`.

use std::path::PathBuf;

use anyhow::Context;
use tempowam::monitor::CalibrateArgs;
use tempowam::output::{Align, Table};

use crate::cmd::args::{Cache, Datasets, RuntimeName, SourceName, Tasks};

/// Fits kappa_task per task on demonstrations and writes the calibration file.
#[derive(clap::Args)]
pub struct Calibrate {
    /// Monitor folder.
    #[arg(long)]
    monitor: PathBuf,
    #[command(flatten)]
    datasets: Datasets,
    /// Only these tasks (repeat); default every task of the datasets.
    #[command(flatten)]
    tasks: Tasks,
    /// Deployment chunk size (default: that of the monitor's feature model).
    #[arg(long)]
    horizon: Option<usize>,
    /// Feature source (default: the monitor card's).
    #[arg(long, value_enum)]
    source: Option<SourceName>,
    /// Runtime of the encoder.
    #[arg(long, value_enum, default_value_t = RuntimeName::Burn)]
    encoder_runtime: RuntimeName,
    /// Output file (default: <monitor>/calibration.json).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    cache: Cache,
}

impl Calibrate {
    /// Calibrates and prints the table per task.
    pub fn run(self) -> anyhow::Result<()> {
        let args = CalibrateArgs {
            monitor: self.monitor,
            datasets: self.datasets.datasets,
            tasks: self.tasks.tasks,
            horizon: self.horizon,
            source: self.source.map(Into::into),
            encoder_runtime: tempo_backends::Runtime::from(self.encoder_runtime).name().into(),
            out: self.out,
            cache: self.cache.cache,
            progress: crate::cmd::tty(),
        };
        let (cal, path) =
            tempowam::monitor::calibrate::run(&args).context("tempo monitor calibrate failed")?;
        println!(
            "tempo monitor calibrate: monitor {}, chunk size {}, n_p {}, {:?} features\n",
            cal.monitor, cal.horizon, cal.n_p, cal.source
        );
        let mut t = Table::new(&[
            ("task", Align::Left),
            ("T_bar", Align::Right),
            ("demonstrations", Align::Right),
            ("kappa_task", Align::Right),
            ("kappa_ep range", Align::Left),
        ]);
        for (task, c) in &cal.tasks {
            t.row([
                task.clone(),
                format!("{:.1}", c.t_bar),
                c.episodes.to_string(),
                format!("{:.3}", c.kappa),
                format!("{:.3} .. {:.3}", c.kappa_ep_range.0, c.kappa_ep_range.1),
            ]);
        }
        println!("{}\nwritten to {}", t.finish(), path.display());
        Ok(())
    }
}
