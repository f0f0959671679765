//! The evaluation config: backbones x runtimes x schemes x tasks x settings x trials.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use tempo_backends::{FeatureSource, Precision, Runtime};
use tempo_core::{AacParams, AutoHorizonParams, Config, Error, FixedConfig, RateSpan, Result, TempoConfig};

use super::grammar::CallSyntax;

/// The most intra-op threads one model instance may take.
pub const MAX_INTRA_THREADS: usize = 256;

/// The forms a scheme name takes, quoted in every refusal after the grammar.
const SCHEME_FORMS: &str = "fixed, fixed:K, tempowam, tempowam:slice, tempowam:elapsed, aac or auto-horizon, \
     e.g. fixed:24, tempowam(n_p=8, threshold=0.8), aac(move_th=5.9), auto-horizon(hold_thr=0.3)";

/// How scheme names are read, for their errors.
const SCHEME_SYNTAX: CallSyntax<'static> = CallSyntax::new("scheme", SCHEME_FORMS);

/// A scheme parameter's value, typed by its key.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Value {
    Count(usize),
    Real(f32),
    Span(RateSpan),
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            // Shortest round-trip forms: `0.80` prints `0.8`, `08` prints `8`.
            Value::Count(n) => write!(f, "{n}"),
            Value::Real(x) => write!(f, "{x}"),
            Value::Span(RateSpan::Slice) => f.write_str("slice"),
            Value::Span(RateSpan::Elapsed) => f.write_str("elapsed"),
        }
    }
}

/// Where a key's value goes in its scheme's constants, and so how the value is typed.
enum Setter<C> {
    Count(fn(&mut C, usize)),
    Real(fn(&mut C, f32)),
    Span(fn(&mut C, RateSpan)),
}

/// One key of a scheme's parameter table: `C` is the constants it overrides.
struct Key<C> {
    /// The key in the name (`n_p`).
    name: &'static str,
    /// The config field it overrides, as `validate()` names it (`tempo.n_p`).
    field: &'static str,
    /// Its valid values, listed when a key is unknown.
    range: &'static str,
    set: Setter<C>,
}

impl<C> Key<C> {
    const fn count(
        name: &'static str,
        field: &'static str,
        range: &'static str,
        set: fn(&mut C, usize),
    ) -> Self {
        Key { name, field, range, set: Setter::Count(set) }
    }

    const fn real(
        name: &'static str,
        field: &'static str,
        range: &'static str,
        set: fn(&mut C, f32),
    ) -> Self {
        Key { name, field, range, set: Setter::Real(set) }
    }

    const fn span(
        name: &'static str,
        field: &'static str,
        range: &'static str,
        set: fn(&mut C, RateSpan),
    ) -> Self {
        Key { name, field, range, set: Setter::Span(set) }
    }

    /// The typed value of `text`, or why it is not one (the range checks are `validate()`'s).
    fn read(&self, text: &str) -> std::result::Result<Value, String> {
        match self.set {
            Setter::Count(_) => {
                text.parse().map(Value::Count).map_err(|_| format!("must be a whole number ({})", self.range))
            }
            Setter::Real(_) => match text.parse::<f32>() {
                // -0 is 0, so that equal values print alike.
                Ok(x) if x.is_finite() => Ok(Value::Real(if x == 0.0 { 0.0 } else { x })),
                _ => Err(format!("must be a finite number ({})", self.range)),
            },
            Setter::Span(_) => match text {
                "slice" => Ok(Value::Span(RateSpan::Slice)),
                "elapsed" => Ok(Value::Span(RateSpan::Elapsed)),
                _ => Err(format!("must be {}", self.range)),
            },
        }
    }

    fn apply(&self, c: &mut C, value: Value) {
        match (&self.set, value) {
            (Setter::Count(set), Value::Count(v)) => set(c, v),
            (Setter::Real(set), Value::Real(v)) => set(c, v),
            (Setter::Span(set), Value::Span(v)) => set(c, v),
            _ => unreachable!("key `{}` holds a value of its own type (Key::read made it)", self.name),
        }
    }
}

// The parameter tables: one line per key, in the order names print them. A key overrides one
// field of the scheme's constants (`[core.tempo]`, `[core.aac]`, `[core.auto_horizon]`); its range
// is checked by their `validate()`, and quoted here for the refusal of an unknown key.

/// `fixed(k=K)`, printed `fixed:K`.
const FIXED_KEYS: &[Key<FixedConfig>] = &[Key::count("k", "fixed.k", ">= 1", |c, v| c.k = v)];

