//! The evaluation config: backbones x runtimes x schemes x tasks x settings x trials.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use tempo_backends::{FeatureSource, Precision, Runtime};
use tempo_core::{Config, Error, RateSpan, Result, TempoConfig};

/// The most intra-op threads one model instance may take.
pub const MAX_INTRA_THREADS: usize = 256;

/// An execution scheme named in the config; it reads and writes as its canonical name
/// (`fixed`, `fixed:24`, `tempowam`, `tempowam:slice`, `tempowam:elapsed`, `aac`, `auto-horizon`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SchemeSpec {
    /// `fixed:K`, or `fixed` for `[core.fixed] k` (as `tempo demo` runs it).
    Fixed(Option<usize>),
    /// `tempowam`, or `tempowam:slice` / `tempowam:elapsed` to override `core.tempo.rate_span`.
    Tempo(Option<RateSpan>),
    /// `aac`.
    Aac,
    /// `auto-horizon`.
    AutoHorizon,
}

impl FromStr for SchemeSpec {
    type Err = Error;

    /// Parses `fixed`, `fixed:24`, `tempowam` (`tempowam:slice`, `tempowam:elapsed`), `aac` or
    /// `auto-horizon`.
    fn from_str(s: &str) -> Result<Self> {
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
                    return Err(Error::config(
                        "scheme",
                        format!(
                            "is `{s}`: use fixed, fixed:K (K >= 1), tempowam, tempowam:slice, \
                             tempowam:elapsed, aac or auto-horizon"
                        ),
                    ));
                }
            },
        })
    }
}

impl fmt::Display for SchemeSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SchemeSpec::Fixed(None) => f.write_str("fixed"),
            SchemeSpec::Fixed(Some(k)) => write!(f, "fixed:{k}"),
            SchemeSpec::Tempo(None) => f.write_str("tempowam"),
            SchemeSpec::Tempo(Some(RateSpan::Slice)) => f.write_str("tempowam:slice"),
            SchemeSpec::Tempo(Some(RateSpan::Elapsed)) => f.write_str("tempowam:elapsed"),
            SchemeSpec::Aac => f.write_str("aac"),
            SchemeSpec::AutoHorizon => f.write_str("auto-horizon"),
        }
    }
}

impl SchemeSpec {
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

/// Where a backbone runs: `native` (the toy's mock WAM) or a model runtime (`ort`, `tch`, `burn`,
/// `burn-ndarray`, `burn-wgpu`). It reads and writes as that name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EvalRuntime {
    /// The mock WAM, in process.
    Native,
    /// A model runtime.
    Model(Runtime),
}

impl FromStr for EvalRuntime {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "native" => Ok(EvalRuntime::Native),
            _ => match s.parse() {
                Ok(r) => Ok(EvalRuntime::Model(r)),
                Err(_) => Err(Error::config(
                    "runtime",
                    format!("is {s:?}: pick native (the mock's) or one of {:?}", Runtime::NAMES),
                )),
            },
        }
    }
}

impl fmt::Display for EvalRuntime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EvalRuntime::Native => f.write_str("native"),
            EvalRuntime::Model(r) => f.write_str(r.name()),
        }
    }
}

/// A TempoBench (and toy) setting. Its variants carry plain comments, not doc comments, so that
/// the CLI's help keeps listing the bare names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
#[allow(missing_docs)]
pub enum SettingName {
    // The nominal scene.
    Clean,
    // Randomised physics, poses and observation noise.
    Randomized,
}

impl SettingName {
    /// The name the environments take (`Setting::named`, `ToyEnv::new`).
    pub fn name(self) -> &'static str {
        match self {
            SettingName::Clean => "clean",
            SettingName::Randomized => "randomized",
        }
    }
}

