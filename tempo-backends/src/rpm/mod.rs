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

mod config;
#[cfg(feature = "burn")]
mod network;
#[cfg(feature = "burn")]
mod step;
#[cfg(feature = "burn")]
mod train;
#[cfg(feature = "burn")]
mod weights;

pub use config::{Core, RpmConfig};
#[cfg(feature = "burn")]
pub use network::{
    CellState, Mlp, Prev, RnnCell, Rpm, SeqBatch, SeqControl, SeqOutput, StateDict, torch_shapes,
};
#[cfg(feature = "burn")]
pub use step::BurnRpmStep;
#[cfg(feature = "burn")]
pub use train::{
    Decision, EpisodeSeq, EpochReport, Progress, TrainOptions, TrainedRpm, predict, predict_batch, train,
};
#[cfg(feature = "burn")]
pub use weights::{
    check_state_dict, load_burn, load_safetensors, read_safetensors, save_burn, save_safetensors,
    write_safetensors,
};

/// The weights in PyTorch names and layout, in a monitor folder.
pub const SAFETENSORS_FILE: &str = "rpm.safetensors";
/// The burn record, in a monitor folder.
pub const BURN_FILE: &str = "rpm.bpk";

#[cfg(feature = "burn")]
pub(crate) use crate::burn::burn_device;
