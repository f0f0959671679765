//! # tempo-py
//!
//! The Python package `tempowam` (`import tempowam`): the executor with every scheme (fixed-k,
//! TempoWAM, AAC, Auto-Horizon) built from the TOML `Config` or keyword arguments, the trained
//! progress monitor (`RpmMonitor`) with its calibration file, zoo models by folder and remote
//! models by URL, TempoBench tasks as gymnasium environments, episode reports as Python objects,
//! and models and environments written in Python. This crate is the extension module
//! `tempowam._native`; `python/tempowam/` re-exports it and registers the gymnasium environments.
//! docs/PYTHON.md is the user's guide.
//!
//! ## Quick start (Python)
//! ```text
//! import gymnasium, tempowam
//! env = gymnasium.make("tempowam/pick_place-v0", setting="randomized")
//! model = tempowam.Model.open("zoo/fastwam-s2", runtime="ort")
//! monitor = tempowam.RpmMonitor("monitors/rpm-fastwam-s2", runtime="ort")
//! scheme = tempowam.tempowam(monitor, "monitors/rpm-fastwam-s2/calibration.json")
//! report = tempowam.Executor(model, scheme).run_episode(env, seed=7)
//! ```
//!
//! ## Building
//! `scripts/setup-tempo-py.sh` (run by `scripts/setup.sh`) builds it with maturin into `.venv`;
//! maturin sets `PYO3_BUILD_EXTENSION_MODULE`, so plain cargo builds and tests link libpython as
//! usual (`build.rs` gives them its rpath).
//!
//! ## Features
//! | feature | what it adds |
//! |---|---|
//! | `mujoco` (default) | TempoBench tasks (`TempoBench`, the gymnasium environments) |
//! | `renderer` | rendered observations, for zoo models that read images |
//! | `ort`, `burn` (default), `tch` | model and monitor runtimes |
//! | `remote` (default) | `Model.remote`: models over the openpi websocket protocol |

mod convert;
mod env;
mod error;
mod executor;
mod model;
mod report;
mod scheme;

use pyo3::prelude::*;

/// The seed of call `call` of the episode seeded `seed`, as the executor derives it: pass it to
/// `Model.infer` to replay an episode's model noise.
#[pyfunction]
fn call_seed(seed: u64, call: usize) -> u64 {
    tempo_core::call_seed(seed, call)
}

/// The runtimes this build contains (`ort`, `burn`, ...).
#[pyfunction]
fn runtimes() -> Vec<String> {
    tempo_backends::Runtime::compiled().into_iter().map(|r| r.to_string()).collect()
}

/// The extension module `tempowam._native`.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    error::register(m)?;
    m.add_class::<scheme::Config>()?;
    m.add_class::<scheme::RpmMonitor>()?;
    m.add_class::<scheme::Scheme>()?;
    m.add_function(wrap_pyfunction!(scheme::fixed, m)?)?;
    m.add_function(wrap_pyfunction!(scheme::tempowam, m)?)?;
    m.add_function(wrap_pyfunction!(scheme::aac, m)?)?;
    m.add_function(wrap_pyfunction!(scheme::auto_horizon, m)?)?;
    m.add_class::<model::ModelSpec>()?;
    m.add_class::<model::Model>()?;
    m.add_class::<model::Observation>()?;
    #[cfg(feature = "mujoco")]
    m.add_class::<env::TempoBench>()?;
    m.add_class::<env::Environment>()?;
    m.add_class::<executor::Executor>()?;
    m.add_class::<report::EpisodeReport>()?;
    m.add_class::<report::Decision>()?;
    m.add_class::<report::Chunk>()?;
    m.add_function(wrap_pyfunction!(call_seed, m)?)?;
    m.add_function(wrap_pyfunction!(runtimes, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
