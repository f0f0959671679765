//! Property tests of the executor: chunk bookkeeping, decision slices, one call per chunk and the
//! step limit, under TempoWAM and fixed-k, with a scripted model whose chunks vary in length and a
//! scripted environment that may end at any step. Plus the TOML round trip of arbitrary valid configs.

use proptest::collection::vec;
use proptest::num::f32 as f32s;
use proptest::option;
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use tempo_core::{
    ActionChunk, ChunkEnd, ChunkOutput, Config, Decision, DeltaParams, EnvSpec, Environment, Error,
    ExecutionScheme, Executor, ExecutorConfig, FixedConfig, FixedScheme, InferRequest, KappaTable, ModelSpec,
    Observation, Result, SharedDeltaBook, Stage, StepOutcome, TaskInfo, TempoConfig, WorldActionModel,
    fn_monitor,
};

const ACTION_DIM: usize = 2;
const T_BAR: f32 = 40.0;

/// A model whose chunk horizons follow a script (cycled). Action `i` of call `c` is `[c, i]`, so the
/// environment can tell exactly which actions ran.
struct ScriptedModel {
    spec: ModelSpec,
    horizons: Vec<usize>,
    infers: usize,
}

impl ScriptedModel {
    fn new(spec_horizon: usize, horizons: Vec<usize>) -> Self {
        ScriptedModel {
            spec: ModelSpec::new("scripted", ACTION_DIM, spec_horizon, spec_horizon),
            horizons,
            infers: 0,
        }
    }
}

impl WorldActionModel for ScriptedModel {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn infer(&mut self, _req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let call = self.infers;
        let h = self.horizons[call % self.horizons.len()];
        self.infers += 1;
        let data = (0..h).flat_map(|i| [call as f32, i as f32]).collect();
        Ok(ChunkOutput::new(ActionChunk::new(data, h, ACTION_DIM)?))
    }
}

/// An environment that counts its steps, records the `(call, index)` of every action it is given
/// and optionally ends (`done`, with success or failure) at a chosen step. Stepping after the end is
/// an error, so an executor that does so fails the property.
struct ScriptedEnv {
    spec: EnvSpec,
    obs: Observation,
    /// `(step, success)`: the `step`-th step (1-based) ends the episode.
    end_at: Option<(usize, bool)>,
    steps: usize,
    ended: bool,
    seen: Vec<(usize, usize)>,
}

impl ScriptedEnv {
    fn new(max_steps: usize, end_at: Option<(usize, bool)>) -> Self {
        let task = TaskInfo::new("scripted", "follow the script", "clean", T_BAR);
        ScriptedEnv {
            spec: EnvSpec::new(task, 1, ACTION_DIM, max_steps),
            obs: Observation::new(vec![0.0], "scripted", "follow the script"),
            end_at,
            steps: 0,
            ended: false,
            seen: Vec::new(),
        }
    }
}

impl Environment for ScriptedEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, _seed: u64) -> Result<()> {
        self.steps = 0;
        self.ended = false;
        self.seen.clear();
        self.obs.step = 0;
        Ok(())
    }

    fn observation(&self) -> &Observation {
        &self.obs
    }

    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        if self.ended {
            return Err(Error::config("scripted env", "stepped after the episode ended"));
        }
        if action.len() != ACTION_DIM {
            return Err(Error::Shape {
                what: "scripted env action".into(),
                expected: ACTION_DIM,
                got: action.len(),
                hint: "actions are [call, index]",
            });
        }
        self.seen.push((action[0] as usize, action[1] as usize));
        self.steps += 1;
        self.obs.step = self.steps;
        let (done, success) = match self.end_at {
            Some((at, success)) if at == self.steps => (true, success),
            _ => (false, false),
        };
        self.ended = done;
        Ok(StepOutcome { reward: 0.0, done, success, stage: Stage::easy("scripted") })
    }
}

