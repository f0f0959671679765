//! # tempo-core
//!
//! The native-free heart of tempowam: data types, the traits a World Action Model (WAM), a progress
//! monitor, a rate rule, a calibrator, an execution scheme and an environment implement, the
//! executor that runs episodes, the TempoWAM algorithm (paper: "Rethink Before You Execute:
//! Adaptive Execution for World Action Models"), fixed-k execution, metrics, traces and config.
//! It depends on std, serde, thiserror, async-trait and rand only: third parties implement its
//! traits without libtorch, ONNX Runtime or MuJoCo.
//!
//! ## Quick start
//! ```
//! use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
//! use tempo_core::{Config, Executor, KappaTable, SharedDeltaBook};
//!
//! let mut env = ToyEnv::new(ToyTask::Traverse, "clean");
//! let monitor = env.oracle();
//! let scheme = Config::default().tempo.build(monitor, KappaTable::default(), SharedDeltaBook::in_memory())?;
//! let mut exec = Executor::builder(MockWam::for_env(&env)).scheme(scheme).build()?;
//! let report = exec.run_episode(&mut env, 7)?;
//! assert!(report.calls >= 1 && report.steps > 0);
//! # Ok::<(), tempo_core::Error>(())
//! ```
//!
//! ## Features
//! | feature | what it adds |
//! |---|---|
//! | `testing` | a scripted toy environment, a mock WAM and an oracle monitor ([`testing`]) |

#![cfg_attr(not(test), deny(clippy::unwrap_used))]

mod async_model;
mod atomic;
pub mod calibrate;
mod chunk;
mod clock;
mod config;
mod environment;
mod error;
mod executor;
pub mod interval;
pub mod machine;
mod metrics;
mod model;
mod monitor;
pub mod normal;
mod observation;
pub mod overlap;
pub mod quantile;
mod rate;
mod report;
pub mod scheme;
mod spec;
#[cfg(feature = "testing")]
pub mod testing;

pub use async_model::{AsyncWorldActionModel, BlockingModel, ThreadedModel, block_on};
pub use atomic::{write_atomic, write_atomic_with};
pub use calibrate::{
    Calibrator, CalibratorRole, DeltaBook, DeltaCalibrator, DeltaEntry, DeltaParams, EmaKappa, KappaTable,
    OfflineKappa, SharedDeltaBook, fit_kappa_episode, kappa_task, median,
};
pub use chunk::{ActionChunk, AttentionMap, CallTiming, ChunkOutput};
pub use clock::{Clock, ManualClock, SystemClock};
pub use config::{Config, ExecutorConfig, FixedConfig, TempoConfig};
pub use environment::{Environment, Stage, StepOutcome};
pub use error::{BoxError, Error, Result, ResultExt, check_finite};
pub use executor::{Executor, ExecutorBuilder, call_seed};
pub use metrics::{Row, Summary, pearson};
pub use model::{BoxModel, InferRequest, WorldActionModel};
pub use monitor::{ConstantMonitor, FnMonitor, MonitorQuery, ProgressMonitor, fn_monitor};
pub use observation::{Image, Observation};
pub use overlap::{
    LeRobotAsync, LeRobotParams, OverlapExecutor, OverlapParams, OverlapReport, PipelinedModel,
    SimulatedLatency,
};
pub use rate::{AepRate, RateContext, RateRule, RateSpan, Rates};
pub use report::{
    ChunkEnd, ChunkRecord, DecisionRecord, EpisodeReport, StopReason, TraceWriter, write_trace,
};
pub use scheme::{
    AacParams, AacScheme, AacVariant, AutoHorizonParams, AutoHorizonScheme, AutoHorizonVariant, BoxScheme,
    ChunkContext, ChunkPlan, Decision, DecisionContext, DecisionOutcome, ExecutionScheme, FixedScheme,
    OnMonitorError, SchemeNeeds, Signals, TempoScheme,
};
pub use spec::{EnvSpec, ModelSpec, TaskInfo};

/// Every component trait stays usable as `dyn`.
#[allow(dead_code, clippy::too_many_arguments)]
fn _object_safe(
    _: &dyn WorldActionModel,
    _: &dyn AsyncWorldActionModel,
    _: &dyn ProgressMonitor,
    _: &dyn RateRule,
    _: &dyn Calibrator,
    _: &dyn ExecutionScheme,
    _: &dyn Environment,
    _: &dyn Clock,
) {
}
