//! `tempo report`: summary, tables and plots of run folders regenerated from their results alone.

use std::path::PathBuf;

use anyhow::Context;

/// Regenerates summary.md, summary.json and the plots of run folders.
#[derive(clap::Args)]
pub struct Report {
    /// Run folders written by `tempo eval` (one or more).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Also write this markdown file (e.g. docs/RESULTS.md) with the runs' commands, wall time
    /// and figures (copied beside it into results/); several folders give one section each,
    /// headed by its seed range.
    #[arg(long)]
    publish: Option<PathBuf>,
    /// With `--publish`: copy and show only the figures whose names start with one of these
    /// (comma-separated, e.g. `frontier,regime`); default every figure.
    #[arg(long, value_delimiter = ',', requires = "publish")]
    figures: Vec<String>,
    /// Merge the folders, every shard of one `tempo eval --shard I/N` split, into this new run
    /// folder and report it as one run (with `--publish`, the page shows the merged run).
    #[arg(long)]
    merge: Option<PathBuf>,
}

impl Report {
    /// Writes the reports and prints them.
    pub fn run(mut self) -> anyhow::Result<()> {
        if let Some(out) = &self.merge {
            let n = tempowam::eval::merge(&self.dirs, out).context("tempo report --merge failed")?;
            println!(
                "tempo report: merged {} shards ({n} episodes) into {}\n",
                self.dirs.len(),
                out.display()
            );
            self.dirs = vec![out.clone()];
        }
        if let Some(target) = &self.publish {
            let md = tempowam::eval::publish_figures(&self.dirs, target, &self.figures)
                .context("tempo report failed")?;
            super::print_report(&md);
            return Ok(());
        }
        for dir in &self.dirs {
            let md = tempowam::eval::write_report(dir)
                .with_context(|| format!("tempo report failed on {}", dir.display()))?;
            super::print_report(&md);
        }
        Ok(())
    }
}
