//! Which runtime runs a graph, as a config names it.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result};

/// Where a burn graph runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BurnDevice {
    /// burn's pure-Rust CPU backend (the default: the fastest at batch 1 here).
    #[default]
    Flex,
    /// burn's ndarray CPU backend.
    Ndarray,
    /// burn's wgpu backend (a GPU, or lavapipe on a CPU); needs feature `burn-wgpu`.
    Wgpu,
}

/// A model runtime.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Runtime {
    /// libtorch through tch (TorchScript).
    Tch,
    /// ONNX Runtime through ort.
    Ort,
    /// burn, on a device.
    Burn(BurnDevice),
    /// tempowam's own CPU kernels: the monitor's step graph only (not a model's).
    Fused,
}

impl Runtime {
    /// Every runtime name [`Runtime::from_str`] accepts.
    pub const NAMES: [&'static str; 7] =
        ["tch", "ort", "burn", "burn-flex", "burn-ndarray", "burn-wgpu", "fused"];

    /// Every runtime, compiled in or not.
    pub const ALL: [Runtime; 6] = [
        Runtime::Ort,
        Runtime::Tch,
        Runtime::Burn(BurnDevice::Flex),
        Runtime::Burn(BurnDevice::Ndarray),
        Runtime::Burn(BurnDevice::Wgpu),
        Runtime::Fused,
    ];

    /// The runtimes this build contains.
    pub fn compiled() -> Vec<Runtime> {
        Runtime::ALL.into_iter().filter(|r| r.compiled_in()).collect()
    }

    /// The cargo feature this runtime needs.
    pub fn feature(self) -> &'static str {
        match self {
            Runtime::Tch => "tch",
            Runtime::Ort => "ort",
            Runtime::Burn(BurnDevice::Wgpu) => "burn-wgpu",
            Runtime::Burn(_) => "burn",
            Runtime::Fused => "fused",
        }
    }

    /// Whether this build contains the runtime.
    pub fn compiled_in(self) -> bool {
        match self {
            Runtime::Tch => cfg!(feature = "tch"),
            Runtime::Ort => cfg!(feature = "ort"),
            Runtime::Burn(BurnDevice::Wgpu) => cfg!(feature = "burn-wgpu"),
            Runtime::Burn(_) => cfg!(feature = "burn"),
            Runtime::Fused => cfg!(feature = "fused"),
        }
    }

    /// [`Error::FeatureDisabled`] unless the runtime is compiled in.
    pub fn ensure_compiled_in(self) -> Result<()> {
        if self.compiled_in() {
            Ok(())
        } else {
            Err(Error::FeatureDisabled { backend: self.name(), feature: self.feature() })
        }
    }

    /// The runtime's name in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Runtime::Tch => "tch",
            Runtime::Ort => "ort",
            Runtime::Burn(BurnDevice::Flex) => "burn",
            Runtime::Burn(BurnDevice::Ndarray) => "burn-ndarray",
            Runtime::Burn(BurnDevice::Wgpu) => "burn-wgpu",
            Runtime::Fused => "fused",
        }
    }

    /// Whether it runs models (every runtime but `fused`, which runs monitor step graphs only).
    pub fn runs_models(self) -> bool {
        self != Runtime::Fused
    }
}

impl fmt::Display for Runtime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Runtime {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "tch" => Runtime::Tch,
            "ort" => Runtime::Ort,
            "burn" | "burn-flex" => Runtime::Burn(BurnDevice::Flex),
            "burn-ndarray" => Runtime::Burn(BurnDevice::Ndarray),
            "burn-wgpu" => Runtime::Burn(BurnDevice::Wgpu),
            "fused" => Runtime::Fused,
            other => {
                return Err(Error::config(
                    "runtime",
                    format!("is {other:?}: pick one of {:?}", Runtime::NAMES),
                ));
            }
        })
    }
}

impl Serialize for Runtime {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Runtime {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Runtime settings shared by every runtime.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RuntimeOptions {
    /// Intra-op threads (1 by default: lowest latency at batch 1 on a small machine).
    pub threads: usize,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        RuntimeOptions { threads: 1 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for name in Runtime::NAMES {
            let r: Runtime = name.parse().unwrap();
            let again: Runtime = r.name().parse().unwrap();
            assert_eq!(r, again);
        }
        assert!("onnx".parse::<Runtime>().unwrap_err().to_string().contains("pick one of"));
    }

    #[test]
    fn compiled_in_follows_the_features() {
        assert_eq!(Runtime::Tch.compiled_in(), cfg!(feature = "tch"));
        assert_eq!(Runtime::Ort.compiled_in(), cfg!(feature = "ort"));
        assert_eq!(Runtime::Burn(BurnDevice::Ndarray).compiled_in(), cfg!(feature = "burn"));
        assert_eq!(Runtime::Burn(BurnDevice::Wgpu).compiled_in(), cfg!(feature = "burn-wgpu"));
        assert_eq!(Runtime::Fused.compiled_in(), cfg!(feature = "fused"));
        for r in Runtime::ALL {
            assert_eq!(r.ensure_compiled_in().is_ok(), r.compiled_in(), "{r}");
        }
    }
}
