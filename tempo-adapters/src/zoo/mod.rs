//! Model families: the FastWAM-style and Motus-style adapters that turn an exported graph
//! (`tempo_backends::Graph`, on any runtime) into a [`tempo_core::WorldActionModel`].
//!
//! An adapter owns its family's conventions: normalisation from the model card (pooled from the
//! training datasets' `meta/stats.json`), chunk size and default execution horizon, noise drawn
//! from the call seed, which outputs exist, and, for a FastWAM-style model whose card sets
//! `arch.image`, the observation's camera frame as a channel-major `image` input (TempoBench
//! renders it with `suite::camera::RenderedEnv`). The tensor contract is in `docs/ZOO.md`.
//!
//! ```no_run
//! use tempo_adapters::zoo;
//! use tempo_backends::{Runtime, RuntimeOptions};
//! let model = zoo::load("zoo/fastwam-s", "ort".parse::<Runtime>()?, RuntimeOptions::default())?;
//! assert_eq!(model.spec().horizon, 32);
//! # Ok::<(), tempo_core::Error>(())
//! ```

mod encoder;
mod fastwam;
mod io;
mod motus;
mod noise;

use std::path::Path;

pub use encoder::FeatureEncoder;
pub use fastwam::FastWam;
pub use motus::Motus;
pub use noise::standard_normal;
use tempo_backends::{Family, ModelCard, Runtime, RuntimeOptions};
use tempo_core::{BoxModel, Result};

/// Loads the model whose card is at `dir` (or is `dir`) on `runtime`, wrapped by its family adapter.
pub fn load(dir: impl AsRef<Path>, runtime: Runtime, opts: RuntimeOptions) -> Result<BoxModel> {
    open(ModelCard::load(dir)?, runtime, opts)
}

/// The model of an already loaded `card` on `runtime`, wrapped by its family adapter.
pub fn open(card: ModelCard, runtime: Runtime, opts: RuntimeOptions) -> Result<BoxModel> {
    Ok(match card.family {
        Family::Fastwam => Box::new(FastWam::new(card, runtime, opts)?),
        Family::Motus => Box::new(Motus::new(card, runtime, opts)?),
    })
}
