//! What an episode leaves behind: its outcome, every chunk and every decision, and a JSONL trace.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::chunk::CallTiming;
use crate::environment::Stage;
use crate::error::{Error, Result};
use crate::scheme::{Decision, Signals};

/// Why an episode stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum StopReason {
    /// The environment reported success.
    Success,
    /// The environment ended the episode without success.
    Failure,
    /// The step limit was reached.
    StepLimit,
    /// A model call failed or returned an invalid output, and the executor was told to stop on that
    /// ([`ExecutorBuilder::stop_on_model_error`](crate::ExecutorBuilder::stop_on_model_error)); nothing
    /// of that call's chunk ran and [`EpisodeReport::error`] says why.
    ModelError,
}

/// How a chunk's execution ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum ChunkEnd {
    /// The scheme's plan ran out (fixed prefix done, or the whole chunk ran).
    Exhausted,
    /// The scheme discarded the remainder.
    Replan,
    /// The episode ended inside the chunk.
    EpisodeEnd,
}

/// One WAM call and what became of its chunk.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChunkRecord {
    /// Call index in the episode.
    pub call: usize,
    /// Steps executed before the call.
    pub u: usize,
    /// Actions in the chunk.
    pub horizon: usize,
    /// Unconditional prefix the scheme planned (after clamping to the chunk).
    pub prefix: usize,
    /// Actions of this chunk actually executed.
    pub executed: usize,
    /// How it ended.
    pub end: ChunkEnd,
    /// How long the call took, where the model measured it (remote models); left out of traces.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing: Option<CallTiming>,
}

/// One slice decision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRecord {
    /// Call index of the chunk the slice belongs to.
    pub call: usize,
    /// Decision index in the episode.
    pub t: usize,
    /// Steps executed when deciding (`u_t`).
    pub u: usize,
    /// Candidate slice length.
    pub n_t: usize,
    /// The decision.
    pub decision: Decision,
    /// The environment's stage at the decision.
    pub stage: Stage,
    /// The monitor had failed in this chunk: the decision is fixed execution's.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fallback: bool,
    /// `v_t`, rates, kappa, delta' and the calibrated ratio.
    #[serde(flatten)]
    pub signals: Signals,
}

/// Everything about one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// Scheme name.
    pub scheme: String,
    /// Model name.
    pub model: String,
    /// Task id.
    pub task: String,
    /// Setting.
    pub setting: String,
    /// Episode seed.
    pub seed: u64,
    /// Whether the task was solved.
    pub success: bool,
    /// Why it stopped.
    pub stop: StopReason,
    /// Actions executed.
    pub steps: usize,
    /// WAM calls.
    pub calls: usize,
    /// Sum of rewards.
    pub total_reward: f32,
    /// Seconds spent inside the model, by the executor's clock.
    pub model_seconds: f64,
    /// Seconds spent in scheme decisions (monitor included), by the executor's clock.
    pub decide_seconds: f64,
    /// Chunks whose monitor failed and that fell back to fixed execution.
    #[serde(default)]
    pub monitor_failures: usize,
    /// Every chunk, in order.
    pub chunks: Vec<ChunkRecord>,
    /// Every slice decision, in order.
    pub decisions: Vec<DecisionRecord>,
    /// Why the episode stopped on a model error ([`StopReason::ModelError`]): the error with its causes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl Default for EpisodeReport {
    fn default() -> Self {
        EpisodeReport {
            scheme: String::new(),
            model: String::new(),
            task: String::new(),
            setting: String::new(),
            seed: 0,
            success: false,
            stop: StopReason::StepLimit,
            steps: 0,
            calls: 0,
            total_reward: 0.0,
            model_seconds: 0.0,
            decide_seconds: 0.0,
            monitor_failures: 0,
            chunks: Vec::new(),
            decisions: Vec::new(),
            error: None,
        }
    }
}

impl EpisodeReport {
    /// Number of `Replan` decisions (early discards).
    pub fn replans(&self) -> usize {
        self.decisions.iter().filter(|d| d.decision == Decision::Replan).count()
    }
}

#[derive(Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
enum TraceLine<'a> {
    Chunk {
        #[serde(flatten)]
        chunk: &'a ChunkRecord,
    },
    Decision {
        #[serde(flatten)]
        decision: &'a DecisionRecord,
    },
    Episode {
        scheme: &'a str,
        model: &'a str,
        task: &'a str,
        setting: &'a str,
        seed: u64,
        success: bool,
        stop: StopReason,
        steps: usize,
        calls: usize,
        total_reward: f32,
        #[serde(skip_serializing_if = "is_zero")]
        monitor_failures: usize,
        #[serde(skip_serializing_if = "Option::is_none")]
        error: Option<&'a str>,
    },
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// Writes episode reports as JSON lines: for each chunk a `chunk` line followed by its `decision`
/// lines, then one `episode` line. Timings are left out, so the same seed gives the same bytes.
pub fn write_trace(report: &EpisodeReport, out: &mut impl Write) -> std::io::Result<()> {
    let mut line = |l: &TraceLine<'_>| -> std::io::Result<()> {
        serde_json::to_writer(&mut *out, l)?;
        out.write_all(b"\n")
    };
    let mut decisions = report.decisions.iter().peekable();
    for chunk in &report.chunks {
        line(&TraceLine::Chunk { chunk: &ChunkRecord { timing: None, ..*chunk } })?;
        while let Some(d) = decisions.next_if(|d| d.call == chunk.call) {
            line(&TraceLine::Decision { decision: d })?;
        }
    }
    line(&TraceLine::Episode {
        scheme: &report.scheme,
        model: &report.model,
        task: &report.task,
        setting: &report.setting,
        seed: report.seed,
        success: report.success,
        stop: report.stop,
        steps: report.steps,
        calls: report.calls,
        total_reward: report.total_reward,
        monitor_failures: report.monitor_failures,
        error: report.error.as_deref(),
    })
}

/// A JSONL trace file that episodes are appended to.
pub struct TraceWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl TraceWriter {
    /// Creates (truncates) `path`.
    pub fn create(path: impl Into<PathBuf>) -> Result<Self> {
        let path = path.into();
        let file = File::create(&path).map_err(|e| Error::io("cannot create trace", &path, e))?;
        Ok(TraceWriter { out: BufWriter::new(file), path })
    }

    /// Appends one episode and flushes it.
    pub fn write(&mut self, report: &EpisodeReport) -> Result<()> {
        write_trace(report, &mut self.out)
            .and_then(|_| self.out.flush())
            .map_err(|e| Error::io("cannot write trace", &self.path, e))
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
