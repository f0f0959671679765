//! Bad input never panics: each case is a typed [`Error`] whose message says what to do.

use std::path::{Path, PathBuf};

use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{
    ActionChunk, ChunkContext, ChunkOutput, ChunkPlan, Config, DeltaBook, Environment, Error,
    ExecutionScheme, Executor, FixedScheme, InferRequest, KappaTable, ModelSpec, Result, SchemeNeeds,
    SharedDeltaBook, TempoConfig, TempoScheme, WorldActionModel, fn_monitor,
};

/// A model whose outputs come from a closure of the call index; it counts its calls.
struct FnModel<F> {
    spec: ModelSpec,
    make: F,
    calls: usize,
}

fn fn_model<F>(spec: ModelSpec, make: F) -> FnModel<F>
where
    F: FnMut(usize) -> Result<ChunkOutput> + Send,
{
    FnModel { spec, make, calls: 0 }
}

impl<F> WorldActionModel for FnModel<F>
where
    F: FnMut(usize) -> Result<ChunkOutput> + Send,
{
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn infer(&mut self, _req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let call = self.calls;
        self.calls += 1;
        (self.make)(call)
    }
}

/// `horizon` zero actions of `dim` values.
fn zeros(horizon: usize, dim: usize) -> Result<ChunkOutput> {
    Ok(ChunkOutput::new(ActionChunk::new(vec![0.0; horizon * dim], horizon, dim)?))
}

fn toy() -> ToyEnv {
    ToyEnv::new(ToyTask::Traverse, "clean")
}

/// A TempoWAM scheme (paper defaults) with `monitor` and an in-memory `delta'`.
fn tempo(monitor: impl tempo_core::ProgressMonitor + 'static) -> TempoScheme {
    TempoConfig::default()
        .build(monitor, KappaTable::default(), SharedDeltaBook::in_memory())
        .expect("the default tempo config is valid")
}

/// [`tempo`] with `on_monitor_error = fail`: a monitor failure stops the episode with its error.
fn strict_tempo(monitor: impl tempo_core::ProgressMonitor + 'static) -> TempoScheme {
    let cfg = TempoConfig { on_monitor_error: tempo_core::OnMonitorError::Fail, ..TempoConfig::default() };
    cfg.build(monitor, KappaTable::default(), SharedDeltaBook::in_memory()).expect("valid")
}

/// Runs one episode and returns its error.
fn episode_error<M: WorldActionModel, S: ExecutionScheme>(model: M, scheme: S, env: &mut ToyEnv) -> Error {
    let mut exec = Executor::builder(model).scheme(scheme).build().expect("the executor builds");
    exec.run_episode(env, 11).expect_err("the episode fails")
}

/// A folder under the system temp dir, removed on drop.
struct Scratch(tempfile::TempDir);

impl Scratch {
    fn new(test: &str) -> Self {
        Scratch(
            tempfile::Builder::new()
                .prefix(&format!("tempowam-bad-input-{test}-"))
                .tempdir()
                .expect("a scratch folder"),
        )
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).expect("the file is readable")
}

