//! # tempowam
//!
//! Adaptive execution for World Action Models (WAMs): a progress monitor and an adaptive execution
//! policy decide, slice by slice, whether the rest of a chunk is still worth running. This crate is
//! the `tempo` command line and a facade over the workspace:
//!
//! | crate | what it holds |
//! |---|---|
//! | [`tempo_core`] | types, traits, executor, TempoWAM scheme, calibrators, metrics, config (no native deps) |
//! | [`tempo_backends`] | model runtimes behind features: `burn`, `burn-wgpu`, `tch`, `ort` |
//! | [`tempo_adapters`] | model families, environments (`mujoco`, `renderer`), datasets, `remote` models |

pub use tempo_adapters;
pub use tempo_backends;
pub use tempo_core;

#[cfg(feature = "mujoco")]
pub mod aac_floor;
pub mod bar;
#[cfg(feature = "mujoco")]
pub mod bench_env;
#[cfg(feature = "mujoco")]
pub mod bench_env_profile;
pub mod bench_eval;
pub mod bench_model;
pub mod bench_monitor;
pub mod bench_overlap;
#[cfg(feature = "remote")]
pub mod bench_remote;
#[cfg(feature = "mujoco")]
pub mod dagger;
#[cfg(feature = "demo")]
pub mod demo;
#[cfg(feature = "mujoco")]
pub mod demos;
#[cfg(feature = "mujoco")]
pub mod diagnose;
pub mod eval;
#[cfg(feature = "mujoco")]
pub mod experts;
pub mod floor;
pub use tempo_core::machine;
pub mod monitor;
pub mod output;
pub mod paced;
pub mod peak;
pub mod plot;
mod pool;
#[cfg(feature = "remote")]
pub mod serve;
