//! The evaluation config: backbones x runtimes x schemes x tasks x settings x trials.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use tempo_core::{Config, RateSpan, TempoConfig};

/// An execution scheme named in the config.
#[derive(Debug, Clone, PartialEq)]
pub enum SchemeSpec {
    /// `fixed:K`, or `fixed` for the model's default execution horizon.
    Fixed(Option<usize>),
    /// `tempowam`, or `tempowam:slice` / `tempowam:elapsed` to override `core.tempo.rate_span`.
    Tempo(Option<RateSpan>),
    /// `aac`.
    Aac,
    /// `auto-horizon`.
    AutoHorizon,
}

impl SchemeSpec {
    /// Parses `fixed`, `fixed:24`, `tempowam` (`tempowam:slice`, `tempowam:elapsed`), `aac` or
    /// `auto-horizon`.
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        Ok(match s {
            "fixed" => SchemeSpec::Fixed(None),
            "tempowam" => SchemeSpec::Tempo(None),
            "tempowam:slice" => SchemeSpec::Tempo(Some(RateSpan::Slice)),
            "tempowam:elapsed" => SchemeSpec::Tempo(Some(RateSpan::Elapsed)),
            "aac" => SchemeSpec::Aac,
            "auto-horizon" => SchemeSpec::AutoHorizon,
            _ => match s.strip_prefix("fixed:").map(str::parse::<usize>) {
                Some(Ok(k)) if k > 0 => SchemeSpec::Fixed(Some(k)),
                _ => {
                    bail!(
                        "unknown scheme `{s}`: use fixed, fixed:K (K >= 1), tempowam, tempowam:slice, \
                         tempowam:elapsed, aac or auto-horizon"
                    )
                }
            },
        })
    }

    /// Whether this is TempoWAM (which needs a monitor and a delta' book).
    pub fn is_tempo(&self) -> bool {
        matches!(self, SchemeSpec::Tempo(_))
    }

    /// The TempoWAM constants this scheme runs with: `base` with the scheme's rate span, if it names one.
    pub fn tempo_config(&self, base: &TempoConfig) -> TempoConfig {
        let mut tempo = base.clone();
        if let SchemeSpec::Tempo(Some(span)) = self {
            tempo.rate_span = *span;
        }
        tempo
    }
}

/// The progress monitor TempoWAM uses beside a backbone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorSpec {
    /// The monitor folder (`monitor.json`).
    pub dir: PathBuf,
    /// Its calibration file (`kappa_task` per task); without one every task uses kappa = 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<PathBuf>,
    /// Feature source, `shared` or `own` (default: the monitor card's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Runtime of the monitor (default: the backbone's runtime).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runtime: Option<String>,
}

/// What `tempo eval` runs. Unknown keys are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// First evaluation seed; trial `i` uses `seed + i` under every scheme.
    pub seed: u64,
    /// Episodes per (backbone, runtime, scheme, task, setting).
    pub trials: usize,
    /// Backbones: `mock` (the toy's mock WAM), a key of `models`, or a model card's folder.
    pub backbones: Vec<String>,
    /// Runtimes: `native` for the mock; `ort`, `tch`, `burn`, `burn-ndarray`, `burn-wgpu` for models.
    pub runtimes: Vec<String>,
    /// Model folders by backbone name.
    pub models: BTreeMap<String, PathBuf>,
    /// Progress monitors by backbone name (for the `tempowam` scheme).
    pub monitors: BTreeMap<String, MonitorSpec>,
    /// Intra-op threads of each model instance (one instance per worker).
    pub intra_threads: usize,
    /// Schemes; the first is the baseline the tables compare against.
    pub schemes: Vec<String>,
    /// Per-backbone scheme lists that replace `schemes` for that backbone (a Motus-style model has
    /// no samples or attention, so AAC and Auto-Horizon do not apply to it).
    pub backbone_schemes: BTreeMap<String, Vec<String>>,
    /// Tasks of the backbone's environment.
    pub tasks: Vec<String>,
    /// Settings.
    pub settings: Vec<String>,
    /// Scheme constants.
    pub core: Config,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            seed: 0,
            trials: 50,
            backbones: vec!["mock".into()],
            runtimes: vec!["native".into()],
            models: BTreeMap::from([
                ("fastwam".to_string(), PathBuf::from("zoo/fastwam-s2")),
                ("motus".to_string(), PathBuf::from("zoo/motus-s2")),
            ]),
            monitors: BTreeMap::from([
                (
                    "fastwam".to_string(),
                    MonitorSpec {
                        dir: PathBuf::from("monitors/rpm-fastwam-s2"),
                        calibration: Some(PathBuf::from("monitors/rpm-fastwam-s2/calibration.json")),
                        source: None,
                        runtime: None,
                    },
                ),
                (
                    "motus".to_string(),
                    MonitorSpec {
                        dir: PathBuf::from("monitors/rpm-fastwam-s2"),
                        calibration: Some(PathBuf::from("monitors/rpm-fastwam-s2/calibration-motus.json")),
                        source: Some("own".into()),
                        runtime: None,
                    },
                ),
            ]),
            intra_threads: 1,
            schemes: vec!["fixed:24".into(), "fixed:12".into(), "tempowam".into()],
            backbone_schemes: BTreeMap::new(),
            tasks: vec!["traverse".into(), "thread".into()],
            settings: vec!["clean".into(), "randomized".into()],
            core: Config::default(),
        }
    }
}

