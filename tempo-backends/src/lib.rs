//! Model runtimes for tempowam, each behind its cargo feature.
//!
//! An exported network is a [`Graph`]: `f32` tensors in, `f32` tensors out, in the order its
//! [`ModelCard`] lists. [`open_graph`] loads one on the [`Runtime`] a config names:
//! - `tch`: TorchScript through libtorch (feature `tch`);
//! - `ort`: ONNX through ONNX Runtime, loaded at run time (feature `ort`);
//! - `burn`: the architecture rebuilt in burn from safetensors weights, on burn's `flex` CPU backend
//!   by default, `ndarray` selectable, `wgpu` with feature `burn-wgpu` (feature `burn`).
//!
//! The recurrent progress monitor ([`rpm`]) is trained and run in burn (its step graph also runs on
//! tch and ort, exported from the same weights, and on `fused`, tempowam's own CPU kernels for the
//! step alone, feature `fused`, at fp32, bf16 or int8); [`MonitorCard`] describes a trained monitor
//! and [`Calibration`] its per-task calibration file. [`macs_per_call`] counts a zoo model's
//! multiply-adds per call.
//!
//! A runtime that was not compiled in gives [`tempo_core::Error::FeatureDisabled`], which says which
//! feature to rebuild with. The family conventions (normalisation, noise, chunk sizes) live in
//! `tempo-adapters`; the tensor contract of each family is in `docs/ZOO.md`.

pub mod card;
mod files;
pub mod graph;
pub mod macs;
mod open;
pub mod runtime;

#[cfg(feature = "burn")]
pub mod burn;
#[cfg(feature = "ort")]
pub mod ort;
pub mod rpm;
#[cfg(feature = "tch")]
pub mod tch;

pub use card::{CardFiles, Family, ModelCard, Normalization, Stats};
pub use files::{file_sha256, hex_sha256};
pub use graph::{Graph, Part, Tensor};
pub use macs::macs_per_call;
pub use open::open_graph;
pub use rpm::Precision;
pub use rpm::calibration::{CALIBRATION_FORMAT, Calibration, TaskCalibration};
pub use rpm::card::{FeatureInfo, FeatureSource, MonitorCard, MonitorFiles, StepInput, open_monitor_step};
pub use runtime::{BurnDevice, Runtime, RuntimeOptions};