/// Serde as the `Display` / `FromStr` name.
macro_rules! serde_as_name {
    ($t:ty) => {
        impl Serialize for $t {
            fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
                s.collect_str(self)
            }
        }
        impl<'de> Deserialize<'de> for $t {
            fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
                String::deserialize(d)?.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}
serde_as_name!(SchemeSpec);
serde_as_name!(EvalRuntime);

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
    pub source: Option<FeatureSource>,
    /// Runtime of the monitor (default: the backbone's runtime).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub runtime: Option<Runtime>,
    /// Precision of its step graph, `fp32`, `bf16` or `int8` (default: the monitor card's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<Precision>,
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
    pub runtimes: Vec<EvalRuntime>,
    /// Model folders by backbone name.
    pub models: BTreeMap<String, PathBuf>,
    /// Progress monitors by backbone name (for the `tempowam` scheme).
    pub monitors: BTreeMap<String, MonitorSpec>,
    /// Remote models (openpi websocket servers) by backbone name: their URL, request keys,
    /// timeouts and API key variable. A backbone named by a `ws://` or `wss://` URL needs no entry.
    #[cfg(feature = "remote")]
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub remotes: BTreeMap<String, tempo_adapters::remote::RemoteConfig>,
    /// Intra-op threads of each model instance (one instance per worker).
    pub intra_threads: usize,
    /// Schemes; the first is the baseline the tables compare against.
    pub schemes: Vec<SchemeSpec>,
    /// Per-backbone scheme lists that replace `schemes` for that backbone (a Motus-style model has
    /// no samples or attention, so AAC and Auto-Horizon do not apply to it).
    pub backbone_schemes: BTreeMap<String, Vec<SchemeSpec>>,
    /// Tasks of the backbone's environment.
    pub tasks: Vec<String>,
    /// Settings.
    pub settings: Vec<SettingName>,
    /// Scheme constants.
    pub core: Config,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            seed: 0,
            trials: 50,
            backbones: vec!["mock".into()],
            runtimes: vec![EvalRuntime::Native],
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
                        precision: None,
                    },
                ),
                (
                    "motus".to_string(),
                    MonitorSpec {
                        dir: PathBuf::from("monitors/rpm-fastwam-s2"),
                        calibration: Some(PathBuf::from("monitors/rpm-fastwam-s2/calibration-motus.json")),
                        source: Some(FeatureSource::Own),
                        runtime: None,
                        precision: None,
                    },
                ),
            ]),
            #[cfg(feature = "remote")]
            remotes: BTreeMap::new(),
            intra_threads: 1,
            schemes: vec![SchemeSpec::Fixed(Some(24)), SchemeSpec::Fixed(Some(12)), SchemeSpec::Tempo(None)],
            backbone_schemes: BTreeMap::new(),
            tasks: vec!["traverse".into(), "thread".into()],
            settings: vec![SettingName::Clean, SettingName::Randomized],
            core: Config::default(),
        }
    }
}

impl EvalConfig {
    /// The model folder a backbone name stands for (a key of `models`, else the name as a folder),
    /// if it is not the mock.
    pub fn model_dir(&self, backbone: &str) -> Option<PathBuf> {
        if backbone == "mock" || self.is_remote(backbone) {
            return None;
        }
        Some(self.models.get(backbone).cloned().unwrap_or_else(|| PathBuf::from(backbone)))
    }

    /// Whether `backbone` is a remote model: a `ws://` / `wss://` URL or a key of `remotes`.
    pub fn is_remote(&self, backbone: &str) -> bool {
        #[cfg(feature = "remote")]
        if self.remotes.contains_key(backbone) {
            return true;
        }
        is_url(backbone)
    }

    /// The remote model config of `backbone`: its `remotes` entry, or a config of the URL it is.
    #[cfg(feature = "remote")]
    pub fn remote(&self, backbone: &str) -> Option<tempo_adapters::remote::RemoteConfig> {
        let url = || is_url(backbone).then(|| tempo_adapters::remote::RemoteConfig::new(backbone));
        self.remotes.get(backbone).cloned().or_else(url)
    }

