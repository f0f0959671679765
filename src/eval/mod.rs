//! `tempo eval` and `tempo report`: schemes compared on a benchmark, with tables and plots.
//!
//! A run folder holds `config.toml` (the resolved config), `results.jsonl` (one line per episode,
//! appended as episodes finish, so an interrupted run resumes where it stopped), `delta/` (the
//! cross-episode `delta'` of every TempoWAM scheme and setting, rewritten atomically after each
//! episode), and what `tempo report` makes from them: `summary.md`, `summary.json` and plots.
//! An interrupt between an episode's `delta'` save and its results line folds that episode into
//! `delta'` twice on resume.

mod backbone;
mod config;
mod folder;
mod groups;
mod plan;
mod progress;
mod publish;
mod report;
mod run;

pub use backbone::{BACKBONES, BackboneKind, Build, Instance, PlannedBackbone, instance, open_monitor};
pub use config::{EvalConfig, EvalRuntime, MonitorSpec, SchemeSpec, SettingName, default_model_lists};
pub use groups::GroupRow;
pub use plan::{EvalPlan, JobKey, check_seeds};
pub use publish::publish;
pub use report::{BackboneResults, write_report};
pub use run::{EpisodeLine, RunStats, read_results, results_path, run};
