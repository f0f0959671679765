//! Overlapped inference: the robot keeps executing while the next WAM call is out.
//!
//! The synchronous [`crate::Executor`] stops the robot for every call. Here a control loop runs in
//! ticks of one control period (25 ms by default): in each tick the robot executes one action, or,
//! with none left, holds (no environment step), and that tick counts as *starved*. The model is a
//! [`PipelinedModel`]: a request is submitted on the observation of that moment, seeded with
//! [`crate::call_seed`], and polled for; one request is in flight at most (the openpi protocol is
//! lock-step). [`SimulatedLatency`] makes any [`crate::WorldActionModel`] such a model in virtual
//! time, deterministically.
//!
//! Two loops share it:
//! - [`OverlapExecutor`] runs any [`crate::ExecutionScheme`] as the executor does (TempoWAM's
//!   prefix `n_p`, then slice decisions), but starts the next call early, when the chunk would run
//!   out before an answer or the monitor's calibrated ratio trends toward the replan threshold,
//!   aligns the new chunk by the step index the robot actually reached, and blends it in over a few
//!   actions. With [`OverlapParams::inpaint`] each call also carries the actions the robot will
//!   surely execute while it is out ([`crate::InferRequest::prefix`]), for a model whose spec
//!   declares [`crate::ModelSpec::inpainting`] to start its chunk with and continue.
//!   [`OverlapParams::synchronous`] is the reference: the robot holds during each call.
//! - [`LeRobotAsync`] is LeRobot's asynchronous client: a request when the action queue falls to
//!   `g = 0.5` of the chunk, and the overlap merged 0.3 old / 0.7 new.
//!
//! Every episode gives an [`OverlapReport`]: the executor's [`crate::EpisodeReport`] plus ticks,
//! starved ticks, predicted actions and the executed actions, whose [`jerk`] is split between chunk
//! switches and the inside of chunks. Wall time is virtual: ticks x period.
//!
//! ```
//! use tempo_core::overlap::{OverlapExecutor, OverlapParams, SimulatedLatency};
//! use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
//! use tempo_core::{Config, KappaTable, SharedDeltaBook};
//!
//! let mut env = ToyEnv::new(ToyTask::Traverse, "clean");
//! let scheme = Config::default().tempo.build(env.oracle(), KappaTable::default(), SharedDeltaBook::in_memory())?;
//! let model = SimulatedLatency::new(MockWam::for_env(&env), 50.0, 25.0)?;
//! let mut exec = OverlapExecutor::new(model, scheme, OverlapParams::overlapped())?;
//! let r = exec.run_episode(&mut env, 7)?;
//! assert_eq!(r.wall_ms(), ((r.executed_actions() + r.starved_ticks) as f64) * 25.0);
//! # Ok::<(), tempo_core::Error>(())
//! ```

mod align;
mod lerobot;
mod metrics;
mod overlapped;
mod params;
mod pipeline;
#[cfg(test)]
mod tests;
mod timeline;

pub use align::{BlendShape, align_index, blend_weight, ratio_slope, start_step, trends_below};
pub use lerobot::{LeRobotAsync, LeRobotParams, lerobot_merge, lerobot_ready};
pub use metrics::{JerkSums, OverlapReport, jerk};
pub use overlapped::OverlapExecutor;
pub use params::OverlapParams;
pub use pipeline::{PipelinedModel, SimulatedLatency, latency_ticks};

/// The pipelined interface stays usable as `dyn`.
#[allow(dead_code)]
fn _object_safe(_: &dyn PipelinedModel) {}