/// `tempowam(...)`: overrides of [`TempoConfig`].
const TEMPO_KEYS: &[Key<TempoConfig>] = &[
    Key::count("n_p", "tempo.n_p", ">= 1, below the model's horizon", |c, v| c.n_p = v),
    Key::real("threshold", "tempo.threshold", "> 0", |c, v| c.threshold = v),
    Key::real("rho_floor", "tempo.rho_floor", "in (0, 1]", |c, v| c.rho_floor = v),
    Key::span("rate_span", "tempo.rate_span", "slice or elapsed", |c, v| c.rate_span = v),
    Key::real("ema_lambda", "tempo.ema_lambda", "in [0, 1]", |c, v| c.ema_lambda = v),
    Key::real("kappa_floor", "tempo.kappa_floor", "> 0", |c, v| c.kappa_floor = v),
    Key::real("target", "tempo.delta.target", "s*, in (0, 1]", |c, v| c.delta.target = v),
    Key::real("eta", "tempo.delta.eta", ">= 0", |c, v| c.delta.eta = v),
    Key::real("delta_init", "tempo.delta.init", "in [delta_min, delta_max]", |c, v| c.delta.init = v),
    Key::real("delta_min", "tempo.delta.min", "> 0", |c, v| c.delta.min = v),
    Key::real("delta_max", "tempo.delta.max", ">= delta_min", |c, v| c.delta.max = v),
    Key::real("beta", "tempo.delta.beta", "in [0, 1]", |c, v| c.delta.beta = v),
];

/// `aac(...)`: overrides of [`AacParams`]' scalars.
const AAC_KEYS: &[Key<AacParams>] = &[
    Key::count("samples", "aac.samples", ">= 2", |c, v| c.samples = v),
    Key::real("move_th", "aac.move_th", ">= 0", |c, v| c.move_th = v),
    Key::real("gripper_threshold", "aac.gripper_threshold", "any number", |c, v| c.gripper_threshold = v),
];

/// `auto-horizon(...)`: overrides of [`AutoHorizonParams`]' scalars.
const AUTO_HORIZON_KEYS: &[Key<AutoHorizonParams>] = &[
    Key::real("hold_thr", "auto_horizon.hold_thr", ">= 0", |c, v| c.hold_thr = v),
    Key::real("max_entropy_q", "auto_horizon.max_entropy_q", "in (0, 1]", |c, v| c.max_entropy_q = v),
    Key::count("run_len", "auto_horizon.run_len", ">= 1", |c, v| c.run_len = v),
];

/// The parameters a scheme name sets, by position in its scheme's key table (`None`: the
/// config's value). Made by parsing a name; compare and print through [`SchemeSpec`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Overrides<const N: usize>([Option<Value>; N]);

/// The parameters of `tempowam(...)`.
pub type TempoOverrides = Overrides<{ TEMPO_KEYS.len() }>;
/// The parameters of `aac(...)`.
pub type AacOverrides = Overrides<{ AAC_KEYS.len() }>;
/// The parameters of `auto-horizon(...)`.
pub type AutoHorizonOverrides = Overrides<{ AUTO_HORIZON_KEYS.len() }>;

impl<const N: usize> Overrides<N> {
    /// No parameter set: every constant is the config's.
    pub const NONE: Self = Overrides([None; N]);

    /// Whether no parameter is set.
    pub fn is_empty(&self) -> bool {
        self.0.iter().all(Option::is_none)
    }

    /// Reads `args` against `keys` (`keys.len() == N`); `scheme` and `s` are for errors.
    fn read<C>(keys: &[Key<C>], scheme: &str, args: &[(String, String)], s: &str) -> Result<Self> {
        debug_assert_eq!(keys.len(), N);
        let mut p = Self::NONE;
        for (k, v) in args {
            let Some(i) = keys.iter().position(|key| key.name == k) else {
                let valid: Vec<String> =
                    keys.iter().map(|key| format!("{} ({})", key.name, key.range)).collect();
                return Err(SCHEME_SYNTAX
                    .refuse(s, format!("`{scheme}` has no key `{k}`: its keys are {}", valid.join(", "))));
            };
            let value =
                keys[i].read(v).map_err(|why| SCHEME_SYNTAX.refuse(s, format!("key `{k}` = `{v}` {why}")))?;
            p.0[i] = Some(value);
        }
        Ok(p)
    }

    /// `c` with every set parameter applied.
    fn apply<C>(&self, keys: &[Key<C>], c: &mut C) {
        for (key, value) in keys.iter().zip(self.0) {
            if let Some(v) = value {
                key.apply(c, v);
            }
        }
    }

    /// The set parameters as `(key, canonical value)`, in table order.
    fn pairs<C>(&self, keys: &[Key<C>]) -> Vec<(&'static str, String)> {
        keys.iter().zip(self.0).filter_map(|(key, v)| Some((key.name, v?.to_string()))).collect()
    }
}

impl<const N: usize> Default for Overrides<N> {
    fn default() -> Self {
        Self::NONE
    }
}

