//! Closed-loop rollouts of the scripted experts (statistics and demonstrations).

use tempo_core::{Environment, Result};

use super::env::{ACTION_DIM, BenchEnv, STATE_DIM};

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
    expert_episode_with(env, seed, record, |_| Ok(()))
}

/// [`expert_episode`], calling `before_step` on the environment before every action (to capture
/// an image of the frame, say).
pub fn expert_episode_with(
    env: &mut BenchEnv,
    seed: u64,
    record: bool,
    mut before_step: impl FnMut(&mut BenchEnv) -> Result<()>,
) -> Result<ExpertEpisode> {
    env.reset(seed)?;
    let max = env.spec().max_steps;
    let mut ep = ExpertEpisode { seed, ..ExpertEpisode::default() };
    if record {
        ep.states.reserve(max * STATE_DIM);
        ep.actions.reserve(max * ACTION_DIM);
    }
    while ep.steps < max {
        before_step(env)?;
        let a = env.expert_action();
        if record {
            ep.states.extend_from_slice(&env.observation().state);
            ep.actions.extend_from_slice(&a);
        }
        let o = env.step(&a)?;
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
