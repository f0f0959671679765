//! Configuration: serde + TOML, unknown keys rejected, every paper constant a field with the paper's
//! default, one `validate()` that names the field and its allowed range.
//!
//! ```toml
//! [executor]
//! max_steps = 400        # optional: overrides the environment's limit
//!
//! [fixed]
//! k = 24
//!
//! [tempo]
//! n_p = 10
//! threshold = 1.0
//! rho_floor = 0.2
//! rate_span = "elapsed"           # or "slice" (the paper's literal n_t)
//! ema_lambda = 0.5
//! kappa_floor = 0.05
//! on_monitor_error = "fallback"   # or "fail"
//!
//! [aac]                  # defaults: LIBERO's 7-D actions (xyz, axis-angle, gripper)
//! samples = 5
//! translation = [0, 1, 2]
//! rotation = [3, 4, 5]
//! gripper = [6]           # [] when the actions have no gripper
//! move_th = 3.0
//!
//! [auto_horizon]
//! hold_thr = 0.3
//! max_entropy_q = 0.9
//!
//! [tempo.delta]
//! init = 0.8
//! target = 0.95
//! eta = 0.05
//! min = 0.4
//! max = 1.0
//! beta = 0.9
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::calibrate::{Calibrator, DeltaCalibrator, DeltaParams, EmaKappa, KappaTable, SharedDeltaBook};
use crate::error::{Error, Result};
use crate::monitor::ProgressMonitor;
use crate::rate::{AepRate, RateSpan};
use crate::scheme::{AacParams, AutoHorizonParams, FixedScheme, OnMonitorError, TempoScheme};

/// The TempoWAM constants (paper Sec. "Implementation details").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TempoConfig {
    /// Unconditional prefix and maximum slice length `n_p` (10 in simulation, 4 on real robots).
    pub n_p: usize,
    /// Continue when the calibrated ratio is at least this (1).
    pub threshold: f32,
    /// Floor of the needed rate, in units of `1 / T_bar` (0.2).
    pub rho_floor: f32,
    /// What divides the estimate's change in `rho_cur`: `elapsed` (the steps between what `v_{t-1}`
    /// and `v_t` describe) or `slice` (`n_t`, the paper's literal formula); see `docs/ALGORITHM.md`.
    pub rate_span: RateSpan,
    /// In-episode EMA coefficient `lambda` of `kappa` (0.5).
    pub ema_lambda: f32,
    /// Lower bound of `kappa` (0.05; not in the paper, keeps the factor positive).
    pub kappa_floor: f32,
    /// What a monitor failure does: `fallback` (fixed execution for the rest of the chunk, counted
    /// in the report) or `fail` (the episode stops with the error).
    pub on_monitor_error: OnMonitorError,
    /// Cross-episode `delta'` update.
    pub delta: DeltaParams,
}

impl Default for TempoConfig {
    fn default() -> Self {
        TempoConfig {
            n_p: 10,
            threshold: 1.0,
            rho_floor: 0.2,
            rate_span: RateSpan::default(),
            ema_lambda: 0.5,
            kappa_floor: 0.05,
            on_monitor_error: OnMonitorError::default(),
            delta: DeltaParams::default(),
        }
    }
}

impl TempoConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.n_p == 0 {
            return Err(Error::config("tempo.n_p", "= 0: must be >= 1 (and below the model's horizon)"));
        }
        positive("tempo.threshold", self.threshold)?;
        if !(self.rho_floor > 0.0 && self.rho_floor <= 1.0) {
            return Err(Error::config("tempo.rho_floor", format!("= {}: must be in (0, 1]", self.rho_floor)));
        }
        if !(0.0..=1.0).contains(&self.ema_lambda) {
            return Err(Error::config(
                "tempo.ema_lambda",
                format!("= {}: must be in [0, 1]", self.ema_lambda),
            ));
        }
        positive("tempo.kappa_floor", self.kappa_floor)?;
        self.delta.validate("tempo.delta")
    }

    /// The scheme these constants describe: `monitor`, the AEP rate rule, the in-episode EMA from
    /// `kappa` and the cross-episode `delta'` kept in `delta_book`.
    pub fn build(
        &self,
        monitor: impl ProgressMonitor + 'static,
        kappa: KappaTable,
        delta_book: SharedDeltaBook,
    ) -> Result<TempoScheme> {
        self.validate()?;
        let calibrators: Vec<Box<dyn Calibrator>> = vec![
            Box::new(EmaKappa::new(kappa, self.ema_lambda).with_floor(self.kappa_floor)),
            Box::new(DeltaCalibrator::new(self.delta, delta_book)),
        ];
        Ok(TempoScheme::new(monitor, AepRate { floor: self.rho_floor, span: self.rate_span }, calibrators)
            .with_n_p(self.n_p)
            .with_threshold(self.threshold)
            .with_on_monitor_error(self.on_monitor_error))
    }
}