/// One scripted episode.
#[derive(Debug, Clone)]
struct Case {
    /// The model spec's horizon `H`.
    spec_horizon: usize,
    /// Horizon of each chunk, cycled; each in `1..=H`.
    horizons: Vec<usize>,
    end_at: Option<(usize, bool)>,
    /// The step limit.
    limit: usize,
    /// Set the limit with `Executor::builder(..).max_steps` (else it is the environment's).
    override_limit: bool,
}

fn case() -> impl Strategy<Value = Case> {
    (2usize..=12).prop_flat_map(|h| {
        (vec(1..=h, 1..8), option::of((1usize..60, any::<bool>())), 1usize..80, any::<bool>()).prop_map(
            move |(horizons, end_at, limit, override_limit)| Case {
                spec_horizon: h,
                horizons,
                end_at,
                limit,
                override_limit,
            },
        )
    })
}

#[derive(Debug, Clone, Copy)]
enum Mode {
    Tempo { n_p: usize },
    Fixed { k: usize },
}

/// Runs `case` under `scheme` and checks every property of the report against `mode`.
fn run_and_check(case: &Case, scheme: impl ExecutionScheme, mode: Mode) -> Result<(), TestCaseError> {
    let model = ScriptedModel::new(case.spec_horizon, case.horizons.clone());
    let env_limit = if case.override_limit { 10_000 } else { case.limit };
    let mut env = ScriptedEnv::new(env_limit, case.end_at);
    let mut builder = Executor::builder(model).scheme(scheme);
    if case.override_limit {
        builder = builder.max_steps(case.limit);
    }
    let mut exec = builder.build().map_err(|e| TestCaseError::fail(e.to_string()))?;
    let report = exec.run_episode(&mut env, 3).map_err(|e| TestCaseError::fail(e.to_string()))?;

    // One call per chunk, counted by the report and by the model.
    prop_assert_eq!(report.calls, report.chunks.len());
    prop_assert_eq!(report.calls, exec.model().infers);

    // The step limit, and the steps every count agrees on.
    let m = case.limit;
    prop_assert!(report.steps <= m, "steps {} > limit {}", report.steps, m);
    prop_assert_eq!(report.chunks.iter().map(|c| c.executed).sum::<usize>(), report.steps);
    prop_assert_eq!(env.steps, report.steps);
    match case.end_at {
        Some((at, success)) if at <= m => {
            prop_assert_eq!(report.steps, at);
            prop_assert_eq!(report.success, success);
        }
        _ => {
            prop_assert_eq!(report.steps, m);
            prop_assert!(!report.success);
        }
    }

    // The environment saw exactly the executed prefix of every chunk, in order.
    let expected: Vec<(usize, usize)> =
        report.chunks.iter().flat_map(|c| (0..c.executed).map(move |i| (c.call, i))).collect();
    prop_assert_eq!(&env.seen, &expected);

    let mut decisions = report.decisions.iter().peekable();
    let (mut u, mut t) = (0, 0);
    let last = report.chunks.len() - 1;
    for (idx, c) in report.chunks.iter().enumerate() {
        let h = c.horizon;
        prop_assert_eq!(c.call, idx);
        prop_assert_eq!(c.u, u);
        prop_assert_eq!(h, case.horizons[idx % case.horizons.len()]);
        prop_assert!(c.executed <= h, "chunk {}: executed {} of {}", idx, c.executed, h);
        prop_assert!(c.executed >= 1, "chunk {} executed nothing", idx);
        let ended = c.end == ChunkEnd::EpisodeEnd;
        prop_assert_eq!(ended, idx == last, "only the last chunk ends the episode");
        u += c.executed;

        match mode {
            Mode::Fixed { k } => {
                prop_assert_eq!(c.prefix, k.min(h));
                if ended {
                    prop_assert!(c.executed <= k.min(h));
                } else {
                    prop_assert_eq!(c.executed, k.min(h));
                    prop_assert_eq!(c.end, ChunkEnd::Exhausted);
                }
            }
            Mode::Tempo { n_p } => {
                prop_assert_eq!(c.prefix, n_p.min(h));
                if !ended {
                    prop_assert!(c.executed >= n_p.min(h), "chunk {}: {} < n_p {}", idx, c.executed, n_p);
                }
                // Rebuild the slices: after the prefix, n_t = min(n_p, left) until a replan.
                let mut so_far = c.prefix;
                let mut last_decision = None;
                while let Some(d) = decisions.next_if(|d| d.call == c.call) {
                    prop_assert!(last_decision != Some(Decision::Replan), "a decision after a replan");
                    prop_assert!(so_far < h, "a decision with nothing left in the chunk");
                    prop_assert_eq!(d.n_t, n_p.min(h - so_far));
                    prop_assert_eq!(d.u, c.u + so_far);
                    prop_assert_eq!(d.t, t);
                    t += 1;
                    if d.decision == Decision::Continue {
                        so_far += d.n_t;
                    }
                    last_decision = Some(d.decision);
                }
                match c.end {
                    ChunkEnd::Exhausted => {
                        prop_assert_eq!(c.executed, h);
                        prop_assert_eq!(so_far, h);
                    }
                    ChunkEnd::Replan => {
                        prop_assert_eq!(last_decision, Some(Decision::Replan));
                        prop_assert_eq!(c.executed, so_far);
                    }
                    _ => {
                        prop_assert!(c.executed <= so_far);
                        prop_assert!(last_decision != Some(Decision::Replan));
                    }
                }
            }
        }
    }
    prop_assert!(decisions.next().is_none(), "decisions of no chunk");
    if matches!(mode, Mode::Fixed { .. }) {
        prop_assert!(report.decisions.is_empty());
    }
    Ok(())
}

