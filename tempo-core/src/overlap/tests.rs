//! The overlapped loops on scripted models and environments, with hand-computed expectations, and
//! the golden check against the synchronous executor on the toy.

use super::*;
use crate::chunk::{ActionChunk, ChunkOutput};
use crate::environment::{Environment, Stage, StepOutcome};
use crate::error::Result;
use crate::model::{InferRequest, WorldActionModel};
use crate::observation::Observation;
use crate::report::ChunkEnd;
use crate::scheme::{
    ChunkContext, ChunkPlan, Decision, DecisionContext, DecisionOutcome, ExecutionScheme, Signals,
};
use crate::spec::{EnvSpec, ModelSpec, TaskInfo};
use crate::{Config, Executor, FixedScheme, KappaTable, SharedDeltaBook};

/// A 1-D environment that never ends before its step limit.
struct Line {
    spec: EnvSpec,
    obs: Observation,
}

impl Line {
    fn new(max_steps: usize) -> Self {
        let spec = EnvSpec::new(TaskInfo::new("line", "go", "clean", 10.0), 1, 1, max_steps);
        Line { spec, obs: Observation::new(vec![0.0], "line", "go") }
    }
}

impl Environment for Line {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, _seed: u64) -> Result<()> {
        self.obs.step = 0;
        Ok(())
    }
    fn observation(&self) -> &Observation {
        &self.obs
    }
    fn step(&mut self, _action: &[f32]) -> Result<StepOutcome> {
        self.obs.step += 1;
        Ok(StepOutcome { reward: 0.0, done: false, success: false, stage: Stage::easy("line") })
    }
}

/// Chunk of call `c`: action `j` is `100 c + j`.
struct Ramp {
    spec: ModelSpec,
    calls: usize,
}

fn ramp(horizon: usize) -> Ramp {
    Ramp { spec: ModelSpec::new("ramp", 1, horizon, horizon), calls: 0 }
}

impl WorldActionModel for Ramp {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }
    fn infer(&mut self, _req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let c = self.calls as f32;
        self.calls += 1;
        let h = self.spec.horizon;
        Ok(ChunkOutput::new(ActionChunk::new((0..h).map(|j| 100.0 * c + j as f32).collect(), h, 1)?))
    }
    fn reset(&mut self) {
        self.calls = 0;
    }
}

fn fixed_run(latency_ms: f64, params: OverlapParams) -> OverlapReport {
    let model = SimulatedLatency::new(ramp(6), latency_ms, 25.0).unwrap();
    let mut exec = OverlapExecutor::new(model, FixedScheme::new(4), params).unwrap();
    exec.run_episode(&mut Line::new(8), 0).unwrap()
}

#[test]
fn the_synchronous_loop_holds_for_every_call_and_counts_the_holds_as_starved() {
    // Latency 50 ms = 2 ticks. Call 0 at tick 0, held ticks 0-1, steps 0-3 at ticks 2-5; call 1 at
    // tick 6, held 6-7, steps 4-7 at ticks 8-11.
    let r = fixed_run(50.0, OverlapParams::synchronous());
    assert_eq!((r.executed_actions(), r.starved_ticks, r.ticks, r.episode.calls), (8, 4, 12, 2));
    assert_eq!(r.startup_ticks, 2, "the first call's two held ticks");
    assert_eq!(r.wall_ms(), 300.0);
    assert_eq!(r.wall_ms(), (r.executed_actions() + r.starved_ticks) as f64 * 25.0);
    assert_eq!(r.predicted_actions, 12);
    assert_eq!(r.actions, [0.0, 1.0, 2.0, 3.0, 100.0, 101.0, 102.0, 103.0]);
    assert_eq!(r.transitions, [false, false, false, false, true, false, false, false]);
    assert_eq!(r.early_starts, 0);
}

