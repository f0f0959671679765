//! DAgger labels for `tempo demos --dagger MODEL`: the model drives, the scripted expert answers.
//!
//! A rollout runs the model under fixed-k execution (one call every `k` steps). Every `stride` steps
//! the environment is snapshotted, switched to nominal mode (no action noise, unit gain, no drift,
//! no push: the world an open-loop chunk assumes) and the expert runs `horizon` steps from there;
//! its actions are the chunk the model should have planned from that state. The environment then
//! goes back to the snapshot and the model continues. While the model drives, the expert is asked
//! for (and its answer discarded) every step, so its memory (phase, timers) follows the states the
//! model really visits.
//!
//! Each label is written as one short episode (the nominal branch's states and actions); training
//! reads such a dataset with `python/train_wam.py --chunks DIR`, which uses only each episode's
//! first frame, the state the model reached, with the expert's chunk as its target.

use std::path::PathBuf;

use anyhow::{Context, ensure};
use tempo_adapters::suite::BenchEnv;
use tempo_core::{BoxModel, Environment, InferRequest, call_seed};

/// Where the labels come from.
#[derive(Debug, Clone, PartialEq)]
pub struct DaggerOptions {
    /// The model folder (a state-only model card).
    pub model: PathBuf,
    /// Runtime the model runs on.
    pub runtime: tempo_backends::Runtime,
    /// Actions executed per model call during the rollout.
    pub k: usize,
    /// A label every this many steps of the rollout.
    pub stride: usize,
}

impl DaggerOptions {
    /// Opens the model of `card` (read from [`DaggerOptions::model`]) and returns it with its
    /// horizon; a model that reads images is refused (labels record states only).
    pub fn open(&self, card: tempo_backends::ModelCard) -> anyhow::Result<(BoxModel, usize)> {
        ensure!(self.k >= 1, "--dagger-k must be at least 1");
        ensure!(self.stride >= 1, "--dagger-stride must be at least 1");
        ensure!(
            card.image_side().is_none(),
            "the model in {} reads camera images; DAgger labels record states only: use a state-only model",
            self.model.display()
        );
        ensure!(
            self.k <= card.horizon,
            "--dagger-k {} is longer than the chunks of the model in {} ({} actions)",
            self.k,
            self.model.display(),
            card.horizon
        );
        let horizon = card.horizon;
        let model = tempo_adapters::zoo::open(card, self.runtime, Default::default())
            .with_context(|| format!("cannot load the model in {}", self.model.display()))?;
        Ok((model, horizon))
    }
}

/// One labelled chunk: the states before each action of the expert's nominal branch and its actions.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Label {
    /// `n * STATE_DIM` values; the first state is the one the model reached.
    pub states: Vec<f32>,
    /// `n * ACTION_DIM` values (`n <= horizon`: the branch stops when the episode would end).
    pub actions: Vec<f32>,
}

/// A rollout's labels and whether the model solved the task.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rollout {
    /// Labels in rollout order.
    pub labels: Vec<Label>,
    /// The model's own outcome.
    pub success: bool,
    /// Steps the model executed.
    pub steps: usize,
}

/// The expert's nominal-mode chunk of `horizon` actions from the environment's current state; the
/// environment is left as it was.
pub fn label(env: &mut BenchEnv, horizon: usize) -> tempo_core::Result<Label> {
    let snap = env.snapshot();
    env.set_nominal(true);
    let mut out = Label::default();
    for _ in 0..horizon {
        out.states.extend_from_slice(&env.observation().state);
        let a = env.expert_action();
        out.actions.extend_from_slice(&a);
        if env.step(&a)?.done {
            break;
        }
    }
    env.restore(&snap)?;
    env.set_nominal(false);
    Ok(out)
}

/// Runs `model` on the episode seeded `seed` under fixed-`k` execution, labelling every `stride`-th
/// state it reaches.
pub fn rollout(
    env: &mut BenchEnv,
    model: &mut BoxModel,
    horizon: usize,
    seed: u64,
    o: &DaggerOptions,
) -> tempo_core::Result<Rollout> {
    env.reset(seed)?;
    let task = env.spec().task.clone();
    let max = env.spec().max_steps;
    let mut out = Rollout::default();
    let mut chunk = None;
    let (mut next, mut call) = (0usize, 0usize);
    while out.steps < max {
        if out.steps % o.stride == 0 {
            out.labels.push(label(env, horizon)?);
        }
        if chunk.is_none() || next == o.k {
            let req = InferRequest::new(env.observation(), &task, call_seed(seed, call));
            chunk = Some(model.infer(&req)?.actions);
            (next, call) = (0, call + 1);
        }
        // Keep the expert's memory on the states the model visits; its answer is not executed.
        let _ = env.expert_action();
        let step = env.step(chunk.as_ref().expect("a chunk was planned").action(next))?;
        next += 1;
        out.steps += 1;
        if step.done {
            out.success = step.success;
            break;
        }
    }
    Ok(out)
}