#[test]
fn model_returning_the_wrong_action_dim_is_a_shape_error() {
    let mut env = toy();
    let model = fn_model(ModelSpec::new("liar", 2, 8, 6), |_| zeros(8, 3));
    let err = episode_error(model, FixedScheme::new(6), &mut env);
    assert!(matches!(err, Error::Shape { expected: 2, got: 3, .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("liar") && msg.contains("must return actions of the dimension its spec"), "{msg}");
    assert_eq!(env.observation().step, 0, "nothing ran");
}

#[test]
fn non_finite_chunks_are_rejected() {
    for (data, index) in [
        (vec![0.0, f32::NAN, 0.0, 0.0], 1),
        (vec![f32::INFINITY, 0.0, 0.0, 0.0], 0),
        (vec![0.0, 0.0, 0.0, f32::NEG_INFINITY], 3),
    ] {
        let err = ActionChunk::new(data, 2, 2).unwrap_err();
        assert!(matches!(err, Error::NonFinite { index: i, .. } if i == index), "{err:?}");
        let msg = err.to_string();
        assert!(msg.contains("action chunk") && msg.contains("check the model's normalisation"), "{msg}");
    }
}

#[test]
fn a_model_failing_on_non_finite_actions_fails_the_episode() {
    let mut env = toy();
    let model = fn_model(ModelSpec::new("nan", 2, 8, 6), |call| {
        let mut data = vec![0.0; 16];
        if call == 1 {
            data[5] = f32::NAN;
        }
        Ok(ChunkOutput::new(ActionChunk::new(data, 8, 2)?))
    });
    let err = episode_error(model, FixedScheme::new(6), &mut env);
    assert!(matches!(err, Error::NonFinite { index: 5, .. }), "{err:?}");
    assert!(err.to_string().contains("check the model's normalisation"), "{err}");
    assert_eq!(env.observation().step, 6, "only the first chunk ran");
}

#[test]
fn non_finite_features_fail_the_episode() {
    let mut env = toy();
    let model = fn_model(ModelSpec::new("bad-features", 2, 8, 6).with_feature_dim(2), |_| {
        Ok(zeros(8, 2)?.with_features(vec![0.5, f32::INFINITY]))
    });
    let err = episode_error(model, FixedScheme::new(6), &mut env);
    assert!(matches!(err, Error::NonFinite { index: 1, .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("model features") && msg.contains("check the model's normalisation"), "{msg}");
}

#[test]
fn empty_chunks_are_rejected() {
    for (data, horizon, dim) in [(vec![], 0, 2), (vec![], 4, 0), (vec![], 0, 0), (vec![], 3, 2)] {
        let err = ActionChunk::new(data, horizon, dim).unwrap_err();
        assert!(matches!(err, Error::EmptyChunk), "{horizon} x {dim}: {err:?}");
        assert!(err.to_string().contains("a chunk needs horizon >= 1 and action_dim >= 1"), "{err}");
    }
    let mut env = toy();
    let model =
        fn_model(ModelSpec::new("empty", 2, 8, 6), |_| Ok(ChunkOutput::new(ActionChunk::new(vec![], 0, 2)?)));
    let err = episode_error(model, FixedScheme::new(6), &mut env);
    assert!(matches!(err, Error::EmptyChunk), "{err:?}");
    assert_eq!(env.observation().step, 0);
}

#[test]
fn monitor_output_outside_the_unit_interval_is_rejected() {
    for bad in [-0.1, 1.5, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut env = toy();
        let err = episode_error(MockWam::for_env(&env), strict_tempo(fn_monitor(move |_| Ok(bad))), &mut env);
        match &err {
            Error::MonitorOutput { value, decision: 0 } => {
                assert!(value.to_bits() == bad.to_bits(), "{value} != {bad}")
            }
            other => panic!("{bad}: {other:?}"),
        }
        let msg = err.to_string();
        assert!(msg.contains("must be finite and in [0, 1]") && msg.contains("sigmoid"), "{msg}");
    }
}

#[test]
fn monitor_output_names_the_decision_it_broke_at() {
    let mut env = toy();
    let mut n = 0;
    let monitor = fn_monitor(move |_| {
        n += 1;
        Ok(if n <= 2 { 0.0 } else { 2.0 })
    });
    let err = episode_error(MockWam::for_env(&env), strict_tempo(monitor), &mut env);
    assert!(matches!(err, Error::MonitorOutput { value: 2.0, decision: 2 }), "{err:?}");
    assert!(err.to_string().contains("at decision 2"), "{err}");
}

#[test]
fn invalid_t_bar_is_rejected_before_any_step() {
    for bad in [0.0, -5.0, f32::NAN, f32::INFINITY] {
        for scheme in ["fixed", "tempo"] {
            let mut env = toy();
            env.set_t_bar(bad);
            let model = MockWam::for_env(&env);
            let err = if scheme == "fixed" {
                episode_error(model, FixedScheme::new(24), &mut env)
            } else {
                let monitor = env.oracle();
                episode_error(model, tempo(monitor), &mut env)
            };
            match &err {
                Error::InvalidTBar { task, value } => {
                    assert_eq!(task, "traverse");
                    assert!(value.to_bits() == bad.to_bits(), "{value} != {bad}");
                }
                other => panic!("{scheme}, T_bar {bad}: {other:?}"),
            }
            assert!(err.to_string().contains("T_bar must be a positive, finite mean demonstration length"));
            assert_eq!(env.observation().step, 0, "{scheme}: nothing ran");
        }
    }
}

#[test]
fn corrupt_or_unreadable_delta_files_are_reported_and_left_alone() {
    let dir = Scratch::new("corrupt_delta");
    let cases: [(&str, &[u8]); 5] = [
        ("truncated", b"{\"tasks\": {\"reach\": {\"delta\": "),
        ("not-utf8", b"\xff\xfe\x00{garbage"),
        ("not-a-book", b"[1, 2, 3]"),
        ("unknown-key", br#"{"tasks": {}, "version": 2}"#),
        ("negative-delta", br#"{"tasks": {"reach": {"delta": -1.0, "s_hat": 0.5, "episodes": 3}}}"#),
    ];
    for (name, bytes) in cases {
        let path = dir.path(&format!("{name}.json"));
        std::fs::write(&path, bytes).expect("write the corrupt file");
        let err = SharedDeltaBook::open(&path).expect_err("a corrupt file is an error");
        assert!(matches!(&err, Error::CalibrationFile { path: p, .. } if *p == path), "{name}: {err:?}");
        let msg = err.to_string();
        assert!(msg.contains(&path.display().to_string()), "{name}: {msg}");
        assert!(msg.contains("the file was left as it is: fix or delete it"), "{name}: {msg}");
        assert_eq!(read(&path), bytes, "{name}: the file changed");
    }
    // A folder where the file should be cannot be read: not the same as a missing file.
    let folder = dir.path("as-folder.json");
    std::fs::create_dir_all(&folder).expect("create the folder");
    let err = SharedDeltaBook::open(&folder).expect_err("a folder is not a book");
    assert!(matches!(err, Error::CalibrationFile { .. }), "{err:?}");
    assert!(err.to_string().contains("fix or delete it"), "{err}");
    assert!(folder.is_dir());
}

#[test]
fn a_failed_delta_save_fails_the_episode_and_keeps_the_old_file() {
    let dir = Scratch::new("delta_save_fails");
    let path = dir.path("delta.json");
    let mut env = toy();
    let book = SharedDeltaBook::open(&path).expect("a missing file is an empty book");
    let scheme = TempoConfig::default().build(env.oracle(), KappaTable::default(), book).expect("valid");
    let mut exec = Executor::builder(MockWam::for_env(&env)).scheme(scheme).build().expect("builds");
    exec.run_episode(&mut env, 1).expect("the first episode runs and saves");
    let before = read(&path);
    let saved = DeltaBook::load(&path).expect("the saved book loads");
    assert_eq!(saved.tasks["traverse"].episodes, 1);

    // The atomic write goes through `<file>.<pid>.tmp.json`; a folder there makes it fail.
    let blocker = path.with_file_name(format!("delta.json.{}.tmp.json", std::process::id()));
    std::fs::create_dir_all(&blocker).expect("create the blocker");
    let err = exec.run_episode(&mut env, 2).expect_err("the save fails");
    assert!(matches!(err, Error::Io { action: "cannot write", path: ref p, .. } if *p == path), "{err:?}");
    assert!(err.to_string().contains(&path.display().to_string()), "the message names the file: {err}");
    assert_eq!(read(&path), before, "the old file is intact");
    assert_eq!(DeltaBook::load(&path).expect("still loads"), saved);

    // Once the obstacle is gone, saving works again.
    std::fs::remove_dir_all(&blocker).expect("remove the blocker");
    exec.run_episode(&mut env, 3).expect("the save succeeds again");
    assert!(DeltaBook::load(&path).expect("loads").tasks["traverse"].episodes >= 2);
}

#[test]
fn unknown_config_keys_are_named() {
    let cases = [
        ("[tempo]\nnp = 4\n", "np"),
        ("[tempo.delta]\ngamma = 1.0\n", "gamma"),
        ("[executor]\nmax_step = 3\n", "max_step"),
        ("[fixed]\nk = 4\nkk = 5\n", "kk"),
        ("[nonsense]\n", "nonsense"),
        ("threshold = 1.0\n", "threshold"),
    ];
    for (text, key) in cases {
        let err = Config::from_toml(text, "cfg.toml").expect_err("unknown keys are errors");
        assert!(matches!(&err, Error::ConfigParse { origin, .. } if origin == "cfg.toml"), "{text}: {err:?}");
        let msg = err.to_string();
        assert!(msg.contains("cfg.toml"), "{text}: {msg}");
        assert!(msg.contains(&format!("unknown field `{key}`")), "{text}: {msg}");
        assert!(msg.contains("expected"), "the message lists the known keys: {msg}");
    }
}

/// A scheme that runs 4 actions per chunk and needs `.0` from every call.
struct Needy(SchemeNeeds);

impl ExecutionScheme for Needy {
    fn name(&self) -> &str {
        "needy"
    }
    fn needs(&self) -> SchemeNeeds {
        self.0
    }
    fn plan_chunk(&mut self, _cx: &ChunkContext<'_>) -> Result<ChunkPlan> {
        Ok(ChunkPlan::prefix(4))
    }
}

#[test]
fn a_scheme_needing_what_the_model_cannot_give_fails_at_build() {
    for (needs, what) in
        [(SchemeNeeds::samples(5), "5 samples per call"), (SchemeNeeds::attention(), "attention")]
    {
        let model = fn_model(ModelSpec::new("single", 2, 8, 6), |_| zeros(8, 2));
        let err = Executor::builder(model).scheme(Needy(needs)).build().err().expect("build fails");
        assert!(
            matches!(&err, Error::Capability { scheme, model, .. } if scheme == "needy" && model == "single")
        );
        let msg = err.to_string();
        assert!(msg.contains(what) && msg.contains("pick another scheme or model"), "{msg}");
    }
    // The mock gives up to 8 samples: the same scheme builds.
    let env = toy();
    assert!(Executor::builder(MockWam::for_env(&env)).scheme(Needy(SchemeNeeds::samples(5))).build().is_ok());
}

#[test]
fn a_model_breaking_its_sample_promise_fails_the_episode() {
    let mut env = toy();
    let spec = ModelSpec::new("overpromise", 2, 8, 6).with_max_samples(8);
    let model = fn_model(spec, |_| zeros(8, 2));
    let err = episode_error(model, Needy(SchemeNeeds::samples(5)), &mut env);
    assert!(matches!(err, Error::Capability { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("got 1 samples") && msg.contains("pick another scheme or model"), "{msg}");
    assert_eq!(env.observation().step, 0);
}

#[test]
fn environment_and_model_action_dims_must_agree() {
    let mut env = toy();
    let model = fn_model(ModelSpec::new("three-d", 3, 8, 6), |_| zeros(8, 3));
    let mut exec = Executor::builder(model).scheme(FixedScheme::new(6)).build().expect("builds");
    let err = exec.run_episode(&mut env, 5).expect_err("dims disagree");
    assert!(matches!(err, Error::Shape { expected: 2, got: 3, .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("traverse") && msg.contains("three-d"), "{msg}");
    assert!(msg.contains("use a model trained for this environment's action space"), "{msg}");
    assert_eq!(exec.model().calls, 0, "the model was never called");
    assert_eq!(env.observation().step, 0, "nothing ran");
}

#[test]
fn by_default_a_failing_monitor_falls_back_and_is_counted() {
    let mut env = toy();
    let mut n = 0;
    // NaN at every third decision, sane otherwise.
    let monitor = fn_monitor(move |q| {
        n += 1;
        Ok(if n % 3 == 0 { f32::NAN } else { ((q.u + q.n_t) as f32 / q.task.t_bar).min(1.0) })
    });
    let mut exec = Executor::builder(MockWam::for_env(&env)).scheme(tempo(monitor)).build().expect("builds");
    let report = exec.run_episode(&mut env, 11).expect("the episode runs to its end");
    assert!(report.monitor_failures > 0, "{report:?}");
    assert!(report.decisions.iter().any(|d| d.fallback));
    assert_eq!(
        report.monitor_failures,
        report
            .chunks
            .iter()
            .filter(|c| report.decisions.iter().any(|d| d.call == c.call && d.fallback))
            .count()
    );
}
