//! `tempo bench remote`.

use std::path::PathBuf;

use anyhow::Context;

use super::super::args::{Json, RuntimeName};

/// Round trip of one call over loopback (`tempo serve` in process) against the in-process call,
/// and the share encoding and decoding take.
#[derive(clap::Args)]
pub struct RemoteBench {
    /// The model folder.
    #[arg(long, default_value = "zoo/fastwam-s2")]
    model: PathBuf,
    /// The runtime, on both sides (one intra-op thread each).
    #[arg(long, value_enum, default_value_t = RuntimeName::Ort)]
    runtime: RuntimeName,
    /// Timed calls of each kind.
    #[arg(long, default_value_t = 300)]
    calls: usize,
    /// Rounds the calls are spread over (interleaved).
    #[arg(long, default_value_t = 10)]
    rounds: usize,
    #[command(flatten)]
    json: Json,
}

impl RemoteBench {
    /// Runs it and prints the table.
    pub fn run(self) -> anyhow::Result<()> {
        let b = tempowam::bench_remote::run(
            &self.model,
            self.runtime.into(),
            self.calls,
            self.rounds,
            self.json.json.as_deref(),
        )
        .context("tempo bench remote failed")?;
        println!(
            "tempo bench remote: {} on {}, {} calls of each kind in {} rounds\n",
            b.name, b.runtime, b.calls, b.rounds
        );
        println!("{}", b.to_markdown());
        Ok(())
    }
}
