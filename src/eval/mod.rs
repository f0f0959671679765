//! `tempo eval` and `tempo report`: schemes compared on a benchmark, with tables and plots.
//!
//! A run folder holds `config.toml` (the resolved config) and `inputs.json` (the content hashes
//! of its models, monitors and calibrations; both checked on resume), `results.jsonl` (one line per
//! episode, appended as episodes finish, so an interrupted run resumes where it stopped), `delta/`
//! (the cross-episode `delta'` of every TempoWAM scheme and setting, rewritten atomically after
//! each episode and rebuilt from `results.jsonl` on resume when it disagrees), `lock` while a
//! `tempo eval` writes it, and what `tempo report` makes from them: `summary.md`, `summary.json`
//! and plots.

mod backbone;
mod config;
mod folder;
mod frontier;
mod grammar;
mod groups;
mod plan;
mod progress;
mod publish;
mod replans;
mod report;
mod run;
mod shard;

pub(crate) use backbone::model_runtime;
pub use backbone::{
    BACKBONES, BackboneKind, Build, Instance, PlannedBackbone, instance, is_planner, open_monitor,
};
#[cfg(all(feature = "remote", feature = "mujoco"))]
pub use backbone::{RemoteInstance, remote_instance};
pub use config::{
    AacOverrides, AutoHorizonOverrides, EvalConfig, EvalRuntime, MonitorSpec, Overrides, SchemeSpec,
    SettingName, TempoOverrides, default_model_lists,
};
pub use folder::results_path;
pub use frontier::{Envelope, FrontierRow, FrontierStat, backbone_label, fixed_k, verdict_lines};
pub use grammar::{CallSyntax, GRAMMAR, parse_call};
pub use groups::GroupRow;
pub use plan::{EvalPlan, JobKey, check_seeds};
pub use publish::{publish, publish_figures};
pub use replans::{CAUSES, ReplanRow, RuleConstants, replan_rows, replans_markdown};
pub use report::{BackboneResults, write_report, write_report_with_results};
pub use run::{EpisodeLine, RunStats, read_results, run};
pub use shard::{Shard, merge, read_shard, shard_path};
