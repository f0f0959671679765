//! Closed-loop rollouts of the scripted experts (statistics and demonstrations).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Environment, Result};

use super::env::{ACTION_DIM, BenchEnv, STATE_DIM};

/// Action values a perturbation moves: the motion deltas `dx, dy, dz, dyaw` (not the gripper).
const MOTION_DIMS: usize = 4;
/// Mixed into the episode seed for the perturbation's own random stream, so that a perturbed
/// episode starts from the same scene as the unperturbed one.
const PERTURB_STREAM: u64 = 0x0da7_5eed;

/// How a demonstration leaves the expert's path: Gaussian noise on the executed motion values,
/// while the recorded action stays the expert's at the state reached.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Perturbation {
    /// Standard deviation of the noise, in action units (0: the plain expert).
    pub sigma: f64,
    /// 0: every step is perturbed (DART). `M > 0`: `M` consecutive steps from a start drawn in
    /// `0..t_bar` (the task's mean demonstration length) are perturbed and only the steps after
    /// them are recorded: a recovery demonstration, whose every recorded action chunk is the clean
    /// expert's from a state off its path.
    pub burst: usize,
}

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
    /// The first recorded step (0 unless a perturbation burst came before it).
    pub start: usize,
}

/// Runs the expert for one episode seeded `seed`; records frames when `record`.
pub fn expert_episode(env: &mut BenchEnv, seed: u64, record: bool) -> Result<ExpertEpisode> {
    expert_episode_with(env, seed, record, Perturbation::default(), |_| Ok(()))
}

/// [`expert_episode`] under `perturb`, calling `before_step` on the environment before every
/// recorded action (to capture an image of the frame, say). The noise has its own random stream
/// from `seed`.
pub fn expert_episode_with(
    env: &mut BenchEnv,
    seed: u64,
    record: bool,
    perturb: Perturbation,
    mut before_step: impl FnMut(&mut BenchEnv) -> Result<()>,
) -> Result<ExpertEpisode> {
    use rand::RngExt;
    env.reset(seed)?;
    let max = env.spec().max_steps;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ PERTURB_STREAM);
    let noisy = if perturb.sigma <= 0.0 {
        0..0
    } else if perturb.burst == 0 {
        0..max
    } else {
        let t_bar = env.spec().task.t_bar.max(1.0) as usize;
        let from = rng.random_range(0..t_bar);
        from..from + perturb.burst
    };
    let start = if perturb.burst > 0 { noisy.end } else { 0 };
    let mut ep = ExpertEpisode { seed, start, ..ExpertEpisode::default() };
    if record {
        ep.states.reserve(max * STATE_DIM);
        ep.actions.reserve(max * ACTION_DIM);
    }
    let mut executed = [0f32; ACTION_DIM];
    while ep.steps < max {
        let recorded = ep.steps >= start;
        if recorded {
            before_step(env)?;
        }
        let a = env.expert_action();
        if record && recorded {
            ep.states.extend_from_slice(&env.observation().state);
            ep.actions.extend_from_slice(&a);
        }
        executed.copy_from_slice(&a);
        if noisy.contains(&ep.steps) {
            for v in &mut executed[..MOTION_DIMS] {
                *v += (perturb.sigma * super::normal(&mut rng)) as f32;
            }
        }
        let o = env.step(&executed)?;
        ep.steps += 1;
        if record && recorded {
            ep.stages.push(o.stage.name.to_string());
        }
        if o.done {
            // A recovery demonstration that ended before its recording began records nothing.
            ep.success = o.success && ep.steps > start;
            break;
        }
    }
    Ok(ep)
}