#[test]
fn an_early_call_is_aligned_by_the_step_the_robot_reached() {
    // Margin 0: a call starts when 2 actions (the measured 2-tick round trip) of the plan are
    // left. Call 1 starts at step 2 (tick 4) and arrives at step 4 (tick 6): used from index 2.
    // Call 2 starts at step 6 and is still out when the step limit ends the episode.
    let params = OverlapParams { margin: 0, blend: 0, ..OverlapParams::overlapped() };
    let r = fixed_run(50.0, params);
    assert_eq!((r.executed_actions(), r.starved_ticks, r.ticks, r.episode.calls), (8, 2, 10, 3));
    assert_eq!(r.actions, [0.0, 1.0, 2.0, 3.0, 102.0, 103.0, 104.0, 105.0]);
    assert_eq!(r.early_starts, 2);
    assert_eq!(r.predicted_actions, 18, "two chunks back, one in flight");
    let c = &r.episode.chunks;
    assert_eq!((c[1].call, c[1].u, c[1].executed, c[1].end), (1, 2, 4, ChunkEnd::EpisodeEnd));
    // With a 2-action blend the switch ramps in: w = 1/3, then 2/3, old actions 4 and 5.
    let r = fixed_run(50.0, OverlapParams { margin: 0, blend: 2, ..OverlapParams::overlapped() });
    let want = [(2.0 * 4.0 + 102.0) / 3.0, (5.0 + 2.0 * 103.0) / 3.0, 104.0];
    for (got, want) in r.actions[4..7].iter().zip(want) {
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    }
    assert_eq!(r.transitions[3..8], [false, true, true, true, false]);
}

#[test]
fn a_bridge_runs_the_rest_of_the_chunk_while_the_call_is_out() {
    // No early start: call 1 starts at step 4 (tick 6); steps 4-5 run the old chunk's actions 4-5
    // and the new chunk arrives at step 6, used from index 2.
    let params = OverlapParams { early_start: false, bridge: true, blend: 0, ..OverlapParams::synchronous() };
    let r = fixed_run(50.0, params);
    assert_eq!((r.starved_ticks, r.ticks, r.episode.calls), (2, 10, 2));
    assert_eq!(r.actions, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 102.0, 103.0]);
}

/// [`Ramp`] that honours a committed prefix (its chunk starts with it) and keeps every prefix it
/// was sent.
struct Inpainter {
    ramp: Ramp,
    seen: std::sync::Arc<std::sync::Mutex<Vec<Vec<f32>>>>,
}

impl WorldActionModel for Inpainter {
    fn spec(&self) -> &ModelSpec {
        &self.ramp.spec
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        self.seen.lock().unwrap().push(req.prefix.to_vec());
        let mut v = self.ramp.infer(req)?.actions.into_vec();
        v[..req.prefix.len()].copy_from_slice(req.prefix);
        Ok(ChunkOutput::new(ActionChunk::new(v, self.ramp.spec.horizon, 1)?))
    }
}

#[test]
fn inpainting_sends_each_call_the_actions_that_surely_run_while_it_is_out() {
    let run = |params: OverlapParams| {
        let seen = std::sync::Arc::default();
        let mut ramp = ramp(6);
        ramp.spec = ramp.spec.with_inpainting();
        let model = SimulatedLatency::new(Inpainter { ramp, seen: std::sync::Arc::clone(&seen) }, 50.0, 25.0)
            .unwrap();
        let params = OverlapParams { inpaint: true, margin: 0, ..params };
        let r = OverlapExecutor::new(model, FixedScheme::new(4), params)
            .unwrap()
            .run_episode(&mut Line::new(8), 0)
            .unwrap();
        let seen = seen.lock().unwrap().clone();
        (seen, r.actions)
    };
    let early = OverlapParams::overlapped();
    // Early starts (a 2-tick round trip): call 1 at step 2 commits chunk 0's actions 2-3, which
    // run while it is out; its chunk [2, 3, 102, ..] is used from index 2. Call 2 at step 6
    // commits chunk 1's actions 4-5. The first call has nothing running and knows no latency.
    let (seen, actions) = run(early.clone());
    assert_eq!(seen, [vec![], vec![2.0, 3.0], vec![104.0, 105.0]]);
    assert_eq!(actions, [0.0, 1.0, 2.0, 3.0, 102.0, 103.0, 104.0, 105.0]);
    // Holding after a replan: the plan's budget still runs (here the same actions).
    assert_eq!(run(OverlapParams { bridge: false, ..early }).0, [vec![], vec![2.0, 3.0], vec![104.0, 105.0]]);
    // Without early starts, a bridge runs the rest of the chunk: call 1 at step 4 commits 4-5 ...
    let late = OverlapParams { early_start: false, ..OverlapParams::synchronous() };
    let (seen, actions) = run(OverlapParams { bridge: true, ..late.clone() });
    assert_eq!(seen, [vec![], vec![4.0, 5.0]]);
    assert_eq!(actions, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 102.0, 103.0]);
    // ... and a robot that holds commits nothing.
    assert_eq!(run(late).0, [Vec::<f32>::new(), vec![]]);
}

