//! Flag groups several commands share, and the closed choices as value enums, so each flag is
//! declared once and a wrong value is refused by the parser with the list of valid ones.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use tempo_backends::{BurnDevice, FeatureSource, Runtime};

/// `--threads`: worker threads.
#[derive(Args, Debug, Clone, Copy)]
pub struct Threads {
    /// Worker threads (default: all cores).
    #[arg(long = "threads")]
    threads: Option<usize>,
}

impl Threads {
    /// The number given, or every core of this machine.
    pub fn get(self) -> usize {
        self.threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
    }
}

/// `--task` (repeat): a subset of tasks.
#[derive(Args, Debug, Clone, Default)]
pub struct Tasks {
    /// Only these tasks (repeat the flag); default all.
    #[arg(long = "task")]
    pub tasks: Vec<String>,
}

/// `--dataset` (repeat, at least one): LeRobot datasets.
#[derive(Args, Debug, Clone)]
pub struct Datasets {
    /// LeRobot dataset (repeat the flag).
    #[arg(long = "dataset", required = true)]
    pub datasets: Vec<PathBuf>,
}

/// `--json`: where a command writes its results as JSON.
#[derive(Args, Debug, Clone, Default)]
pub struct Json {
    /// Write the results as JSON here.
    #[arg(long = "json")]
    pub json: Option<PathBuf>,
}

/// `--cache`: the monitor's feature cache.
#[derive(Args, Debug, Clone)]
pub struct Cache {
    /// Feature cache.
    #[arg(long = "cache", default_value = "runs/cache")]
    pub cache: PathBuf,
}

/// A model runtime.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum RuntimeName {
    // ONNX Runtime.
    Ort,
    // libtorch (TorchScript).
    Tch,
    // burn on its flex CPU backend.
    #[value(alias = "burn-flex")]
    Burn,
    // burn on its ndarray CPU backend.
    BurnNdarray,
    // burn on wgpu (a GPU, or lavapipe on a CPU).
    BurnWgpu,
    // tempowam's own CPU kernels (a monitor's step only).
    Fused,
}

impl From<RuntimeName> for Runtime {
    fn from(r: RuntimeName) -> Runtime {
        match r {
            RuntimeName::Ort => Runtime::Ort,
            RuntimeName::Tch => Runtime::Tch,
            RuntimeName::Burn => Runtime::Burn(BurnDevice::Flex),
            RuntimeName::BurnNdarray => Runtime::Burn(BurnDevice::Ndarray),
            RuntimeName::BurnWgpu => Runtime::Burn(BurnDevice::Wgpu),
            RuntimeName::Fused => Runtime::Fused,
        }
    }
}

/// Where the monitor's features come from.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceName {
    // The backbone's own features (`ChunkOutput::features`).
    Shared,
    // The monitor runs its feature model's encoder itself.
    Own,
}

impl From<SourceName> for FeatureSource {
    fn from(s: SourceName) -> FeatureSource {
        match s {
            SourceName::Shared => FeatureSource::Shared,
            SourceName::Own => FeatureSource::Own,
        }
    }
}

/// The monitor's size (the `monitor` commands, feature `burn`).
#[cfg(feature = "burn")]
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum SizeName {
    // The paper's network (about 2.2M parameters).
    Paper,
    // A small network for tests and quick runs.
    Small,
}

#[cfg(feature = "burn")]
impl SizeName {
    /// The name the training code takes.
    pub fn name(self) -> &'static str {
        match self {
            SizeName::Paper => "paper",
            SizeName::Small => "small",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_runtime_name_parses_to_the_library_runtime_of_the_same_name() {
        for r in RuntimeName::value_variants() {
            let name = r.to_possible_value().unwrap().get_name().to_string();
            assert_eq!(Runtime::from(*r), name.parse::<Runtime>().unwrap(), "{name}");
        }
        assert_eq!(RuntimeName::from_str("burn-flex", false).unwrap(), RuntimeName::Burn);
    }

    #[test]
    fn size_names_are_the_value_names() {
        for s in SizeName::value_variants() {
            assert_eq!(s.to_possible_value().unwrap().get_name(), s.name());
        }
    }
}