    /// Reads a TOML file (unknown keys and unknown scheme, runtime or setting names are errors).
    /// The rest of the checks run where the config is resolved into an
    /// [`EvalPlan`](super::EvalPlan), after any command-line overrides.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io("cannot read config", path, e))?;
        toml::from_str(&text)
            .map_err(|source| Error::ConfigParse { origin: path.display().to_string(), source })
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.trials == 0 {
            return Err(Error::config("trials", "= 0: must be >= 1"));
        }
        for (field, empty) in [
            ("backbones", self.backbones.is_empty()),
            ("runtimes", self.runtimes.is_empty()),
            ("schemes", self.schemes.is_empty()),
            ("tasks", self.tasks.is_empty()),
            ("settings", self.settings.is_empty()),
        ] {
            if empty {
                return Err(Error::config(field, "is empty: list at least one"));
            }
        }
        if let Some((b, _)) = self.backbone_schemes.iter().find(|(_, l)| l.is_empty()) {
            return Err(Error::config(format!("backbone_schemes.{b}"), "is empty: list at least one scheme"));
        }
        // A name listed twice would run its episodes twice, count both and fold each into delta'
        // twice.
        let twice = |field: String, names: Vec<String>| match names
            .iter()
            .enumerate()
            .find(|(i, n)| names[..*i].contains(n))
        {
            Some((_, n)) => Err(Error::config(field, format!("lists `{n}` twice: list each once"))),
            None => Ok(()),
        };
        let names = |v: &[SchemeSpec]| v.iter().map(ToString::to_string).collect();
        twice("backbones".into(), self.backbones.clone())?;
        twice("runtimes".into(), self.runtimes.iter().map(ToString::to_string).collect())?;
        twice("schemes".into(), names(&self.schemes))?;
        twice("tasks".into(), self.tasks.clone())?;
        twice("settings".into(), self.settings.iter().map(|s| s.name().to_string()).collect())?;
        for (b, list) in &self.backbone_schemes {
            twice(format!("backbone_schemes.{b}"), names(list))?;
        }
        if !(1..=MAX_INTRA_THREADS).contains(&self.intra_threads) {
            return Err(Error::config(
                "intra_threads",
                format!(
                    "= {}: must be in 1..={MAX_INTRA_THREADS} (each worker runs its own model instance; more intra-op threads than cores only contend)",
                    self.intra_threads
                ),
            ));
        }
        if self.seed.checked_add(self.trials as u64).is_none() {
            return Err(Error::config(
                "seed",
                format!(
                    "= {}: seed + trials ({}) must fit in 64 bits: pick a smaller seed",
                    self.seed, self.trials
                ),
            ));
        }
        self.core.validate()
    }

    /// The resolved config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the eval config serialises")
    }

    /// The schemes `backbone` runs.
    pub fn schemes_of(&self, backbone: &str) -> &[SchemeSpec] {
        self.backbone_schemes.get(backbone).unwrap_or(&self.schemes)
    }
}

/// Whether `name` is a websocket URL (`ws://...` or `wss://...`).
pub fn is_url(name: &str) -> bool {
    name.starts_with("ws://") || name.starts_with("wss://")
}

