//! The privileged planner: a [`WorldActionModel`] of controlled strength that plans every chunk
//! from the simulator's true state.
//!
//! A learned WAM sees only the observation. The planner is a measuring instrument instead: every
//! call copies the full simulator state (physics, the expert's memory, the noise stream) into a
//! scratch environment, runs the scripted expert in nominal mode for [`HORIZON`] steps (what
//! `tempo experts --open-loop` plans) and returns those actions, degraded by a seeded model whose
//! one parameter is the planner's `strength` (1: the expert's chunk untouched; lower: worse).
//!
//! The simulator state reaches the planner through a privileged channel that stays out of the
//! [`WorldActionModel`] trait: [`privileged_pair`] builds a [`PrivilegedEnv`] and its [`Planner`]
//! around one shared environment, and only that pair can read it; no other model, and no request,
//! carries the state. Every table and plot marks a planner backbone as privileged.
//!
//! The degradation (per call, from the call's seed; late actions of a chunk are the unreliable
//! ones, more so on the task's hard stages, as in the paper's Fig. 1): with `w = 1 - strength` and
//! `h_j` = [`HARD_GAIN`] on hard stages of the nominal branch and 1 on easy ones, each of the four
//! motion values of action `j` (`dx, dy, dz, dyaw`; the gripper is left exact) gets a bias that
//! walks, `b_j = b_{j-1} + w SIGMA_WALK h_j N(0, 1)` (`b_{-1} = 0`), plus noise that grows along the
//! chunk, `w SIGMA_NOISE h_j (j / H) N(0, 1)`; values are clipped to the action range [-1, 1].
//! Samples (for AAC) are independent draws of the same degradation around the same nominal chunk.
//! The planner has no attention map: Auto-Horizon is refused when the executor is built.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tempo_core::{
    ActionChunk, ChunkOutput, EnvSpec, Environment, Error, InferRequest, ModelSpec, Observation, Result,
    StepOutcome, WorldActionModel,
};

use super::env::{ACTION_DIM, BenchEnv, SuiteTask};
use super::setting::Setting;

/// Actions per chunk (the FastWAM-style stand-in's).
pub const HORIZON: usize = 32;
/// The default execution horizon (fixed-24, as FastWAM runs on RoboTwin).
pub const DEFAULT_EXECUTION: usize = 24;
/// Samples one call can return (AAC draws 5).
pub const MAX_SAMPLES: usize = 8;
/// Per-step standard deviation of the bias walk at strength 0, in action units.
pub const SIGMA_WALK: f64 = 0.05;
/// Standard deviation of the per-action noise at the chunk's end at strength 0, in action units.
pub const SIGMA_NOISE: f64 = 0.2;
/// How much faster errors grow on hard stages.
pub const HARD_GAIN: f64 = 3.0;
/// Motion values per action (`dx, dy, dz, dyaw`); the gripper is not degraded.
const MOTION_DIMS: usize = 4;
/// Mixed into the call seed for the degradation's random stream.
const DEGRADE_STREAM: u64 = 0x9a7e_d1a9_0000_0001;

/// The planner's one parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerParams {
    /// 1: every chunk is the expert's nominal plan; 0: the weakest planner (see the module docs).
    pub strength: f64,
}

impl PlannerParams {
    /// Checks `strength` (in [0, 1]).
    pub fn new(strength: f64) -> Result<Self> {
        if !(strength.is_finite() && (0.0..=1.0).contains(&strength)) {
            return Err(Error::config(
                "planner.strength",
                format!("= {strength}: must be in [0, 1] (1: the expert's chunks untouched, 0: the weakest)"),
            ));
        }
        Ok(PlannerParams { strength })
    }

    /// The model name reports use: `planner` at full strength, `planner(strength=S)` otherwise.
    pub fn name(&self) -> String {
        if self.strength == 1.0 { "planner".into() } else { format!("planner(strength={})", self.strength) }
    }
}

impl Default for PlannerParams {
    fn default() -> Self {
        PlannerParams { strength: 1.0 }
    }
}

/// The environment the pair shares.
type Shared = Arc<Mutex<BenchEnv>>;

fn lock(env: &Shared) -> MutexGuard<'_, BenchEnv> {
    // A panic while stepping leaves a consistent BenchEnv (every step either ran or did not).
    env.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The TempoBench environment of `task` in `setting` with the planner that reads it.
