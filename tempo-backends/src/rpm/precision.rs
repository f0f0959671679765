//! The numeric precision a monitor's step graph runs at (`precision` in the monitor card), and the
//! runtimes that can run each one.
//!
//! `fp32` is the trained network itself and runs everywhere. `int8` is the ONNX step graph with
//! its weight matrices quantised to 8 bits (ONNX Runtime's dynamic quantisation: activations are
//! quantised per call) on ort, and on `fused` the weights quantised per row when the step is
//! opened (activations stay `f32`, their products exact in integers). `bf16` is the TorchScript
//! step graph with bfloat16 weights and arithmetic (libtorch through oneDNN, which uses AVX-512
//! BF16 where the CPU has it) on tch, and on `fused` bfloat16 weights with `f32` arithmetic.
//! ONNX Runtime has no bfloat16 matrix product on the CPU, and burn runs `fp32` only.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result};

use crate::runtime::Runtime;

/// A step graph's precision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// 32-bit floats: the trained weights, on every runtime.
    #[default]
    Fp32,
    /// bfloat16 weights (tch: and arithmetic; fused: `f32` arithmetic).
    Bf16,
    /// 8-bit integer weights (ort: activations quantised to 8 bits per call; fused: to 16).
    Int8,
}

impl Precision {
    /// Every precision, in the order the card documents them.
    pub const ALL: [Precision; 3] = [Precision::Fp32, Precision::Bf16, Precision::Int8];
    /// Every name [`Precision::from_str`] accepts.
    pub const NAMES: [&'static str; 3] = ["fp32", "bf16", "int8"];

    /// Its name in cards, configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Bf16 => "bf16",
            Precision::Int8 => "int8",
        }
    }

    /// Whether `runtime` can run a step graph of this precision.
    pub fn runs_on(self, runtime: Runtime) -> bool {
        match self {
            Precision::Fp32 => true,
            Precision::Bf16 => matches!(runtime, Runtime::Tch | Runtime::Fused),
            Precision::Int8 => matches!(runtime, Runtime::Ort | Runtime::Fused),
        }
    }

    /// The runtime names that run this precision (`tch`, `ort`, `burn` ...).
    pub fn runtimes(self) -> Vec<&'static str> {
        let mut names: Vec<&'static str> =
            Runtime::ALL.into_iter().filter(|&r| self.runs_on(r)).map(Runtime::name).collect();
        names.dedup();
        names
    }

    /// [`Error::Config`] on field `precision` unless `runtime` runs this precision; the message
    /// names the runtimes that do.
    pub fn ensure_runs_on(self, runtime: Runtime, monitor: &str) -> Result<()> {
        if self.runs_on(runtime) {
            return Ok(());
        }
        Err(Error::config(
            "precision",
            format!(
                "is {self} for monitor `{monitor}`, which runtime {runtime} cannot run: {self} runs on {} only; pick that runtime, or precision \"fp32\"",
                self.runtimes().join(", ")
            ),
        ))
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Precision {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Precision::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| {
            Error::config("precision", format!("is {s:?}: pick one of {:?}", Precision::NAMES))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::BurnDevice;

    #[test]
    fn names_round_trip_and_an_unknown_one_lists_the_valid_ones() {
        for name in Precision::NAMES {
            assert_eq!(name.parse::<Precision>().unwrap().name(), name);
        }
        let e = "fp16".parse::<Precision>().unwrap_err().to_string();
        assert!(e.contains("\"fp16\"") && e.contains("[\"fp32\", \"bf16\", \"int8\"]"), "{e}");
        assert_eq!(Precision::default(), Precision::Fp32);
    }

    #[test]
    fn each_precision_names_the_runtimes_that_run_it() {
        assert_eq!(Precision::Fp32.runtimes(), ["ort", "tch", "burn", "burn-ndarray", "burn-wgpu", "fused"]);
        assert_eq!(Precision::Int8.runtimes(), ["ort", "fused"]);
        assert_eq!(Precision::Bf16.runtimes(), ["tch", "fused"]);
        let e = Precision::Int8.ensure_runs_on(Runtime::Burn(BurnDevice::Flex), "m").unwrap_err();
        assert!(matches!(&e, Error::Config { field, .. } if field == "precision"), "{e}");
        assert!(e.to_string().contains("int8 runs on ort, fused only"), "{e}");
        assert!(Precision::Bf16.ensure_runs_on(Runtime::Tch, "m").is_ok());
    }
}