#[test]
fn inpainting_needs_a_model_that_honours_the_prefix() {
    let model = SimulatedLatency::new(ramp(6), 50.0, 25.0).unwrap();
    let params = OverlapParams { inpaint: true, ..OverlapParams::overlapped() };
    let Err(err) = OverlapExecutor::new(model, FixedScheme::new(4), params) else { panic!("accepted") };
    assert!(matches!(err, crate::Error::Capability { .. }), "{err}");
    assert!(err.to_string().contains("honour a committed prefix"), "{err}");
}

/// Continues while its scripted ratios are >= 1; decides slices of 2 after a prefix of 2.
struct Script(Vec<f32>, usize);

impl ExecutionScheme for Script {
    fn name(&self) -> &str {
        "script"
    }
    fn plan_chunk(&mut self, _cx: &ChunkContext<'_>) -> Result<ChunkPlan> {
        Ok(ChunkPlan::monitored(2))
    }
    fn decide(&mut self, _cx: &DecisionContext<'_>) -> Result<DecisionOutcome> {
        let ratio = self.0.get(self.1).copied().unwrap_or(2.0);
        self.1 += 1;
        let decision = if ratio >= 1.0 { Decision::Continue } else { Decision::Replan };
        Ok(DecisionOutcome::new(decision, Signals { ratio, ..Signals::NONE }))
    }
}