pub fn privileged_pair(
    task: Arc<SuiteTask>,
    setting: Setting,
    params: PlannerParams,
) -> Result<(PrivilegedEnv, Planner)> {
    let params = PlannerParams::new(params.strength)?;
    let env = BenchEnv::with_task(task.clone(), setting.clone())?;
    let scratch = BenchEnv::with_task(task, setting)?;
    let spec = env.spec().clone();
    let obs = env.observation().clone();
    let shared = Arc::new(Mutex::new(env));
    let model_spec =
        ModelSpec::new(params.name(), ACTION_DIM, HORIZON, DEFAULT_EXECUTION).with_max_samples(MAX_SAMPLES);
    Ok((
        PrivilegedEnv { env: shared.clone(), spec, obs },
        Planner { env: shared, scratch, spec: model_spec, params },
    ))
}

/// A TempoBench environment whose state its [`Planner`] can read. Before every step it asks the
/// scripted expert for its action (and discards it), so that the expert's memory follows the
/// states the executed actions reach, as the open-loop planner of `tempo experts` does.
pub struct PrivilegedEnv {
    env: Shared,
    spec: EnvSpec,
    obs: Observation,
}

/// Copies `env`'s observation into `obs` (same task, so same sizes: no allocation).
fn sync(obs: &mut Observation, env: &BenchEnv) {
    let o = env.observation();
    obs.state.copy_from_slice(&o.state);
    obs.step = o.step;
}

impl Environment for PrivilegedEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<()> {
        let mut env = lock(&self.env);
        env.reset(seed)?;
        sync(&mut self.obs, &env);
        Ok(())
    }

    fn observation(&self) -> &Observation {
        &self.obs
    }

    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        let mut env = lock(&self.env);
        let _ = env.expert_action();
        let out = env.step(action)?;
        sync(&mut self.obs, &env);
        Ok(out)
    }
}

/// The planner of a [`privileged_pair`].
pub struct Planner {
    env: Shared,
    scratch: BenchEnv,
    spec: ModelSpec,
    params: PlannerParams,
}

impl Planner {
    /// Its strength.
    pub fn params(&self) -> PlannerParams {
        self.params
    }

    /// The expert's nominal chunk from the shared environment's state, and whether each step of it
    /// is in a hard stage. The shared environment is not touched.
    fn nominal(&mut self) -> Result<(Vec<f32>, Vec<bool>)> {
        let snap = lock(&self.env).snapshot();
        self.scratch.restore(&snap)?;
        self.scratch.set_nominal(true);
        let mut actions = Vec::with_capacity(HORIZON * ACTION_DIM);
        let mut hard = Vec::with_capacity(HORIZON);
        if !self.scratch.is_done() {
            for _ in 0..HORIZON {
                hard.push(self.scratch.stage().hard);
                let a = self.scratch.expert_action();
                actions.extend_from_slice(&a);
                if self.scratch.step(&a)?.done {
                    break;
                }
            }
        }
        if actions.is_empty() {
            // The episode already ended: any chunk will do (the executor will not run it).
            actions.resize(ACTION_DIM, 0.0);
            hard.push(false);
        }
        Ok((actions, hard))
    }
}

/// `nominal` degraded at `strength` with the stream of `seed` (see the module docs).
pub fn degrade(nominal: &[f32], hard: &[bool], strength: f64, seed: u64) -> Vec<f32> {
    let w = 1.0 - strength;
    let mut out = nominal.to_vec();
    if w <= 0.0 {
        return out;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ DEGRADE_STREAM);
    let mut bias = [0f64; MOTION_DIMS];
    let h = hard.len() as f64;
    for (j, (a, &hard)) in out.chunks_exact_mut(ACTION_DIM).zip(hard).enumerate() {
        let gain = if hard { HARD_GAIN } else { 1.0 };
        let late = j as f64 / h;
        for (v, b) in a[..MOTION_DIMS].iter_mut().zip(&mut bias) {
            *b += w * SIGMA_WALK * gain * super::normal(&mut rng);
            let noise = w * SIGMA_NOISE * gain * late * super::normal(&mut rng);
            *v = (*v as f64 + *b + noise).clamp(-1.0, 1.0) as f32;
        }
    }
    out
}

impl WorldActionModel for Planner {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let (nominal, hard) = self.nominal()?;
        let h = hard.len();
        let n = req.num_samples.clamp(1, MAX_SAMPLES);
        let draw = |i: usize| {
            let seed = tempo_core::call_seed(req.seed, i);
            ActionChunk::new(degrade(&nominal, &hard, self.params.strength, seed), h, ACTION_DIM)
        };
        let actions = draw(0)?;
        let samples = (1..n).map(draw).collect::<Result<Vec<_>>>()?;
        Ok(ChunkOutput::new(actions).with_samples(samples))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(task: &str, setting: &str, strength: f64) -> (PrivilegedEnv, Planner) {
        let task = SuiteTask::load(task).unwrap();
        privileged_pair(task, Setting::named(setting).unwrap(), PlannerParams::new(strength).unwrap())
            .unwrap()
    }