/// An execution scheme named in the config, with the constants it overrides; it reads and writes
/// as its canonical name, which is also the name its episodes carry in `results.jsonl` and the
/// tables, and by which a run folder resumes.
///
/// A name is `NAME` or `NAME(key=value, key=value, ...)` (whitespace around tokens is allowed,
/// keys are `[a-z_]+`, values numbers or bare words; see [`parse_call`](super::parse_call)):
///
/// | name | keys (each overrides the config's `[core...]` value) |
/// |---|---|
/// | `fixed`, `fixed:K`, `fixed(k=K)` | `k` (>= 1); plain `fixed` runs `[core.fixed] k` |
/// | `tempowam` | `n_p`, `threshold`, `rho_floor`, `rate_span` (`slice` / `elapsed`), `ema_lambda`, `kappa_floor`, and `delta'`'s `target` (s*), `eta`, `delta_init`, `delta_min`, `delta_max`, `beta` |
/// | `aac` | `samples`, `move_th`, `gripper_threshold` |
/// | `auto-horizon` | `hold_thr`, `max_entropy_q`, `run_len` |
///
/// `tempowam:slice` and `tempowam:elapsed` are `tempowam(rate_span=slice)` and
/// `tempowam(rate_span=elapsed)`. The canonical name lists the keys set in the table's order with
/// `, ` between them and each number in its shortest round-trip form (`tempowam(target=0.70,
/// n_p=8)` is `tempowam(n_p=8, target=0.7)`); `fixed(k=K)` prints `fixed:K`, a rate span alone
/// prints `tempowam:slice` / `tempowam:elapsed`, and a scheme without parameters its bare name.
/// So parsing a printed name gives the same spec, and equal specs print alike. Values are checked
/// when a name is parsed, applied to the default constants, and again when a plan is resolved,
/// applied to the config's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SchemeSpec {
    /// `fixed:K`, or `fixed` for `[core.fixed] k` (as `tempo demo` runs it).
    Fixed(Option<usize>),
    /// `tempowam(...)`: TempoWAM with `[core.tempo]` and these overrides.
    Tempo(TempoOverrides),
    /// `aac(...)`: AAC with `[core.aac]` and these overrides.
    Aac(AacOverrides),
    /// `auto-horizon(...)`: Auto-Horizon with `[core.auto_horizon]` and these overrides.
    AutoHorizon(AutoHorizonOverrides),
}

impl FromStr for SchemeSpec {
    type Err = Error;

    /// Parses a scheme name (see [`SchemeSpec`]); a refusal says why and quotes the grammar.
    fn from_str(s: &str) -> Result<Self> {
        let (name, args) = SCHEME_SYNTAX.parse(s)?;
        let bare = |form: &str| match args.is_empty() {
            true => Ok(()),
            false => Err(SCHEME_SYNTAX.refuse(s, format!("`{form}` takes no parameters"))),
        };
        let spec = match name.as_str() {
            "fixed" => match Overrides::<1>::read(FIXED_KEYS, "fixed", &args, s)?.0[0] {
                Some(Value::Count(k)) => SchemeSpec::Fixed(Some(k)),
                _ => SchemeSpec::Fixed(None),
            },
            "tempowam" => SchemeSpec::Tempo(Overrides::read(TEMPO_KEYS, "tempowam", &args, s)?),
            "tempowam:slice" | "tempowam:elapsed" => {
                bare(&name)?;
                let span = [("rate_span".to_string(), name["tempowam:".len()..].to_string())];
                SchemeSpec::Tempo(Overrides::read(TEMPO_KEYS, "tempowam", &span, s)?)
            }
            "aac" => SchemeSpec::Aac(Overrides::read(AAC_KEYS, "aac", &args, s)?),
            "auto-horizon" => {
                SchemeSpec::AutoHorizon(Overrides::read(AUTO_HORIZON_KEYS, "auto-horizon", &args, s)?)
            }
            _ => match name.strip_prefix("fixed:") {
                Some(k) => {
                    bare("fixed:K")?;
                    let k = k.parse().map_err(|_| {
                        SCHEME_SYNTAX.refuse(s, format!("K = `{k}` in fixed:K must be a whole number (>= 1)"))
                    })?;
                    SchemeSpec::Fixed(Some(k))
                }
                None => return Err(SCHEME_SYNTAX.refuse(s, format!("there is no scheme `{name}`"))),
            },
        };
        spec.validate(&Config::default()).map_err(|e| SCHEME_SYNTAX.refuse(s, spec.describe(&e)))?;
        Ok(spec)
    }
}