/// A TempoWAM scheme whose monitor replays `values` (cycled).
fn tempo_scheme(n_p: usize, values: Vec<f32>) -> tempo_core::TempoScheme {
    let mut i = 0;
    let monitor = fn_monitor(move |_q| {
        let v = values[i % values.len()];
        i += 1;
        Ok(v)
    });
    let cfg = TempoConfig { n_p, ..TempoConfig::default() };
    cfg.build(monitor, KappaTable::default(), SharedDeltaBook::in_memory()).expect("valid tempo config")
}

// --- Config round trip -----------------------------------------------------------------------

/// Counts >= 1, small and huge (past `i64::MAX` too).
fn count() -> impl Strategy<Value = usize> {
    prop_oneof![Just(1usize), Just(i64::MAX as usize), Just(usize::MAX), 1usize..1000, 1..=usize::MAX]
}

/// Positive finite floats across the whole exponent range, subnormals included.
fn positive() -> impl Strategy<Value = f32> {
    prop_oneof![Just(f32::MAX), Just(1.0), f32s::POSITIVE | f32s::NORMAL | f32s::SUBNORMAL]
}

/// Positive normal floats (the delta bounds and target must be at least `f32::MIN_POSITIVE`).
fn positive_normal() -> impl Strategy<Value = f32> {
    prop_oneof![Just(f32::MIN_POSITIVE), Just(1.0), Just(f32::MAX), f32s::POSITIVE | f32s::NORMAL]
}

/// (0, 1]: positives folded into the unit interval.
fn unit_open(p: impl Strategy<Value = f32>) -> impl Strategy<Value = f32> {
    prop_oneof![Just(1.0), p.prop_map(|v| if v > 1.0 { 1.0 / v } else { v })]
}

/// [0, 1].
fn unit_closed() -> impl Strategy<Value = f32> {
    prop_oneof![Just(0.0), Just(1.0), 0.0f32..=1.0, unit_open(positive())]
}

