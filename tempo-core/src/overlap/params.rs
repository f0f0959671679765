//! The knobs of the overlapped mode.

use serde::{Deserialize, Serialize};

use super::align::BlendShape;
use super::pipeline::check_period;
use crate::error::{Error, Result};

/// The knobs of [`super::OverlapExecutor`]. [`OverlapParams::synchronous`] is the reference: no early
/// start, no bridge, no blend (at latency 0 it is the synchronous [`crate::Executor`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OverlapParams {
    /// Control period (ms): one action, or one hold, per period.
    pub period_ms: f64,
    /// Start calls early: when the chunk would run out before an answer (remaining actions <=
    /// round-trip ticks + `margin`), and when the calibrated ratio trends below `threshold` by
    /// the next decision.
    pub early_start: bool,
    /// The episode's last decisions whose ratios give the trend's slope (>= 2).
    pub trend_window: usize,
    /// Spare ticks: a call starts this many ticks before its answer is due.
    pub margin: usize,
    /// Actions over which a new chunk blends in from the old one (0: switch at once).
    pub blend: usize,
    /// How the new chunk's weight rises over the blend.
    pub blend_shape: BlendShape,
    /// After a replan, keep executing the discarded actions until the new chunk is there, instead
    /// of holding.
    pub bridge: bool,
    /// Send each call the actions the robot will surely execute while it is out (the round trip's
    /// worth, see [`crate::InferRequest::prefix`]), so that the chunk starts with them and
    /// continues from where they lead (real-time chunking's inpainting). Needs a model whose spec
    /// declares [`crate::ModelSpec::inpainting`].
    pub inpaint: bool,
    /// The scheme's continue threshold on the calibrated ratio (TempoWAM: 1), for the trend.
    pub threshold: f32,
    /// The longest hold (ticks) before the episode fails: a model that never answers.
    pub max_wait_ticks: usize,
}

impl Default for OverlapParams {
    fn default() -> Self {
        OverlapParams {
            period_ms: 25.0,
            early_start: true,
            trend_window: 3,
            margin: 0,
            blend: 0,
            blend_shape: BlendShape::Linear,
            bridge: true,
            inpaint: false,
            threshold: 1.0,
            max_wait_ticks: 400,
        }
    }
}

impl OverlapParams {
    /// The overlapped mode with its default knobs, chosen on TempoBench seeds 200..=219 (see
    /// `docs/OVERLAP.md`). `margin` 0 suits a latency known to the tick ([`super::SimulatedLatency`]);
    /// a real server wants its jitter in ticks there.
    pub fn overlapped() -> Self {
        OverlapParams::default()
    }

    /// The synchronous reference: the robot holds while every call is out.
    pub fn synchronous() -> Self {
        OverlapParams {
            early_start: false,
            bridge: false,
            blend: 0,
            inpaint: false,
            ..OverlapParams::default()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        check_period(self.period_ms)?;
        if self.trend_window < 2 {
            return Err(Error::config(
                "overlap.trend_window",
                format!("= {}: must be >= 2 (a slope needs two ratios)", self.trend_window),
            ));
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(Error::config(
                "overlap.threshold",
                format!("= {}: must be positive", self.threshold),
            ));
        }
        if self.max_wait_ticks == 0 {
            return Err(Error::config("overlap.max_wait_ticks", "= 0: must be >= 1"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_synchronous_reference_turns_every_overlap_off() {
        let s = OverlapParams::synchronous();
        assert!(!s.early_start && !s.bridge && s.blend == 0 && !s.inpaint);
        assert_eq!(s.period_ms, OverlapParams::overlapped().period_ms);
        for bad in [
            OverlapParams { period_ms: 0.0, ..OverlapParams::default() },
            OverlapParams { trend_window: 1, ..OverlapParams::default() },
            OverlapParams { threshold: f32::NAN, ..OverlapParams::default() },
            OverlapParams { max_wait_ticks: 0, ..OverlapParams::default() },
        ] {
            assert!(matches!(bad.validate(), Err(Error::Config { .. })), "{bad:?}");
        }
        let back: OverlapParams = toml::from_str("blend = 5\n").unwrap();
        assert_eq!(back, OverlapParams { blend: 5, ..OverlapParams::default() });
        assert!(toml::from_str::<OverlapParams>("blnd = 5\n").is_err());
        let smooth: OverlapParams = toml::from_str("blend = 4\nblend_shape = \"smooth\"\n").unwrap();
        assert_eq!(smooth.blend_shape, BlendShape::Smooth);
        assert!(toml::from_str::<OverlapParams>("blend_shape = \"cubic\"\n").is_err());
    }
}