impl fmt::Display for SchemeSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (name, pairs) = match self {
            SchemeSpec::Fixed(None) => return f.write_str("fixed"),
            SchemeSpec::Fixed(Some(k)) => return write!(f, "fixed:{k}"),
            SchemeSpec::Tempo(p) => ("tempowam", p.pairs(TEMPO_KEYS)),
            SchemeSpec::Aac(p) => ("aac", p.pairs(AAC_KEYS)),
            SchemeSpec::AutoHorizon(p) => ("auto-horizon", p.pairs(AUTO_HORIZON_KEYS)),
        };
        match pairs.as_slice() {
            [] => f.write_str(name),
            // The names of old run folders.
            [("rate_span", span)] if self.is_tempo() => write!(f, "{name}:{span}"),
            _ => {
                let pairs: Vec<String> = pairs.iter().map(|(k, v)| format!("{k}={v}")).collect();
                write!(f, "{name}({})", pairs.join(", "))
            }
        }
    }
}

impl SchemeSpec {
    /// `tempowam`: TempoWAM with the config's constants.
    pub const TEMPOWAM: SchemeSpec = SchemeSpec::Tempo(Overrides::NONE);
    /// `aac`: AAC with the config's constants.
    pub const AAC: SchemeSpec = SchemeSpec::Aac(Overrides::NONE);
    /// `auto-horizon`: Auto-Horizon with the config's constants.
    pub const AUTO_HORIZON: SchemeSpec = SchemeSpec::AutoHorizon(Overrides::NONE);

    /// Whether this is TempoWAM (which needs a monitor and a delta' book).
    pub fn is_tempo(&self) -> bool {
        matches!(self, SchemeSpec::Tempo(_))
    }

    /// The parameters the name sets, as `(key, canonical value)` in the table's order (`fixed:K`
    /// gives `("k", K)`).
    pub fn overrides(&self) -> Vec<(&'static str, String)> {
        match self {
            SchemeSpec::Fixed(k) => k.iter().map(|k| ("k", k.to_string())).collect(),
            SchemeSpec::Tempo(p) => p.pairs(TEMPO_KEYS),
            SchemeSpec::Aac(p) => p.pairs(AAC_KEYS),
            SchemeSpec::AutoHorizon(p) => p.pairs(AUTO_HORIZON_KEYS),
        }
    }

    /// The TempoWAM constants this scheme runs with: `base` with every override of a `tempowam(...)`
    /// name applied (`base` itself for the other schemes).
    pub fn tempo_config(&self, base: &TempoConfig) -> TempoConfig {
        let mut tempo = base.clone();
        if let SchemeSpec::Tempo(p) = self {
            p.apply(TEMPO_KEYS, &mut tempo);
        }
        tempo
    }

    /// The AAC constants this scheme runs with: `base` with every override of an `aac(...)` name
    /// applied (`base` itself for the other schemes).
    pub fn aac_params(&self, base: &AacParams) -> AacParams {
        let mut aac = base.clone();
        if let SchemeSpec::Aac(p) = self {
            p.apply(AAC_KEYS, &mut aac);
        }
        aac
    }

    /// The Auto-Horizon constants this scheme runs with: `base` with every override of an
    /// `auto-horizon(...)` name applied (`base` itself for the other schemes).
    pub fn auto_horizon_params(&self, base: &AutoHorizonParams) -> AutoHorizonParams {
        let mut params = *base;
        if let SchemeSpec::AutoHorizon(p) = self {
            p.apply(AUTO_HORIZON_KEYS, &mut params);
        }
        params
    }

    /// Checks the constants this scheme runs with on `core` (the config's `[core]`): its overrides
    /// applied to the scheme's table, then that table's `validate()`.
    pub fn validate(&self, core: &Config) -> Result<()> {
        match self {
            SchemeSpec::Fixed(k) => FixedConfig { k: k.unwrap_or(core.fixed.k) }.validate(),
            SchemeSpec::Tempo(_) => self.tempo_config(&core.tempo).validate(),
            SchemeSpec::Aac(_) => self.aac_params(&core.aac).validate("aac"),
            SchemeSpec::AutoHorizon(_) => {
                self.auto_horizon_params(&core.auto_horizon).validate("auto_horizon")
            }
        }
    }

