//! Closed-loop rollouts of the scripted experts (statistics and demonstrations).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Environment, Result};

use super::env::{ACTION_DIM, BenchEnv, STATE_DIM};

/// Action values the DART perturbation moves: the motion deltas `dx, dy, dz, dyaw` (not the gripper).
const MOTION_DIMS: usize = 4;
/// Mixed into the episode seed for the perturbation's own random stream, so that a perturbed
/// episode starts from the same scene as the unperturbed one.
const PERTURB_STREAM: u64 = 0x0da7_5eed;

/// One expert episode: outcome and, when recorded, every frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExpertEpisode {
    /// Seed it ran with.
    pub seed: u64,
    /// Whether it succeeded.
    pub success: bool,
    /// Actions executed.
    pub steps: usize,
    /// Observation states before each action (`steps * STATE_DIM`), when recorded.
    pub states: Vec<f32>,
    /// Actions (`steps * ACTION_DIM`), when recorded.
    pub actions: Vec<f32>,
    /// Stage label of each step (after the action), when recorded.
    pub stages: Vec<String>,
}

/// Runs the expert for one episode seeded `seed`; records frames when `record`.
pub fn expert_episode(env: &mut BenchEnv, seed: u64, record: bool) -> Result<ExpertEpisode> {
    expert_episode_with(env, seed, record, 0.0, |_| Ok(()))
}

/// [`expert_episode`], calling `before_step` on the environment before every action (to capture
/// an image of the frame, say).
///
/// `perturb > 0` runs the episode DART-style: each executed action is the expert's plus Gaussian
/// noise of that standard deviation on the motion values, while the recorded action stays the
/// expert's, so the demonstrations show how the expert corrects a drift. The noise has its own
/// random stream from `seed`; `perturb = 0` is the plain expert.
pub fn expert_episode_with(
    env: &mut BenchEnv,
    seed: u64,
    record: bool,
    perturb: f64,
    mut before_step: impl FnMut(&mut BenchEnv) -> Result<()>,
) -> Result<ExpertEpisode> {
    env.reset(seed)?;
    let max = env.spec().max_steps;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ PERTURB_STREAM);
    let mut ep = ExpertEpisode { seed, ..ExpertEpisode::default() };
    if record {
        ep.states.reserve(max * STATE_DIM);
        ep.actions.reserve(max * ACTION_DIM);
    }
    let mut executed = [0f32; ACTION_DIM];
    while ep.steps < max {
        before_step(env)?;
        let a = env.expert_action();
        if record {
            ep.states.extend_from_slice(&env.observation().state);
            ep.actions.extend_from_slice(&a);
        }
        executed.copy_from_slice(&a);
        if perturb > 0.0 {
            for v in &mut executed[..MOTION_DIMS] {
                *v += (perturb * super::normal(&mut rng)) as f32;
            }
        }
        let o = env.step(&executed)?;
        ep.steps += 1;
        if record {
            ep.stages.push(o.stage.name.to_string());
        }
        if o.done {
            ep.success = o.success;
            break;
        }
    }
    Ok(ep)
}