fn config() -> impl Strategy<Value = Config> {
    let delta = (
        [positive_normal(), positive_normal(), positive_normal()],
        unit_open(positive_normal()).prop_filter("a normal target", |v| *v >= f32::MIN_POSITIVE),
        prop_oneof![Just(0.0f32), positive()],
        unit_closed(),
    )
        .prop_map(|(mut bounds, target, eta, beta)| {
            bounds.sort_by(f32::total_cmp);
            let [min, init, max] = bounds;
            DeltaParams { init, target, eta, min, max, beta }
        });
    (
        count(),
        positive(),
        unit_open(positive()),
        unit_closed(),
        positive(),
        delta,
        count(),
        option::of(count()),
    )
        .prop_map(|(n_p, threshold, rho_floor, ema_lambda, kappa_floor, delta, k, max_steps)| Config {
            executor: ExecutorConfig { max_steps },
            fixed: FixedConfig { k },
            tempo: TempoConfig {
                n_p,
                threshold,
                rho_floor,
                ema_lambda,
                kappa_floor,
                delta,
                ..TempoConfig::default()
            },
            ..Config::default()
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn tempo_episodes_keep_their_books(
        (case, n_p, values) in case().prop_flat_map(|c| {
            let h = c.spec_horizon;
            (Just(c), 1..h, vec(0.0f32..=1.0, 1..16))
        })
    ) {
        run_and_check(&case, tempo_scheme(n_p, values), Mode::Tempo { n_p })?;
    }

    #[test]
    fn fixed_k_episodes_keep_their_books(
        (case, k) in case().prop_flat_map(|c| {
            let h = c.spec_horizon;
            (Just(c), 1..=h)
        })
    ) {
        run_and_check(&case, FixedScheme::new(k), Mode::Fixed { k })?;
    }

    #[test]
    fn config_round_trips_through_toml(c in config()) {
        prop_assert!(c.validate().is_ok(), "generated an invalid config: {:?}", c.validate());
        let text = c.to_toml();
        let back = Config::from_toml(&text, "x").map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        prop_assert_eq!(back, c);
    }
}

/// A hand-checked TempoWAM episode: short chunks (shorter than `n_p` and than `H`), a continue and a
/// replan, ending at the step limit.
#[test]
fn tempo_hand_checked_episode() {
    // H = 8, n_p = 3; chunks of 8, 2, 5 actions; T_bar = 40, kappa = 1, delta' = 0.8, limit 10.
    // Chunk 0: prefix 3; decision at u = 3, n_t = 3, v = 0.9: r~ = 0.3 / (1 / 37) = 11.1,
    //          r = 11.1 / 0.8 >= 1 -> continue; u = 6.
    //          decision at u = 6, n_t = 2, v = 0.9: no progress -> replan.
    // Chunk 1: 2 actions < n_p: the whole chunk runs, no decision; u = 8.
    // Chunk 2: prefix 3; the limit (10) stops it after 2.
    let model = ScriptedModel::new(8, vec![8, 2, 5]);
    let mut env = ScriptedEnv::new(10, None);
    let scheme = tempo_scheme(3, vec![0.9, 0.9]);
    let mut exec = Executor::builder(model).scheme(scheme).build().expect("valid executor");
    let report = exec.run_episode(&mut env, 1).expect("the episode runs");
    let summary: Vec<_> = report.chunks.iter().map(|c| (c.horizon, c.prefix, c.executed, c.end)).collect();
    assert_eq!(
        summary,
        [(8, 3, 6, ChunkEnd::Replan), (2, 2, 2, ChunkEnd::Exhausted), (5, 3, 2, ChunkEnd::EpisodeEnd)]
    );
    let decisions: Vec<_> = report.decisions.iter().map(|d| (d.call, d.u, d.n_t, d.decision)).collect();
    assert_eq!(decisions, [(0, 3, 3, Decision::Continue), (0, 6, 2, Decision::Replan)]);
    assert_eq!((report.steps, report.calls, env.steps), (10, 3, 10));
}