    #[test]
    fn a_bad_strength_names_the_valid_range() {
        for s in [-0.1, 1.5, f64::NAN] {
            let e = PlannerParams::new(s).unwrap_err().to_string();
            assert!(e.contains("planner.strength") && e.contains("[0, 1]"), "{e}");
        }
        assert_eq!(PlannerParams::new(1.0).unwrap().name(), "planner");
        assert_eq!(PlannerParams::new(0.5).unwrap().name(), "planner(strength=0.5)");
    }

    #[test]
    fn full_strength_returns_the_experts_nominal_chunk_and_leaves_the_world_alone() {
        let (mut env, mut planner) = pair("pick_place", "randomized", 1.0);
        env.reset(7).unwrap();
        let before = lock(&env.env).physics_state();
        let req_obs = env.observation().clone();
        let task = env.spec().task.clone();
        let out = planner.infer(&InferRequest::new(&req_obs, &task, 3).with_samples(3)).unwrap();
        assert_eq!(out.actions.horizon(), HORIZON);
        assert_eq!(out.num_samples(), 3);
        assert!(out.samples.iter().all(|s| s == &out.actions), "no degradation at strength 1");
        assert_eq!(lock(&env.env).physics_state(), before, "planning does not move the world");
        // The same chunk, planned directly from a snapshot in nominal mode.
        let mut direct = BenchEnv::new("pick_place", Setting::named("randomized").unwrap()).unwrap();
        direct.restore(&lock(&env.env).snapshot()).unwrap();
        direct.set_nominal(true);
        for j in 0..HORIZON {
            let a = direct.expert_action();
            assert_eq!(out.actions.action(j), &a[..], "step {j}");
            direct.step(&a).unwrap();
        }
    }

    #[test]
    fn degradation_grows_along_the_chunk_is_seeded_and_keeps_the_gripper() {
        let nominal = vec![0.0f32; HORIZON * ACTION_DIM];
        let easy = vec![false; HORIZON];
        let hard = vec![true; HORIZON];
        let a = degrade(&nominal, &easy, 0.5, 11);
        assert_eq!(a, degrade(&nominal, &easy, 0.5, 11), "same seed, same draw");
        assert_ne!(a, degrade(&nominal, &easy, 0.5, 12));
        assert!(a.chunks_exact(ACTION_DIM).all(|x| x[4] == 0.0), "the gripper is exact");
        // Mean absolute error over many draws: late actions err more than early ones, and hard
        // stages more than easy ones.
        let err = |hard: &[bool], range: std::ops::Range<usize>| {
            let mut s = 0.0;
            for seed in 0..200 {
                let d = degrade(&nominal, hard, 0.0, seed);
                for j in range.clone() {
                    s += d[j * ACTION_DIM..j * ACTION_DIM + 4].iter().map(|v| v.abs() as f64).sum::<f64>();
                }
            }
            s
        };
        assert!(err(&easy, 24..32) > 2.0 * err(&easy, 0..8));
        assert!(err(&hard, 0..8) > 2.0 * err(&easy, 0..8));
    }

    #[test]
    fn an_episode_is_deterministic_per_seed() {
        let run = |strength: f64, seed: u64| {
            let (mut env, mut planner) = pair("push", "randomized", strength);
            env.reset(seed).unwrap();
            let task = env.spec().task.clone();
            let mut trace = Vec::new();
            for call in 0..4 {
                let obs = env.observation().clone();
                let out = planner
                    .infer(&InferRequest::new(&obs, &task, tempo_core::call_seed(seed, call)))
                    .unwrap();
                for j in 0..12.min(out.actions.horizon()) {
                    trace.extend_from_slice(out.actions.action(j));
                    if env.step(out.actions.action(j)).unwrap().done {
                        return trace;
                    }
                }
            }
            trace.extend_from_slice(&env.observation().state);
            trace
        };
        assert_eq!(run(0.6, 5), run(0.6, 5));
        assert_ne!(run(0.6, 5), run(0.6, 6));
        assert_ne!(run(0.6, 5), run(1.0, 5));
    }

    #[test]
    fn the_full_strength_planner_solves_clean_reach_open_loop() {
        let (mut env, mut planner) = pair("reach", "clean", 1.0);
        env.reset(3).unwrap();
        let task = env.spec().task.clone();
        let mut calls = 0;
        'episode: while env.observation().step < env.spec().max_steps {
            let obs = env.observation().clone();
            let out = planner.infer(&InferRequest::new(&obs, &task, calls)).unwrap();
            calls += 1;
            for j in 0..out.actions.horizon() {
                let o = env.step(out.actions.action(j)).unwrap();
                if o.done {
                    assert!(o.success);
                    break 'episode;
                }
            }
        }
        assert!(lock(&env.env).success(), "clean reach is one free-space move");
    }
}
