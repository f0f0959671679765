//! Fixed-k: run the first `k` actions of every chunk, then replan.

use super::{ChunkContext, ChunkPlan, ExecutionScheme};
use crate::error::{Error, Result};
use crate::spec::ModelSpec;

/// The usual execution layer (FastWAM: 24 of 32 on RoboTwin-style tasks, 10 on LIBERO-style ones;
/// Motus: the whole 16-step chunk).
#[derive(Debug, Clone)]
pub struct FixedScheme {
    k: usize,
    name: String,
}

impl FixedScheme {
    /// Runs `k` actions per chunk; named `fixed-k`.
    pub fn new(k: usize) -> Self {
        FixedScheme { k, name: format!("fixed-{k}") }
    }

    /// The execution horizon.
    pub fn k(&self) -> usize {
        self.k
    }
}

impl ExecutionScheme for FixedScheme {
    fn name(&self) -> &str {
        &self.name
    }

    fn check(&self, spec: &ModelSpec) -> Result<()> {
        if self.k == 0 || self.k > spec.horizon {
            return Err(Error::config(
                "fixed.k",
                format!(
                    "= {}: must be in 1..={} (the horizon of model `{}`)",
                    self.k, spec.horizon, spec.name
                ),
            ));
        }
        Ok(())
    }

    fn plan_chunk(&mut self, _cx: &ChunkContext<'_>) -> Result<ChunkPlan> {
        Ok(ChunkPlan::prefix(self.k))
    }
}