impl EvalConfig {
    /// Reads and checks a TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let cfg: EvalConfig =
            toml::from_str(&text).with_context(|| format!("cannot parse {}", path.display()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field.
    pub fn validate(&self) -> anyhow::Result<()> {
        if self.trials == 0 {
            bail!("invalid config: `trials` = 0: must be >= 1");
        }
        for (field, list) in [
            ("backbones", &self.backbones),
            ("runtimes", &self.runtimes),
            ("schemes", &self.schemes),
            ("tasks", &self.tasks),
            ("settings", &self.settings),
        ] {
            if list.is_empty() {
                bail!("invalid config: `{field}` is empty: list at least one");
            }
        }
        for s in self.schemes.iter().chain(self.backbone_schemes.values().flatten()) {
            SchemeSpec::parse(s)?;
        }
        if let Some((b, _)) = self.backbone_schemes.iter().find(|(_, l)| l.is_empty()) {
            bail!("invalid config: `backbone_schemes.{b}` is empty: list at least one scheme");
        }
        if self.intra_threads == 0 {
            bail!("invalid config: `intra_threads` = 0: must be >= 1");
        }
        self.core.validate()?;
        Ok(())
    }

    /// The resolved config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the eval config serialises")
    }
}

impl EvalConfig {
    /// The schemes `backbone` runs.
    pub fn schemes_of(&self, backbone: &str) -> &[String] {
        self.backbone_schemes.get(backbone).unwrap_or(&self.schemes)
    }
}

/// For a one-off run of a model backbone without a config file: replaces the toy's defaults that
/// flags did not override (runtime `native` becomes `ort`, the toy tasks become every TempoBench task
/// that each backbone's model card was trained on).
pub fn default_model_lists(cfg: &mut EvalConfig) {
    let toy = EvalConfig::default();
    if cfg.runtimes == toy.runtimes {
        cfg.runtimes = vec!["ort".into()];
    }
    #[cfg(feature = "mujoco")]
    if cfg.tasks == toy.tasks {
        let mut tasks: Vec<&str> = tempo_adapters::suite::all().iter().map(|t| t.id).collect();
        for b in &cfg.backbones {
            let card =
                super::backbone::model_dir(cfg, b).and_then(|d| tempo_backends::ModelCard::load(d).ok());
            if let Some(card) = card {
                let known = tempo_adapters::suite::known_by(&card.instructions);
                tasks.retain(|t| known.iter().any(|k| k.id == *t));
            }
        }
        cfg.tasks = tasks.into_iter().map(str::to_string).collect();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemes_parse_and_bad_ones_list_the_valid_names() {
        assert_eq!(SchemeSpec::parse("fixed:24").unwrap(), SchemeSpec::Fixed(Some(24)));
        assert_eq!(SchemeSpec::parse("fixed").unwrap(), SchemeSpec::Fixed(None));
        assert_eq!(SchemeSpec::parse("tempowam").unwrap(), SchemeSpec::Tempo(None));
        assert_eq!(SchemeSpec::parse("tempowam:slice").unwrap(), SchemeSpec::Tempo(Some(RateSpan::Slice)));
        assert_eq!(
            SchemeSpec::parse("tempowam:elapsed").unwrap(),
            SchemeSpec::Tempo(Some(RateSpan::Elapsed))
        );
        let err = SchemeSpec::parse("tempowam:steps").unwrap_err().to_string();
        assert!(err.contains("tempowam:slice"), "{err}");
        assert_eq!(SchemeSpec::parse("auto-horizon").unwrap(), SchemeSpec::AutoHorizon);
        let err = SchemeSpec::parse("fixed:0").unwrap_err().to_string();
        assert!(err.contains("tempowam:elapsed, aac or auto-horizon"), "{err}");
        assert!(SchemeSpec::parse("tempo").is_err());
    }

    #[test]
    fn config_round_trips_and_rejects_unknown_keys() {
        let c = EvalConfig::default();
        let back: EvalConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
        assert!(toml::from_str::<EvalConfig>("trails = 3\n").is_err());
        let empty = EvalConfig { schemes: vec![], ..EvalConfig::default() };
        assert!(empty.validate().unwrap_err().to_string().contains("`schemes` is empty"));
    }
}
