//! The executor: runs episodes, one WAM call per chunk request, with the scheme deciding how much of
//! each chunk runs.

use std::time::Duration;

use crate::chunk::ChunkOutput;
use crate::clock::{Clock, SystemClock};
use crate::environment::{Environment, Stage};
use crate::error::{Error, Result};
use crate::model::{InferRequest, WorldActionModel};
#[cfg(test)]
use crate::report::write_trace;
use crate::report::{ChunkEnd, ChunkRecord, DecisionRecord, EpisodeReport, StopReason, TraceWriter};
use crate::scheme::{ChunkContext, Decision, DecisionContext, ExecutionScheme, SchemeNeeds};
use crate::spec::TaskInfo;

/// The seed of call `call` of the episode seeded `seed` (SplitMix64 of the pair), so that model noise
/// replays with the episode.
pub fn call_seed(seed: u64, call: usize) -> u64 {
    let mut z = seed ^ (call as u64).wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Builds an [`Executor`]; see [`Executor::builder`].
pub struct ExecutorBuilder<M, S> {
    model: M,
    scheme: S,
    clock: Box<dyn Clock>,
    max_steps: Option<usize>,
    trace: Option<TraceWriter>,
    stop_on_model_error: bool,
}

impl<M: WorldActionModel> ExecutorBuilder<M, ()> {
    /// Sets the execution scheme (required).
    pub fn scheme<S: ExecutionScheme>(self, scheme: S) -> ExecutorBuilder<M, S> {
        ExecutorBuilder {
            model: self.model,
            scheme,
            clock: self.clock,
            max_steps: self.max_steps,
            trace: self.trace,
            stop_on_model_error: self.stop_on_model_error,
        }
    }
}

impl<M, S> ExecutorBuilder<M, S> {
    /// Overrides the environment's step limit.
    pub fn max_steps(mut self, max_steps: usize) -> Self {
        self.max_steps = Some(max_steps);
        self
    }

    /// Sets the clock used for timing model calls and decisions (default: [`SystemClock`]).
    pub fn clock(mut self, clock: impl Clock + 'static) -> Self {
        self.clock = Box::new(clock);
        self
    }

    /// Appends every episode to a JSONL trace.
    pub fn trace(mut self, trace: TraceWriter) -> Self {
        self.trace = Some(trace);
        self
    }

    /// What a failed model call, or one whose output is invalid (wrong shape, non-finite values,
    /// missing samples or attention), does to the episode. Off (the default): the error is returned
    /// from [`Executor::run_episode`]. On: the episode ends there with [`StopReason::ModelError`] and
    /// [`EpisodeReport::error`] set to the error's [`chain`](Error::chain); nothing of that call's
    /// chunk runs, the report (and trace) is written as usual, and the scheme's `on_episode_end` is not
    /// called, so calibration does not learn from an episode the model broke. Meant for remote models,
    /// whose server can fail while the robot must stop safely.
    pub fn stop_on_model_error(mut self, stop: bool) -> Self {
        self.stop_on_model_error = stop;
        self
    }
}

impl<M: WorldActionModel, S: ExecutionScheme> ExecutorBuilder<M, S> {
    /// Checks the model's spec and the scheme against it.
    pub fn build(mut self) -> Result<Executor<M, S>> {
        let spec = self.model.spec();
        spec.validate()?;
        self.scheme.bind(spec)?;
        if self.max_steps == Some(0) {
            return Err(Error::config("executor.max_steps", "= 0: must be >= 1"));
        }
        Ok(Executor {
            model: self.model,
            scheme: self.scheme,
            clock: self.clock,
            max_steps: self.max_steps,
            trace: self.trace,
            stop_on_model_error: self.stop_on_model_error,
            task: TaskInfo::new("", "", "", 1.0),
        })
    }
}

/// Runs episodes of an [`Environment`] with a [`WorldActionModel`] under an [`ExecutionScheme`].
///
/// Per chunk: one model call; the scheme's prefix runs unconditionally; then, if the scheme monitors
/// the chunk, slices of `n_t = min(slice, remaining)` are decided one at a time until the scheme
/// replans or the chunk is used up. The episode ends on `done` or at the step limit. Stepping
/// allocates nothing once the report's buffers have grown (reuse them with
/// [`run_episode_into`](Self::run_episode_into)).
pub struct Executor<M, S> {
    model: M,
    scheme: S,
    clock: Box<dyn Clock>,
    max_steps: Option<usize>,
    trace: Option<TraceWriter>,
    stop_on_model_error: bool,
    task: TaskInfo,
}

impl<M: WorldActionModel> Executor<M, ()> {
    /// Starts a builder: `Executor::builder(model).scheme(s).build()?`.
    pub fn builder(model: M) -> ExecutorBuilder<M, ()> {
        ExecutorBuilder {
            model,
            scheme: (),
            clock: Box::new(SystemClock::default()),
            max_steps: None,
            trace: None,
            stop_on_model_error: false,
        }
    }
}

/// Per-episode counters.
struct Progress {
    u: usize,
    max_steps: usize,
    total_reward: f32,
    stop: Option<StopReason>,
    stage: Stage,
}

impl Progress {
    /// Executes actions `from..to` of `out`; returns how many ran (fewer when the episode ends).
    fn execute<E: Environment + ?Sized>(
        &mut self,
        env: &mut E,
        out: &ChunkOutput,
        from: usize,
        to: usize,
    ) -> Result<usize> {
        let mut ran = 0;
        for i in from..to {
            if self.u >= self.max_steps {
                self.stop = Some(StopReason::StepLimit);
                break;
            }
            let o = env.step(out.actions.action(i))?;
            self.u += 1;
            ran += 1;
            self.total_reward += o.reward;
            self.stage = o.stage;
            if o.done || o.success {
                self.stop = Some(if o.success { StopReason::Success } else { StopReason::Failure });
                break;
            }
        }
        if self.stop.is_none() && self.u >= self.max_steps {
            self.stop = Some(StopReason::StepLimit);
        }
        Ok(ran)
    }
}

impl<M: WorldActionModel, S: ExecutionScheme> Executor<M, S> {
    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The model, mutably.
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }

    /// The scheme.
    pub fn scheme(&self) -> &S {
        &self.scheme
    }

    /// The scheme, mutably (calibration state lives there).
    pub fn scheme_mut(&mut self) -> &mut S {
        &mut self.scheme
    }

    /// Checks one model output against the spec and what the scheme needs.
    fn check_output(&self, out: ChunkOutput, needs: SchemeNeeds) -> Result<ChunkOutput> {
        out.validate(self.model.spec())?;
        if out.num_samples() < needs.samples || (needs.attention && out.attention.is_none()) {
            return Err(Error::Capability {
                scheme: self.scheme.name().into(),
                model: self.model.spec().name.clone(),
                need: format!(
                    "{} samples{} in every output (got {} samples)",
                    needs.samples,
                    if needs.attention { " and the attention map" } else { "" },
                    out.num_samples()
                ),
            });
        }
        Ok(out)
    }

    /// Runs one episode seeded `seed`.
    pub fn run_episode<E: Environment + ?Sized>(&mut self, env: &mut E, seed: u64) -> Result<EpisodeReport> {
        let mut report = EpisodeReport::default();
        self.run_episode_into(env, seed, &mut report)?;
        Ok(report)
    }

    /// Runs one episode into `report`, reusing its buffers.
    pub fn run_episode_into<E: Environment + ?Sized>(
        &mut self,
        env: &mut E,
        seed: u64,
        report: &mut EpisodeReport,
    ) -> Result<()> {
        let max_steps = start_episode(env, seed, self.model.spec(), self.max_steps, &mut self.task)?;
        reset_report(report, self.scheme.name(), &self.model.spec().name, &self.task, seed);
        self.model.reset();
        self.scheme.on_episode_start(&self.task)?;
        let needs = self.scheme.needs();
        let mut p = Progress { u: 0, max_steps, total_reward: 0.0, stop: None, stage: Stage::easy("start") };
        let (mut model_time, mut decide_time) = (Duration::ZERO, Duration::ZERO);
        let mut t = 0;

        while p.stop.is_none() {
            if p.u >= max_steps {
                p.stop = Some(StopReason::StepLimit);
                break;
            }
            let call = report.calls;
            let req = InferRequest::new(env.observation(), &self.task, call_seed(seed, call))
                .with_samples(needs.samples)
                .with_attention(needs.attention);
            let t0 = self.clock.now();
            let out = self.model.infer(&req);
            model_time += self.clock.now().saturating_sub(t0);
            report.calls += 1;
            let out = match out.and_then(|out| self.check_output(out, needs)) {
                Ok(out) => out,
                Err(e) if self.stop_on_model_error => {
                    report.error = Some(e.chain());
                    p.stop = Some(StopReason::ModelError);
                    break;
                }
                Err(e) => return Err(e),
            };
            let horizon = out.actions.horizon();
            let t0 = self.clock.now();
            let cx = ChunkContext { output: &out, obs: env.observation(), task: &self.task, u: p.u, call };
            let plan = self.scheme.plan_chunk(&cx)?;
            decide_time += self.clock.now().saturating_sub(t0);
            let prefix = plan.prefix.clamp(1, horizon);
            let u_call = p.u;
            let mut i = p.execute(env, &out, 0, prefix)?;
            let mut end = ChunkEnd::Exhausted;
            if let Some(slice) = plan.slice.filter(|_| p.stop.is_none()) {
                let slice = slice.max(1);
                let mut fell_back = false;
                while i < horizon {
                    let n_t = slice.min(horizon - i);
                    let t0 = self.clock.now();
                    let cx = DecisionContext {
                        obs: env.observation(),
                        task: &self.task,
                        output: &out,
                        remaining: out.actions.steps(i, horizon),
                        n_t,
                        u: p.u,
                        t,
                    };
                    let outcome = self.scheme.decide(&cx)?;
                    decide_time += self.clock.now().saturating_sub(t0);
                    if outcome.fallback && !fell_back {
                        fell_back = true;
                        report.monitor_failures += 1;
                    }
                    report.decisions.push(DecisionRecord {
                        call,
                        t,
                        u: p.u,
                        n_t,
                        decision: outcome.decision,
                        stage: p.stage.clone(),
                        fallback: outcome.fallback,
                        signals: outcome.signals,
                    });
                    t += 1;
                    if outcome.decision != Decision::Continue {
                        end = ChunkEnd::Replan;
                        break;
                    }
                    i += p.execute(env, &out, i, i + n_t)?;
                    if p.stop.is_some() {
                        break;
                    }
                }
            }
            if p.stop.is_some() {
                end = ChunkEnd::EpisodeEnd;
            }
            report.chunks.push(ChunkRecord {
                call,
                u: u_call,
                horizon,
                prefix,
                executed: i,
                end,
                timing: out.timing,
            });
        }

        let stop = p.stop.unwrap_or(StopReason::StepLimit);
        report.success = stop == StopReason::Success;
        report.stop = stop;
        report.steps = p.u;
        report.total_reward = p.total_reward;
        report.model_seconds = model_time.as_secs_f64();
        report.decide_seconds = decide_time.as_secs_f64();
        if stop != StopReason::ModelError {
            self.scheme.on_episode_end(report.success)?;
        }
        if let Some(trace) = &mut self.trace {
            trace.write(report)?;
        }
        Ok(())
    }
}