/// For a one-off run of a model backbone without a config file: replaces the toy's defaults that
/// flags did not override (runtime `native` becomes `ort`, the toy tasks become every TempoBench task
/// that each backbone's model card was trained on).
pub fn default_model_lists(cfg: &mut EvalConfig) {
    let toy = EvalConfig::default();
    if cfg.runtimes == toy.runtimes {
        cfg.runtimes = vec![EvalRuntime::Model(Runtime::Ort)];
    }
    #[cfg(feature = "mujoco")]
    if cfg.tasks == toy.tasks {
        let mut tasks: Vec<&str> = tempo_adapters::suite::all().iter().map(|t| t.id).collect();
        for b in &cfg.backbones {
            let card = cfg.model_dir(b).and_then(|d| tempo_backends::ModelCard::load(d).ok());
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
        let parse = |s: &str| s.parse::<SchemeSpec>();
        assert_eq!(parse("fixed:24").unwrap(), SchemeSpec::Fixed(Some(24)));
        assert_eq!(parse("fixed").unwrap(), SchemeSpec::Fixed(None));
        assert_eq!(parse("tempowam").unwrap(), SchemeSpec::Tempo(None));
        assert_eq!(parse("tempowam:slice").unwrap(), SchemeSpec::Tempo(Some(RateSpan::Slice)));
        assert_eq!(parse("tempowam:elapsed").unwrap(), SchemeSpec::Tempo(Some(RateSpan::Elapsed)));
        let err = parse("tempowam:steps").unwrap_err().to_string();
        assert!(err.contains("tempowam:slice"), "{err}");
        assert_eq!(parse("auto-horizon").unwrap(), SchemeSpec::AutoHorizon);
        let err = parse("fixed:0").unwrap_err().to_string();
        assert!(err.contains("tempowam:elapsed, aac or auto-horizon"), "{err}");
        assert!(parse("tempo").is_err());
    }

    #[test]
    fn names_print_as_they_parse() {
        for name in
            ["fixed", "fixed:24", "tempowam", "tempowam:slice", "tempowam:elapsed", "aac", "auto-horizon"]
        {
            assert_eq!(name.parse::<SchemeSpec>().unwrap().to_string(), name);
        }
        for name in ["native", "ort", "tch", "burn", "burn-ndarray", "burn-wgpu"] {
            assert_eq!(name.parse::<EvalRuntime>().unwrap().to_string(), name);
        }
        assert_eq!("burn-flex".parse::<EvalRuntime>().unwrap().to_string(), "burn");
        let err = "onnx".parse::<EvalRuntime>().unwrap_err().to_string();
        assert!(err.contains("pick native (the mock's) or one of"), "{err}");
        for s in <SettingName as clap::ValueEnum>::value_variants() {
            let value = clap::ValueEnum::to_possible_value(s).unwrap();
            assert_eq!(value.get_name(), s.name());
            assert_eq!(toml::Value::try_from(s).unwrap().as_str(), Some(s.name()));
        }
    }

    #[test]
    fn typed_fields_read_and_write_as_their_names() {
        let text = "runtimes = [\"native\", \"burn-ndarray\"]\nschemes = [\"fixed\", \"fixed:8\", \"tempowam:slice\", \"aac\", \"auto-horizon\"]\nsettings = [\"randomized\"]\n\n[monitors.m]\ndir = \"d\"\nsource = \"shared\"\nruntime = \"tch\"\n\n[backbone_schemes]\nm = [\"tempowam:elapsed\"]\n";
        let cfg: EvalConfig = toml::from_str(text).unwrap();
        assert_eq!(cfg.runtimes[1], EvalRuntime::Model(Runtime::Burn(tempo_backends::BurnDevice::Ndarray)));
        assert_eq!(cfg.settings, [SettingName::Randomized]);
        assert_eq!(cfg.monitors["m"].source, Some(FeatureSource::Shared));
        assert_eq!(cfg.monitors["m"].runtime, Some(Runtime::Tch));
        assert_eq!(cfg.schemes_of("m"), [SchemeSpec::Tempo(Some(RateSpan::Elapsed))]);
        let out = cfg.to_toml();
        for line in [
            "runtimes = [\"native\", \"burn-ndarray\"]\n",
            "schemes = [\"fixed\", \"fixed:8\", \"tempowam:slice\", \"aac\", \"auto-horizon\"]\n",
            "settings = [\"randomized\"]\n",
            "[monitors.m]\ndir = \"d\"\nsource = \"shared\"\nruntime = \"tch\"\n",
            "[backbone_schemes]\nm = [\"tempowam:elapsed\"]\n",
        ] {
            assert!(out.contains(line), "{line} in\n{out}");
        }
        let err = toml::from_str::<EvalConfig>("schemes = [\"fixed:0\"]\n").unwrap_err().to_string();
        assert!(err.contains("tempowam:elapsed, aac or auto-horizon"), "{err}");
        assert!(toml::from_str::<EvalConfig>("settings = [\"foggy\"]\n").is_err());
    }

    #[test]
    fn config_round_trips_and_rejects_unknown_keys() {
        let c = EvalConfig::default();
        let back: EvalConfig = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.to_toml(), c.to_toml());
        assert!(toml::from_str::<EvalConfig>("trails = 3\n").is_err());
        let empty = EvalConfig { schemes: vec![], ..EvalConfig::default() };
        assert!(empty.validate().unwrap_err().to_string().contains("`schemes` is empty"));
    }

    #[test]
    fn a_name_listed_twice_is_refused() {
        let mut c = EvalConfig {
            tasks: vec!["traverse".into(), "thread".into(), "traverse".into()],
            ..EvalConfig::default()
        };
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("`tasks`") && err.contains("lists `traverse` twice"), "{err}");
        c.tasks = vec!["traverse".into()];
        c.schemes = vec![SchemeSpec::Fixed(Some(24)), SchemeSpec::Tempo(None), SchemeSpec::Fixed(Some(24))];
        assert!(c.validate().unwrap_err().to_string().contains("lists `fixed:24` twice"));
        c.schemes = vec![SchemeSpec::Fixed(Some(24))];
        c.settings = vec![SettingName::Clean, SettingName::Clean];
        assert!(c.validate().unwrap_err().to_string().contains("lists `clean` twice"));
        c.settings = vec![SettingName::Clean];
        c.backbone_schemes.insert("mock".into(), vec![SchemeSpec::Aac, SchemeSpec::Aac]);
        assert!(c.validate().unwrap_err().to_string().contains("`backbone_schemes.mock` lists `aac` twice"));
        c.backbone_schemes.clear();
        assert!(c.validate().is_ok());
    }

    #[test]
    fn seeds_past_u64_and_unbounded_threads_are_refused() {
        let c = EvalConfig { seed: u64::MAX, ..EvalConfig::default() };
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("must fit in 64 bits"), "{err}");
        assert!(EvalConfig { seed: u64::MAX - 50, ..EvalConfig::default() }.validate().is_ok());
        let err = EvalConfig { intra_threads: 100_000, ..EvalConfig::default() }
            .validate()
            .unwrap_err()
            .to_string();
        assert!(err.contains("must be in 1..=256"), "{err}");
    }
}