#[test]
fn a_falling_ratio_starts_the_next_call_before_the_replan() {
    // Ratios 1.5 at step 2 and 1.2 at step 4: -0.15 per step, 0.9 at the next decision (step 6),
    // so call 1 starts at step 4 (its 2-tick answer is due at step 6) and is there when the scheme
    // replans at step 6 (ratio 0.8): it takes over from index 2, without a starved tick.
    let run = |ratios: Vec<f32>| {
        let model = SimulatedLatency::new(ramp(12), 50.0, 25.0).unwrap();
        let params = OverlapParams { margin: 0, blend: 0, ..OverlapParams::overlapped() };
        let mut exec = OverlapExecutor::new(model, Script(ratios, 0), params).unwrap();
        exec.run_episode(&mut Line::new(8), 0).unwrap()
    };
    let r = run(vec![1.5, 1.2, 0.8]);
    // The ratios still fall (1.2, 0.8): call 2 starts at once for the new chunk's first decision.
    assert_eq!((r.early_starts, r.starved_ticks, r.dropped_chunks), (2, 2, 0));
    let c = &r.episode.chunks;
    assert_eq!((c[0].executed, c[0].end), (6, ChunkEnd::Replan));
    assert_eq!((c[1].u, c[1].executed), (4, 2));
    assert_eq!(r.actions[5..], [5.0, 102.0, 103.0]);
    // The scheme continues at step 6 instead: the early chunk is dropped, the old one runs on.
    let r = run(vec![1.5, 1.2, 2.0]);
    assert_eq!((r.early_starts, r.dropped_chunks, r.episode.calls), (1, 1, 2));
    assert_eq!(r.actions, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    assert_eq!((r.episode.chunks[0].executed, r.episode.chunks[0].end), (0, ChunkEnd::Exhausted));
}

#[test]
fn a_model_that_never_answers_fails_the_episode_instead_of_hanging() {
    struct Mute(ModelSpec);
    impl PipelinedModel for Mute {
        fn spec(&self) -> &ModelSpec {
            &self.0
        }
        fn submit(&mut self, _req: &InferRequest<'_>) -> Result<()> {
            Ok(())
        }
        fn poll(&mut self) -> Option<Result<ChunkOutput>> {
            None
        }
    }
    let params = OverlapParams { max_wait_ticks: 3, ..OverlapParams::overlapped() };
    let mut exec =
        OverlapExecutor::new(Mute(ModelSpec::new("mute", 1, 6, 6)), FixedScheme::new(4), params).unwrap();
    let err = exec.run_episode(&mut Line::new(8), 0).unwrap_err().to_string();
    assert!(err.contains("model `mute` gave no answer within 3 control ticks"), "{err}");
    assert!(OverlapParams { trend_window: 1, ..OverlapParams::default() }.validate().is_err());
}

#[test]
fn lerobot_merges_the_overlap_and_sends_at_half_a_queue() {
    // Latency 0, chunks of 4, g = 0.5: call 1 goes out at step 2 with 2 actions queued; steps 2-3
    // merge 0.3 x (2, 3) + 0.7 x (100, 101); call 2 at step 4 merges with 102, 103.
    let model = SimulatedLatency::new(ramp(4), 0.0, 25.0).unwrap();
    let mut lr = LeRobotAsync::new(model, LeRobotParams::default()).unwrap();
    let r = lr.run_episode(&mut Line::new(6), 0).unwrap();
    let want = [0.0, 1.0, 70.6, 71.6, 170.6, 171.6];
    for (got, want) in r.actions.iter().zip(want) {
        assert!((got - want).abs() < 1e-3, "{:?}", r.actions);
    }
    assert_eq!((r.episode.calls, r.starved_ticks, r.predicted_actions), (3, 0, 12));
    assert_eq!(r.transitions, [false, false, true, false, true, false]);
    // Latency 50 ms: call 1 (step 2) arrives at step 4, after the queue's last step: no overlap.
    let model = SimulatedLatency::new(ramp(4), 50.0, 25.0).unwrap();
    let mut lr = LeRobotAsync::new(model, LeRobotParams::default()).unwrap();
    let r = lr.run_episode(&mut Line::new(6), 0).unwrap();
    assert_eq!(r.actions, [0.0, 1.0, 2.0, 3.0, 102.0, 103.0]);
    assert_eq!((r.episode.calls, r.starved_ticks, r.ticks), (3, 2, 8));
    assert_eq!(r.episode.scheme, "lerobot-async");
}

#[test]
fn at_latency_zero_without_early_starts_the_loop_is_the_synchronous_executor() {
    use crate::testing::{MockWam, ToyEnv, ToyTask};
    for task in [ToyTask::Traverse, ToyTask::Thread] {
        for setting in ["clean", "randomized"] {
            let mut env = ToyEnv::new(task, setting);
            let tempo = |env: &ToyEnv| {
                Config::default()
                    .tempo
                    .build(env.oracle(), KappaTable::default(), SharedDeltaBook::in_memory())
                    .unwrap()
            };
            let mut sync = Executor::builder(MockWam::for_env(&env)).scheme(tempo(&env)).build().unwrap();
            let model = SimulatedLatency::new(MockWam::for_env(&env), 0.0, 25.0).unwrap();
            let mut ovl = OverlapExecutor::new(model, tempo(&env), OverlapParams::synchronous()).unwrap();
            let mut fixed =
                Executor::builder(MockWam::for_env(&env)).scheme(FixedScheme::new(12)).build().unwrap();
            let model = SimulatedLatency::new(MockWam::for_env(&env), 0.0, 25.0).unwrap();
            let mut ovl_fixed =
                OverlapExecutor::new(model, FixedScheme::new(12), OverlapParams::synchronous()).unwrap();
            // Consecutive episodes, so that delta' carries over in both alike.
            for seed in 0..6 {
                let want = sync.run_episode(&mut env, seed).unwrap();
                let got = ovl.run_episode(&mut env, seed).unwrap();
                let ep = &got.episode;
                assert_eq!(
                    (ep.steps, ep.calls, ep.success, ep.stop),
                    (want.steps, want.calls, want.success, want.stop)
                );
                assert_eq!(ep.chunks, want.chunks, "{task:?} {setting} seed {seed}");
                assert_eq!(ep.decisions, want.decisions, "{task:?} {setting} seed {seed}");
                assert_eq!((got.starved_ticks, got.ticks), (0, want.steps));
                let want = fixed.run_episode(&mut env, seed).unwrap();
                let got = ovl_fixed.run_episode(&mut env, seed).unwrap().episode;
                assert_eq!(
                    (got.steps, got.calls, got.success, got.chunks),
                    (want.steps, want.calls, want.success, want.chunks)
                );
            }
        }
    }
}