    /// What a [`SchemeSpec::validate`] error says, by this scheme's key where it names one:
    /// "key `n_p` (`tempo.n_p`) = 0: must be >= 1 ...".
    fn describe(&self, e: &Error) -> String {
        let Error::Config { field, reason } = e else { return e.to_string() };
        let key = match self {
            SchemeSpec::Fixed(_) => FIXED_KEYS.iter().find(|k| k.field == field).map(|k| k.name),
            SchemeSpec::Tempo(_) => TEMPO_KEYS.iter().find(|k| k.field == field).map(|k| k.name),
            SchemeSpec::Aac(_) => AAC_KEYS.iter().find(|k| k.field == field).map(|k| k.name),
            SchemeSpec::AutoHorizon(_) => AUTO_HORIZON_KEYS.iter().find(|k| k.field == field).map(|k| k.name),
        };
        match key {
            Some(key) => format!("key `{key}` (`{field}`) {reason}"),
            None => format!("`{field}` {reason}"),
        }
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
            schemes: vec![SchemeSpec::Fixed(Some(24)), SchemeSpec::Fixed(Some(12)), SchemeSpec::TEMPOWAM],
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
        self.core.validate()?;
        // Each scheme's overrides on this config's constants (its name was checked on the defaults).
        let lists = std::iter::once(("schemes".to_string(), &self.schemes))
            .chain(self.backbone_schemes.iter().map(|(b, list)| (format!("backbone_schemes.{b}"), list)));
        for (field, list) in lists {
            for spec in list {
                spec.validate(&self.core).map_err(|e| {
                    let what = spec.describe(&e);
                    Error::config(
                        field.clone(),
                        format!("lists `{spec}`, whose constants on this config's [core] are wrong: {what}: change the scheme's parameters or [core]"),
                    )
                })?;
            }
        }
        Ok(())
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

    /// The spec of a name known to parse.
    fn spec(s: &str) -> SchemeSpec {
        s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
    }

    #[test]
    fn schemes_parse_and_bad_ones_list_the_valid_names() {
        let parse = |s: &str| s.parse::<SchemeSpec>();
        assert_eq!(parse("fixed:24").unwrap(), SchemeSpec::Fixed(Some(24)));
        assert_eq!(parse("fixed(k=24)").unwrap(), SchemeSpec::Fixed(Some(24)));
        assert_eq!(parse("fixed").unwrap(), SchemeSpec::Fixed(None));
        assert_eq!(parse("tempowam").unwrap(), SchemeSpec::TEMPOWAM);
        assert_eq!(parse("tempowam:slice").unwrap(), parse("tempowam(rate_span=slice)").unwrap());
        assert_eq!(parse("tempowam:elapsed").unwrap(), parse("tempowam(rate_span=elapsed)").unwrap());
        assert_ne!(parse("tempowam:elapsed").unwrap(), SchemeSpec::TEMPOWAM);
        let err = parse("tempowam:steps").unwrap_err().to_string();
        assert!(err.contains("tempowam:slice"), "{err}");
        assert_eq!(parse("aac").unwrap(), SchemeSpec::AAC);
        assert_eq!(parse("auto-horizon").unwrap(), SchemeSpec::AUTO_HORIZON);
        let err = parse("fixed:0").unwrap_err().to_string();
        assert!(err.contains("tempowam:elapsed, aac or auto-horizon"), "{err}");
        assert!(parse("tempo").is_err());
    }

    #[test]
    fn parameterised_names_print_canonically_and_round_trip() {
        let cases = [
            ("fixed", "fixed"),
            ("fixed:24", "fixed:24"),
            ("fixed:024", "fixed:24"),
            ("fixed(k=24)", "fixed:24"),
            (" fixed ( k = 8 ) ", "fixed:8"),
            ("tempowam", "tempowam"),
            ("  tempowam\t", "tempowam"),
            ("tempowam:slice", "tempowam:slice"),
            ("tempowam(rate_span=slice)", "tempowam:slice"),
            ("tempowam:elapsed", "tempowam:elapsed"),
            ("tempowam(threshold=0.8, n_p=8)", "tempowam(n_p=8, threshold=0.8)"),
            ("tempowam(n_p=8,threshold=0.80)", "tempowam(n_p=8, threshold=0.8)"),
            (" tempowam ( threshold = .8 , n_p = 08 ) ", "tempowam(n_p=8, threshold=0.8)"),
            ("tempowam(threshold=8e-1,n_p=8)", "tempowam(n_p=8, threshold=0.8)"),
            ("tempowam(rate_span=slice, threshold=1)", "tempowam(threshold=1, rate_span=slice)"),
            ("tempowam(target=0.7, n_p=8)", "tempowam(n_p=8, target=0.7)"),
            ("tempowam(eta=-0)", "tempowam(eta=0)"),
            (
                "tempowam(beta=0.5, delta_max=0.9, delta_min=0.5, delta_init=0.6, eta=0.1, target=0.9, \
                 kappa_floor=0.1, ema_lambda=0.25, rate_span=elapsed, rho_floor=0.3, threshold=1.25, n_p=4)",
                "tempowam(n_p=4, threshold=1.25, rho_floor=0.3, rate_span=elapsed, ema_lambda=0.25, \
                 kappa_floor=0.1, target=0.9, eta=0.1, delta_init=0.6, delta_min=0.5, delta_max=0.9, beta=0.5)",
            ),
            ("aac", "aac"),
            ("aac(move_th=5.9)", "aac(move_th=5.9)"),
            (
                "aac(move_th=5.90, samples=8, gripper_threshold=0.5)",
                "aac(samples=8, move_th=5.9, gripper_threshold=0.5)",
            ),
            ("auto-horizon", "auto-horizon"),
            (
                "auto-horizon(max_entropy_q=0.95,hold_thr=0.3)",
                "auto-horizon(hold_thr=0.3, max_entropy_q=0.95)",
            ),
            ("auto-horizon(run_len=2)", "auto-horizon(run_len=2)"),
        ];
        for (name, canonical) in cases {
            let parsed = spec(name);
            assert_eq!(parsed.to_string(), canonical, "{name}");
            assert_eq!(spec(canonical), parsed, "{name}: parse(display) is the spec");
            assert_eq!(spec(canonical).to_string(), canonical, "{name}: display(parse) is the name");
        }
        // Distinct values stay distinct, and equal specs print alike.
        assert_ne!(spec("tempowam(threshold=0.8)"), spec("tempowam(threshold=0.80001)"));
        assert_ne!(
            spec("tempowam(threshold=1)"),
            SchemeSpec::TEMPOWAM,
            "an override is kept even at the default"
        );
        let x = spec("tempowam(threshold=0.1)");
        assert_eq!(spec(&x.to_string()), x);
        assert_eq!(
            spec("tempowam(n_p=8, target=0.7)").overrides(),
            [("n_p", "8".to_string()), ("target", "0.7".to_string())]
        );
        assert_eq!(spec("fixed:3").overrides(), [("k", "3".to_string())]);
        assert!(SchemeSpec::TEMPOWAM.overrides().is_empty());
    }

    #[test]
    fn every_refusal_names_the_problem_and_quotes_the_grammar() {
        let grammar = "use NAME or NAME(key=value, ...): fixed, fixed:K, tempowam, tempowam:slice, \
                       tempowam:elapsed, aac or auto-horizon, e.g. fixed:24, tempowam(n_p=8, threshold=0.8), \
                       aac(move_th=5.9), auto-horizon(hold_thr=0.3)";
        let cases = [
            ("tempo", "there is no scheme `tempo`"),
            ("fixed:", "K = `` in fixed:K must be a whole number"),
            ("fixed:x", "K = `x` in fixed:K must be a whole number"),
            ("fixed:0", "key `k` (`fixed.k`) = 0: must be >= 1"),
            ("fixed(k=0)", "key `k` (`fixed.k`) = 0: must be >= 1"),
            ("fixed:8(k=8)", "`fixed:K` takes no parameters"),
            ("tempowam:slice(n_p=8)", "`tempowam:slice` takes no parameters"),
            ("tempowam(n_p=0)", "key `n_p` (`tempo.n_p`) = 0: must be >= 1"),
            ("tempowam(n_p=-1)", "key `n_p` = `-1` must be a whole number (>= 1, below the model's horizon)"),
            ("tempowam(n_p=8.5)", "key `n_p` = `8.5` must be a whole number"),
            (
                "tempowam(threshold=-1)",
                "key `threshold` (`tempo.threshold`) = -1: must be positive and finite",
            ),
            ("tempowam(threshold=inf)", "key `threshold` = `inf` must be a finite number (> 0)"),
            ("tempowam(threshold=nan)", "key `threshold` = `nan` must be a finite number"),
            ("tempowam(threshold=1e40)", "must be a finite number"),
            ("tempowam(rho_floor=1.5)", "key `rho_floor` (`tempo.rho_floor`) = 1.5: must be in (0, 1]"),
            ("tempowam(rate_span=steps)", "key `rate_span` = `steps` must be slice or elapsed"),
            ("tempowam(target=0)", "key `target` (`tempo.delta.target`) = 0: must be in (0, 1]"),
            (
                "tempowam(delta_init=0.3)",
                "key `delta_init` (`tempo.delta.init`) = 0.3: must be in [min, max]",
            ),
            (
                "tempowam(delta_min=0.9)",
                "key `delta_init` (`tempo.delta.init`) = 0.8: must be in [min, max] = [0.9, 1]",
            ),
            ("aac(samples=1)", "key `samples` (`aac.samples`) = 1: AAC needs at least 2 samples"),
            ("aac(move_th=-2)", "key `move_th` (`aac.move_th`) = -2: must be finite and >= 0"),
            ("auto-horizon(max_entropy_q=0)", "key `max_entropy_q` (`auto_horizon.max_entropy_q`) = 0"),
            ("auto-horizon(run_len=0)", "key `run_len` (`auto_horizon.run_len`) = 0: must be >= 1"),
            ("tempowam(n_p=8, n_p=9)", "key `n_p` is given twice"),
            ("tempowam(n_p=8", "unbalanced parentheses: `(` is never closed"),
            ("tempowam(n_p=8))", "unbalanced parentheses: a `)` too many"),
            ("tempowam n_p=8", "`n_p=8` follows `tempowam`"),
            ("tempowam(n_p=)", "key `n_p` has an empty value"),
            ("tempowam(n_p=8) aac", "`aac` follows the closing `)`"),
        ];
        for (name, want) in cases {
            let err = name.parse::<SchemeSpec>().unwrap_err();
            let msg = err.to_string();
            assert!(matches!(err, Error::Config { ref field, .. } if field == "scheme"), "{name}: {msg}");
            assert!(msg.contains(&format!("`scheme` is `{name}`: ")), "{name}: {msg}");
            assert!(msg.contains(want), "{name}: {msg}");
            assert!(msg.contains(grammar), "{name}: {msg}");
        }
        // An unknown key lists the scheme's keys with their ranges.
        let unknown = [
            ("fixed(n=3)", "`fixed` has no key `n`: its keys are k (>= 1)"),
            (
                "tempowam(np=8)",
                "`tempowam` has no key `np`: its keys are n_p (>= 1, below the model's horizon), threshold (> 0), \
                 rho_floor (in (0, 1]), rate_span (slice or elapsed), ema_lambda (in [0, 1]), kappa_floor (> 0), \
                 target (s*, in (0, 1]), eta (>= 0), delta_init (in [delta_min, delta_max]), delta_min (> 0), \
                 delta_max (>= delta_min), beta (in [0, 1])",
            ),
            (
                "aac(threshold=1)",
                "`aac` has no key `threshold`: its keys are samples (>= 2), move_th (>= 0), gripper_threshold (any number)",
            ),
            (
                "auto-horizon(hold=1)",
                "`auto-horizon` has no key `hold`: its keys are hold_thr (>= 0), max_entropy_q (in (0, 1]), run_len (>= 1)",
            ),
        ];
        for (name, want) in unknown {
            let msg = name.parse::<SchemeSpec>().unwrap_err().to_string();
            assert!(msg.contains(want) && msg.contains(grammar), "{name}: {msg}");
        }
    }

    #[test]
    fn overrides_resolve_into_the_scheme_s_constants() {
        let mut base = Config::default();
        base.tempo.n_p = 6;
        base.tempo.rho_floor = 0.25;
        let tempo = spec(
            "tempowam(n_p=8, threshold=0.8, rate_span=slice, ema_lambda=0.25, kappa_floor=0.1, \
             target=0.7, eta=0.1, delta_init=0.6, delta_min=0.5, delta_max=0.9, beta=0.5)",
        );
        let c = tempo.tempo_config(&base.tempo);
        assert_eq!(
            c,
            TempoConfig {
                n_p: 8,
                threshold: 0.8,
                rho_floor: 0.25,
                rate_span: RateSpan::Slice,
                ema_lambda: 0.25,
                kappa_floor: 0.1,
                delta: tempo_core::DeltaParams {
                    init: 0.6,
                    target: 0.7,
                    eta: 0.1,
                    min: 0.5,
                    max: 0.9,
                    beta: 0.5
                },
                ..base.tempo.clone()
            }
        );
        assert_eq!(spec("tempowam(rho_floor=0.5)").tempo_config(&base.tempo).rho_floor, 0.5);
        assert_eq!(SchemeSpec::TEMPOWAM.tempo_config(&base.tempo), base.tempo);
        assert_eq!(spec("tempowam:slice").tempo_config(&base.tempo).rate_span, RateSpan::Slice);
        assert_eq!(spec("aac(samples=8)").tempo_config(&base.tempo), base.tempo);

        let aac = spec("aac(samples=8, move_th=5.9, gripper_threshold=0.5)").aac_params(&base.aac);
        assert_eq!(aac, AacParams { samples: 8, move_th: 5.9, gripper_threshold: 0.5, ..base.aac.clone() });
        assert_eq!(SchemeSpec::AAC.aac_params(&base.aac), base.aac);
        assert_eq!(SchemeSpec::TEMPOWAM.aac_params(&base.aac), base.aac);

        let ah = spec("auto-horizon(hold_thr=0.2, max_entropy_q=0.95, run_len=2)")
            .auto_horizon_params(&base.auto_horizon);
        assert_eq!(
            ah,
            AutoHorizonParams { hold_thr: 0.2, max_entropy_q: 0.95, run_len: 2, ..base.auto_horizon }
        );
        assert_eq!(SchemeSpec::AUTO_HORIZON.auto_horizon_params(&base.auto_horizon), base.auto_horizon);
    }

    #[test]
    fn overrides_are_checked_again_on_the_config_s_constants() {
        let mut c = EvalConfig {
            schemes: vec![spec("fixed:24"), spec("tempowam(delta_init=0.5)")],
            ..EvalConfig::default()
        };
        assert!(c.validate().is_ok());
        c.core.tempo.delta.min = 0.6;
        c.core.tempo.delta.init = 0.7;
        let err = c.validate().unwrap_err().to_string();
        assert!(
            err.contains("`schemes` lists `tempowam(delta_init=0.5)`, whose constants on this config's [core] are wrong: key `delta_init` (`tempo.delta.init`) = 0.5: must be in [min, max] = [0.6, 1]"),
            "{err}"
        );
        c.schemes = vec![spec("fixed:24")];
        c.backbone_schemes.insert("mock".into(), vec![spec("tempowam(delta_init=0.5)")]);
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("`backbone_schemes.mock` lists `tempowam(delta_init=0.5)`"), "{err}");
        c.backbone_schemes.clear();
        // A scheme made in code (not parsed) is checked too.
        c.schemes = vec![SchemeSpec::Fixed(Some(0))];
        assert!(c.validate().unwrap_err().to_string().contains("key `k` (`fixed.k`) = 0"));
    }