fn positive(field: &str, v: f32) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::config(field, format!("= {v}: must be positive and finite")))
    }
}

/// Fixed-k execution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FixedConfig {
    /// Actions executed per chunk (24 for a 32-step FastWAM-style chunk).
    pub k: usize,
}

impl Default for FixedConfig {
    fn default() -> Self {
        FixedConfig { k: 24 }
    }
}

impl FixedConfig {
    /// Checks the field (the horizon is checked when the executor is built).
    pub fn validate(&self) -> Result<()> {
        if self.k == 0 { Err(Error::config("fixed.k", "= 0: must be >= 1")) } else { Ok(()) }
    }

    /// The scheme.
    pub fn build(&self) -> Result<FixedScheme> {
        self.validate()?;
        Ok(FixedScheme::new(self.k))
    }
}

/// Executor settings.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExecutorConfig {
    /// Overrides the environment's step limit.
    pub max_steps: Option<usize>,
}

/// The whole core configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Executor settings.
    pub executor: ExecutorConfig,
    /// Fixed-k.
    pub fixed: FixedConfig,
    /// TempoWAM.
    pub tempo: TempoConfig,
    /// AAC (entropy-based execution length).
    pub aac: AacParams,
    /// Auto-Horizon (attention-based execution length).
    pub auto_horizon: AutoHorizonParams,
}

impl Config {
    /// Parses TOML (unknown keys are errors) and validates it. `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let cfg: Config = toml::from_str(text)
            .map_err(|source| Error::ConfigParse { origin: origin.to_owned(), source })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read config", path, e))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The resolved configuration as TOML (saved beside results).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the config serialises to TOML")
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.executor.max_steps == Some(0) {
            return Err(Error::config("executor.max_steps", "= 0: must be >= 1"));
        }
        self.fixed.validate()?;
        self.aac.validate("aac")?;
        self.auto_horizon.validate("auto_horizon")?;
        self.tempo.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let c = Config::from_toml("", "<empty>").unwrap();
        assert_eq!(c.tempo.n_p, 10);
        assert_eq!(c.tempo.ema_lambda, 0.5);
        assert_eq!(c.tempo.rho_floor, 0.2);
        assert_eq!(c.tempo.rate_span, RateSpan::Elapsed);
        let c = Config::from_toml("[tempo]\nrate_span = \"slice\"\n", "x").unwrap();
        assert_eq!(c.tempo.rate_span, RateSpan::Slice);
        let err = Config::from_toml("[tempo]\nrate_span = \"steps\"\n", "x").unwrap_err().to_string();
        assert!(err.contains("slice") && err.contains("elapsed"), "{err}");
        assert_eq!(
            c.tempo.delta,
            DeltaParams { init: 0.8, target: 0.95, eta: 0.05, min: 0.4, max: 1.0, beta: 0.9 }
        );
        assert_eq!(c.fixed.k, 24);
    }

    #[test]
    fn unknown_keys_are_rejected_with_their_name() {
        let err = Config::from_toml("[tempo]\nnp = 4\n", "cfg.toml").unwrap_err();
        assert!(matches!(err, Error::ConfigParse { .. }));
        let msg = err.to_string();
        assert!(msg.contains("cfg.toml") && msg.contains("np"), "{msg}");
        assert!(Config::from_toml("[tempo.delta]\ngamma = 1\n", "x").is_err());
        assert!(Config::from_toml("[nonsense]\n", "x").is_err());
    }

    #[test]
    fn validate_names_field_and_range() {
        let cases = [
            ("[tempo]\nn_p = 0\n", "tempo.n_p"),
            ("[tempo]\nema_lambda = 1.5\n", "tempo.ema_lambda"),
            ("[tempo]\nrho_floor = 0.0\n", "tempo.rho_floor"),
            ("[tempo]\nthreshold = -1.0\n", "tempo.threshold"),
            ("[tempo.delta]\nmax = 0.3\n", "tempo.delta.max"),
            ("[fixed]\nk = 0\n", "fixed.k"),
            ("[executor]\nmax_steps = 0\n", "executor.max_steps"),
            ("[aac]\nsamples = 1\n", "aac.samples"),
            ("[auto_horizon]\nrun_len = 0\n", "auto_horizon.run_len"),
        ];
        for (text, field) in cases {
            let err = Config::from_toml(text, "x").unwrap_err();
            assert!(err.to_string().contains(field), "{text}: {err}");
        }
    }

    #[test]
    fn round_trips_through_toml() {
        let mut c = Config::default();
        c.aac.gripper.clear();
        c.aac.rotation = vec![3];
        c.tempo.n_p = 4;
        c.tempo.rate_span = RateSpan::Slice;
        c.executor.max_steps = Some(300);
        let back = Config::from_toml(&c.to_toml(), "x").unwrap();
        assert_eq!(back, c);
    }
}