/// The expert as a fixed-`k` planner: every `k` steps it plans `k` actions in nominal mode from the
/// true state (a perfect model of the world without its noise, gain and drift) and they run open
/// loop. Its success bounds what any open-loop chunk planner reaches under fixed-`k` execution.
pub fn nominal_planner_episode(env: &mut BenchEnv, seed: u64, k: usize) -> tempo_core::Result<(bool, usize)> {
    env.reset(seed)?;
    let max = env.spec().max_steps;
    let mut steps = 0;
    while steps < max {
        let plan = label(env, k)?;
        for a in plan.actions.chunks_exact(tempo_adapters::suite::ACTION_DIM) {
            // The expert's memory follows the states the open-loop actions reach.
            let _ = env.expert_action();
            let out = env.step(a)?;
            steps += 1;
            if out.done {
                return Ok((out.success, steps));
            }
            if steps == max {
                break;
            }
        }
    }
    Ok((false, steps))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tempo_adapters::suite::{STATE_DIM, Setting};
    use tempo_core::{ActionChunk, ChunkOutput, ModelSpec, WorldActionModel};

    /// Plans zeros (the arm holds still) and counts its calls.
    struct Still(ModelSpec, std::sync::Arc<std::sync::atomic::AtomicUsize>);
    impl WorldActionModel for Still {
        fn spec(&self) -> &ModelSpec {
            &self.0
        }
        fn infer(&mut self, _req: &InferRequest<'_>) -> tempo_core::Result<ChunkOutput> {
            self.1.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            Ok(ChunkOutput::new(ActionChunk::new(vec![0.0; 32 * 5], 32, 5)?))
        }
    }

    fn opts(k: usize, stride: usize) -> DaggerOptions {
        DaggerOptions { model: PathBuf::new(), runtime: tempo_backends::Runtime::Ort, k, stride }
    }

    #[test]
    fn labels_are_the_experts_nominal_chunk_and_leave_the_environment_as_it_was() {
        let mut env = BenchEnv::new("pick_place", Setting::named("randomized").unwrap()).unwrap();
        env.reset(1_000_000_007).unwrap();
        let before = env.physics_state();
        let l = label(&mut env, 32).unwrap();
        assert_eq!(l.states.len(), 32 * STATE_DIM);
        assert_eq!(l.actions.len(), 32 * 5);
        assert_eq!(&l.states[..STATE_DIM], &env.observation().state[..]);
        assert_eq!(env.physics_state(), before, "the environment is restored");
        // The same branch again gives the same chunk: the expert's memory was restored too.
        assert_eq!(label(&mut env, 32).unwrap(), l);
        // The expert from the start of the branch, in nominal mode, plans the same actions.
        let snap = env.snapshot();
        env.set_nominal(true);
        let mut direct = Vec::new();
        for _ in 0..32 {
            let a = env.expert_action();
            direct.extend_from_slice(&a);
            env.step(&a).unwrap();
        }
        env.restore(&snap).unwrap();
        assert_eq!(direct, l.actions);
    }

    #[test]
    fn the_nominal_planner_solves_clean_reach_and_replans_every_k_steps() {
        let mut env = BenchEnv::new("reach", Setting::named("clean").unwrap()).unwrap();
        let (ok, steps) = nominal_planner_episode(&mut env, 1_000_000_001, 24).unwrap();
        assert!(ok, "clean reach is one free-space move");
        assert!(steps <= env.spec().max_steps);
        // With k = 1 it plans every step from the true state, as the closed-loop expert does.
        let (ok1, _) = nominal_planner_episode(&mut env, 1_000_000_001, 1).unwrap();
        assert!(ok1);
    }

    #[test]
    fn a_rollout_calls_every_k_steps_and_labels_every_stride_steps() {
        let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let mut model: BoxModel = Box::new(Still(ModelSpec::new("still", 5, 32, 24), calls.clone()));
        let mut env = BenchEnv::new("reach", Setting::named("clean").unwrap()).unwrap();
        let max = env.spec().max_steps;
        let r = rollout(&mut env, &mut model, 32, 1_000_000_001, &opts(24, 8)).unwrap();
        // Holding still never reaches the marker: the rollout runs to the step limit.
        assert!(!r.success);
        assert_eq!(r.steps, max);
        assert_eq!(r.labels.len(), max.div_ceil(8));
        assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), max.div_ceil(24));
        // The expert solves reach from the start, so the first label is a real chunk that moves.
        assert!(r.labels[0].actions.iter().any(|v| v.abs() > 0.1));
    }
}