/// Resets `env` for the episode seeded `seed`, checks it against `model` and copies its task into
/// `task` (reusing its strings); returns the step limit (`max_steps`, else the environment's). The
/// executor and the overlapped loops start their episodes with it.
pub(crate) fn start_episode<E: Environment + ?Sized>(
    env: &mut E,
    seed: u64,
    model: &crate::spec::ModelSpec,
    max_steps: Option<usize>,
    task: &mut TaskInfo,
) -> Result<usize> {
    env.reset(seed)?;
    let spec = env.spec();
    if spec.action_dim != model.action_dim {
        return Err(Error::Shape {
            what: format!("action dim of environment task `{}` vs model `{}`", spec.task.task, model.name),
            expected: spec.action_dim,
            got: model.action_dim,
            hint: "use a model trained for this environment's action space",
        });
    }
    spec.task.validate()?;
    task.task.clone_from(&spec.task.task);
    task.instruction.clone_from(&spec.task.instruction);
    task.setting.clone_from(&spec.task.setting);
    task.t_bar = spec.task.t_bar;
    Ok(max_steps.unwrap_or(spec.max_steps))
}

/// Resets `r` for the episode seeded `seed`, keeping its buffers.
pub(crate) fn reset_report(r: &mut EpisodeReport, scheme: &str, model: &str, task: &TaskInfo, seed: u64) {
    fn set(s: &mut String, v: &str) {
        s.clear();
        s.push_str(v);
    }
    set(&mut r.scheme, scheme);
    set(&mut r.model, model);
    set(&mut r.task, &task.task);
    set(&mut r.setting, &task.setting);
    r.seed = seed;
    r.success = false;
    r.stop = StopReason::StepLimit;
    r.steps = 0;
    r.calls = 0;
    r.total_reward = 0.0;
    r.model_seconds = 0.0;
    r.decide_seconds = 0.0;
    r.monitor_failures = 0;
    r.chunks.clear();
    r.decisions.clear();
    r.error = None;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::{ActionChunk, CallTiming};
    use crate::scheme::FixedScheme;
    use crate::spec::ModelSpec;
    use crate::testing::{MockWam, ToyEnv, ToyTask};

    /// How the wrapped mock breaks on its `at`-th call (1-based).
    #[derive(Clone, Copy)]
    enum Fault {
        Fails,
        WrongDim,
    }

    /// The toy's mock WAM, timing every call, that breaks on call `at`.
    struct Breaks {
        inner: MockWam,
        calls: usize,
        at: usize,
        fault: Fault,
    }

    impl WorldActionModel for Breaks {
        fn spec(&self) -> &ModelSpec {
            self.inner.spec()
        }
        fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
            self.calls += 1;
            if self.calls == self.at {
                return match self.fault {
                    Fault::Fails => {
                        Err(Error::remote("ws://127.0.0.1:9", "the server closed the connection"))
                    }
                    Fault::WrongDim => Ok(ChunkOutput::new(ActionChunk::new(vec![0.5; 3], 1, 3)?)),
                };
            }
            Ok(self.inner.infer(req)?.with_timing(CallTiming::new(2.5)))
        }
    }

    fn executor(at: usize, fault: Fault, stop: bool) -> (ToyEnv, Executor<Breaks, FixedScheme>) {
        let env = ToyEnv::new(ToyTask::Traverse, "clean");
        let model = Breaks { inner: MockWam::for_env(&env), calls: 0, at, fault };
        let exec = Executor::builder(model)
            .scheme(FixedScheme::new(8))
            .stop_on_model_error(stop)
            .build()
            .expect("the mock fits fixed-k");
        (env, exec)
    }

    #[test]
    fn a_failed_call_propagates_by_default() {
        let (mut env, mut exec) = executor(2, Fault::Fails, false);
        let err = exec.run_episode(&mut env, 7).unwrap_err();
        assert!(matches!(err, Error::Remote { .. }), "{err}");
    }

    #[test]
    fn stop_on_model_error_ends_the_episode_and_says_why() {
        for (fault, says) in [
            (Fault::Fails, "remote model ws://127.0.0.1:9: the server closed the connection"),
            (Fault::WrongDim, "action dim of a chunk from model `mock-wam`: expected 2, got 3"),
        ] {
            let (mut env, mut exec) = executor(3, fault, true);
            let report = exec.run_episode(&mut env, 7).expect("the episode ends, not the run");
            assert_eq!(report.stop, StopReason::ModelError);
            assert!(!report.success);
            assert_eq!(report.calls, 3);
            // Two chunks of 8 ran; nothing of the broken third call.
            assert_eq!(report.chunks.len(), 2);
            assert_eq!(report.steps, 16);
            assert!(report.error.as_deref().is_some_and(|e| e.starts_with(says)), "{:?}", report.error);
            assert_eq!(report.chunks[0].timing, Some(CallTiming::new(2.5)));
            let mut trace = Vec::new();
            write_trace(&report, &mut trace).expect("writing to a Vec cannot fail");
            let trace = String::from_utf8(trace).expect("JSON is UTF-8");
            assert!(trace.contains("\"stop\":\"model_error\""), "{trace}");
            assert!(!trace.contains("round_trip_ms"), "timings stay out of traces: {trace}");
            // The next episode starts clean.
            exec.model_mut().at = usize::MAX;
            let next = exec.run_episode(&mut env, 8).expect("a healthy episode");
            assert_ne!(next.stop, StopReason::ModelError);
            assert_eq!(next.error, None);
        }
    }

    #[test]
    fn reports_without_timing_or_error_serialise_as_before() {
        let json = serde_json::to_string(&EpisodeReport::default()).expect("a report serialises");
        assert!(!json.contains("error") && !json.contains("timing"), "{json}");
        let back: EpisodeReport = serde_json::from_str(&json).expect("and reads back");
        assert_eq!(back, EpisodeReport::default());
    }
}