    #[test]
    fn toml_takes_parameterised_names_and_writes_them_canonically() {
        let text = "schemes = [\"fixed:24\", \"tempowam(target=0.7, n_p=8)\", \"aac( move_th = 5.90 )\"]\n\n[backbone_schemes]\nm = [\"auto-horizon(hold_thr=0.25)\"]\n";
        let cfg: EvalConfig = toml::from_str(text).unwrap();
        assert_eq!(
            cfg.schemes,
            [SchemeSpec::Fixed(Some(24)), spec("tempowam(n_p=8, target=0.7)"), spec("aac(move_th=5.9)")]
        );
        let out = cfg.to_toml();
        assert!(
            out.contains("schemes = [\"fixed:24\", \"tempowam(n_p=8, target=0.7)\", \"aac(move_th=5.9)\"]\n"),
            "{out}"
        );
        assert!(out.contains("m = [\"auto-horizon(hold_thr=0.25)\"]"), "{out}");
        assert_eq!(toml::from_str::<EvalConfig>(&out).unwrap(), cfg);
        let err = toml::from_str::<EvalConfig>("schemes = [\"tempowam(np=8)\"]\n").unwrap_err().to_string();
        assert!(err.contains("`tempowam` has no key `np`: its keys are n_p"), "{err}");
        // Two spellings of one scheme are one name, listed twice.
        let twice = "schemes = [\"tempowam(n_p=8, threshold=0.8)\", \"tempowam( threshold=0.80,n_p=8 )\"]\n";
        let err = toml::from_str::<EvalConfig>(twice).unwrap().validate().unwrap_err().to_string();
        assert!(err.contains("lists `tempowam(n_p=8, threshold=0.8)` twice"), "{err}");
    }

