//! The recurrent progress monitor (RPM) in burn: the network of `docs/MONITOR.md`, its training,
//! its one-decision step graph and its weight files.
//!
//! - [`RpmConfig`]: the sizes, serialised as the monitor card's `config` object;
//! - [`Rpm`]: the burn module, with [`Rpm::forward_step`] (one decision, carried state) and
//!   [`Rpm::forward_sequence`] (a batch of episodes, teacher-forced, for training);
//! - [`train()`], [`predict()`]: in-memory training on [`EpisodeSeq`]s and autoregressive
//!   estimates; [`TrainedRpm`] saves and loads `rpm.safetensors` and `rpm.bpk`;
//! - [`BurnRpmStep`]: the step graph as a [`crate::Graph`] on flex, ndarray or (feature
//!   `burn-wgpu`) wgpu.
//!
//! Quick start:
//! ```no_run
//! use tempo_backends::rpm::{RpmConfig, TrainOptions, train, predict};
//! # fn demo(episodes: Vec<tempo_backends::rpm::EpisodeSeq>) -> tempo_core::Result<()> {
//! let cfg = RpmConfig::paper(128, 8, 5);
//! let (heldout, train_set) = episodes.split_at(episodes.len() / 10);
//! let (model, reports) = train(&cfg, train_set, heldout, &TrainOptions::default(), &mut |_| {})?;
//! println!("{} parameters, held-out corr {:.3}", model.num_params(), reports.last().unwrap().heldout_corr);
//! model.save("monitors/rpm-fastwam-s".as_ref())?;
//! let v = predict(&model, &heldout[0])?;
//! # let _ = v; Ok(()) }
//! ```

pub mod calibration;
pub mod card;
#[cfg(feature = "burn")]
mod cell;
#[cfg(feature = "burn")]
mod checkpoint;
mod config;
#[cfg(feature = "burn")]
mod data;
#[cfg(feature = "fused")]
mod fused;
#[cfg(any(feature = "burn", feature = "fused"))]
mod inputs;
#[cfg(feature = "burn")]
mod loss;
#[cfg(feature = "burn")]
mod model;
#[cfg(feature = "burn")]
mod options;
mod precision;
#[cfg(any(feature = "burn", feature = "fused"))]
mod state_dict;
#[cfg(feature = "burn")]
mod step;
#[cfg(feature = "burn")]
mod torch;
#[cfg(feature = "burn")]
mod train;
#[cfg(feature = "burn")]
mod trained;
#[cfg(feature = "burn")]
mod weights;

#[cfg(feature = "burn")]
pub use cell::{CellState, Mlp, RnnCell};
pub use config::{Core, RpmConfig};
#[cfg(feature = "burn")]
pub use data::{Decision, EpisodeSeq, SeqBatch};
#[cfg(feature = "fused")]
pub use fused::{FusedRpmStep, Isa};
#[cfg(feature = "burn")]
pub use model::{Prev, Rpm, SeqControl, SeqOutput};
#[cfg(feature = "burn")]
pub use options::{EpochReport, Progress, TrainOptions};
pub use precision::Precision;
#[cfg(any(feature = "burn", feature = "fused"))]
pub use state_dict::{StateDict, check_state_dict, load_state_dict, read_safetensors, torch_shapes};
#[cfg(feature = "burn")]
pub use step::BurnRpmStep;
#[cfg(feature = "burn")]
pub use train::train;
#[cfg(feature = "burn")]
pub use trained::{TrainedRpm, predict, predict_batch};
#[cfg(feature = "burn")]
pub use weights::{load_burn, load_safetensors, save_burn, save_safetensors, write_safetensors};

/// The weights in PyTorch names and layout, in a monitor folder.
pub const SAFETENSORS_FILE: &str = "rpm.safetensors";
/// The burn record, in a monitor folder.
pub const BURN_FILE: &str = "rpm.bpk";

#[cfg(feature = "burn")]
pub(crate) use crate::burn::burn_device;
