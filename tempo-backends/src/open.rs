//! Opening an exported network on a runtime: the one dispatch over tch, ort and burn, used for a
//! model card's parts ([`open_graph`]) and a monitor's step graph (which `fused` runs too).

use std::path::PathBuf;

use tempo_core::{Error, Result};

use crate::card::ModelCard;
use crate::graph::{Graph, Part};
#[cfg(feature = "burn")]
use crate::runtime::BurnDevice;
use crate::runtime::{Runtime, RuntimeOptions};

/// An exported network as the runtimes open it: a part of a model card, or a monitor's step graph.
///
/// Each loader is compiled with its runtime's feature only; [`open`] is the one place that picks
/// among them.
pub(crate) trait Exported {
    /// The file `runtime` loads, checked against the hash its card records (`runtime` is compiled in).
    fn weights(&self, runtime: Runtime) -> Result<PathBuf>;
    /// Opens `path` on libtorch.
    #[cfg(feature = "tch")]
    fn open_tch(&self, path: &std::path::Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>>;
    /// Opens `path` on ONNX Runtime.
    #[cfg(feature = "ort")]
    fn open_ort(&self, path: &std::path::Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>>;
    /// Opens `path` on burn, on `device`.
    #[cfg(feature = "burn")]
    fn open_burn(
        &self,
        device: BurnDevice,
        path: &std::path::Path,
        opts: RuntimeOptions,
    ) -> Result<Box<dyn Graph>>;
    /// Opens `path` on the fused kernels (a monitor's step graph: [`Exported::weights`] refuses
    /// `fused` for anything else, so the default is never reached).
    #[cfg(feature = "fused")]
    fn open_fused(&self, path: &std::path::Path) -> Result<Box<dyn Graph>> {
        Err(Error::model_file(path, "runtime fused runs a monitor's step graph only"))
    }
}

/// Opens `net` on `runtime`: [`Error::FeatureDisabled`] when the runtime is not compiled in (before
/// any file is looked at), else its checked weight file loaded by the runtime's loader.
pub(crate) fn open(net: &dyn Exported, runtime: Runtime, opts: RuntimeOptions) -> Result<Box<dyn Graph>> {
    runtime.ensure_compiled_in()?;
    let path = net.weights(runtime)?;
    let _ = (&path, opts);
    match runtime {
        #[cfg(feature = "tch")]
        Runtime::Tch => net.open_tch(&path, opts),
        #[cfg(feature = "ort")]
        Runtime::Ort => net.open_ort(&path, opts),
        #[cfg(feature = "burn")]
        Runtime::Burn(device) => net.open_burn(device, &path, opts),
        #[cfg(feature = "fused")]
        Runtime::Fused => net.open_fused(&path),
        #[allow(unreachable_patterns)]
        other => Err(Error::FeatureDisabled { backend: other.name(), feature: other.feature() }),
    }
}

/// Loads `part` of `card` on `runtime`.
///
/// Fails with [`Error::FeatureDisabled`] when the runtime is not compiled in, and with
/// [`Error::ModelFile`] when the weight file is missing, truncated or does not fit the card.
pub fn open_graph(
    card: &ModelCard,
    part: Part,
    runtime: Runtime,
    opts: RuntimeOptions,
) -> Result<Box<dyn Graph>> {
    open(&ModelPart(card, part), runtime, opts)
}

/// A part of a model card, as [`open`] opens it.
struct ModelPart<'a>(&'a ModelCard, Part);

impl Exported for ModelPart<'_> {
    fn weights(&self, runtime: Runtime) -> Result<std::path::PathBuf> {
        self.0.weights(self.1, runtime)
    }

    #[cfg(feature = "tch")]
    fn open_tch(&self, path: &std::path::Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>> {
        Ok(Box::new(crate::tch::TchGraph::open(self.0, self.1, path, opts)?))
    }

    #[cfg(feature = "ort")]
    fn open_ort(&self, path: &std::path::Path, opts: RuntimeOptions) -> Result<Box<dyn Graph>> {
        Ok(Box::new(crate::ort::OrtGraph::open(self.0, self.1, path, opts)?))
    }

    #[cfg(feature = "burn")]
    fn open_burn(
        &self,
        device: crate::BurnDevice,
        path: &std::path::Path,
        opts: RuntimeOptions,
    ) -> Result<Box<dyn Graph>> {
        crate::burn::open(self.0, self.1, device, path, opts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`open`] in every build: a runtime compiled in gets as far as its weight file, one that is
    /// not says which feature to rebuild with, before any file is looked at.
    #[test]
    fn open_refuses_a_missing_runtime_before_looking_for_files() {
        struct NoFile(std::cell::RefCell<Vec<Runtime>>);
        impl Exported for NoFile {
            fn weights(&self, runtime: Runtime) -> Result<PathBuf> {
                self.0.borrow_mut().push(runtime);
                Err(Error::model_file("nowhere", "no such file"))
            }
            #[cfg(feature = "tch")]
            fn open_tch(&self, _: &std::path::Path, _: RuntimeOptions) -> Result<Box<dyn Graph>> {
                unreachable!("weights failed")
            }
            #[cfg(feature = "ort")]
            fn open_ort(&self, _: &std::path::Path, _: RuntimeOptions) -> Result<Box<dyn Graph>> {
                unreachable!("weights failed")
            }
            #[cfg(feature = "burn")]
            fn open_burn(
                &self,
                _: BurnDevice,
                _: &std::path::Path,
                _: RuntimeOptions,
            ) -> Result<Box<dyn Graph>> {
                unreachable!("weights failed")
            }
        }
        let net = NoFile(Default::default());
        for r in Runtime::ALL {
            let e = open(&net, r, RuntimeOptions::default()).map(|_| ()).unwrap_err();
            if r.compiled_in() {
                assert!(matches!(e, Error::ModelFile { .. }), "{r}: {e}");
            } else {
                assert!(matches!(e, Error::FeatureDisabled { .. }), "{r}: {e}");
                assert!(e.to_string().contains(&format!("--features {}", r.feature())), "{r}: {e}");
            }
        }
        assert_eq!(*net.0.borrow(), Runtime::compiled());
    }
}