    proptest::proptest! {
        /// Any text is refused or parsed (never a panic); what parses prints a name that parses
        /// to it again and prints alike.
        #[test]
        fn any_text_parses_to_a_canonical_name_or_is_refused(
            s in "[ a-z_:(),=.0-9e+-]{0,40}",
            name in "(tempowam|aac|auto-horizon)",
            args in proptest::collection::vec(
                (
                    proptest::sample::select(
                        TEMPO_KEYS.iter().map(|k| k.name)
                            .chain(AAC_KEYS.iter().map(|k| k.name))
                            .chain(AUTO_HORIZON_KEYS.iter().map(|k| k.name))
                            .chain(["k", "bogus"])
                            .collect::<Vec<_>>(),
                    ),
                    "-?[0-9]{0,2}(\\.[0-9]{0,4})?(e-?[0-9])?|slice|elapsed",
                ),
                0..5,
            ),
        ) {
            let call = format!("{name}({})", args.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(" ,"));
            for text in [s, call] {
                if let Ok(spec) = text.parse::<SchemeSpec>() {
                    let canonical = spec.to_string();
                    let again: SchemeSpec = canonical.parse().unwrap();
                    proptest::prop_assert_eq!(again, spec, "{} -> {}", text, canonical);
                    proptest::prop_assert_eq!(again.to_string(), canonical);
                }
            }
        }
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
        assert_eq!(cfg.schemes_of("m"), [spec("tempowam(rate_span=elapsed)")]);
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
        c.schemes = vec![SchemeSpec::Fixed(Some(24)), SchemeSpec::TEMPOWAM, SchemeSpec::Fixed(Some(24))];
        assert!(c.validate().unwrap_err().to_string().contains("lists `fixed:24` twice"));
        c.schemes = vec![SchemeSpec::Fixed(Some(24))];
        c.settings = vec![SettingName::Clean, SettingName::Clean];
        assert!(c.validate().unwrap_err().to_string().contains("lists `clean` twice"));
        c.settings = vec![SettingName::Clean];
        c.backbone_schemes.insert("mock".into(), vec![SchemeSpec::AAC, SchemeSpec::AAC]);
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
