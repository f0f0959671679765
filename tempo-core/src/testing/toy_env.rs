//! The toy environment.

use std::sync::{Arc, Mutex};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::geometry::{Geometry, ToyParams, ToyTask};
use super::normal;
use super::oracle::OracleMonitor;
use super::state::{SharedState, ToyState, lock};
use crate::environment::{Environment, StepOutcome};
use crate::error::{Error, Result};
use crate::observation::Observation;
use crate::spec::{EnvSpec, TaskInfo};

/// Seeds used to measure `T_bar` from expert episodes; evaluation seeds should avoid them.
pub const DEMO_SEEDS: std::ops::Range<u64> = 1_000_000..1_000_032;

/// The toy task as an [`Environment`]. Observation state: `[x, y, gap_y, goal_x, goal_y]`, positions
/// with observation noise. Actions: a 2-D displacement, clipped to 0.03 per step.
pub struct ToyEnv {
    params: ToyParams,
    spec: EnvSpec,
    obs: Observation,
    state: SharedState,
    rng: ChaCha8Rng,
    push_at: Option<usize>,
    step: usize,
}

impl ToyEnv {
    /// The preset of `task` in `setting` (`clean` or `randomized`).
    pub fn new(task: ToyTask, setting: &str) -> Self {
        Self::with_params(task, setting, ToyParams::preset(task, setting))
    }

    /// A toy with explicit knobs. `T_bar` is measured from closed-loop expert episodes on
    /// [`DEMO_SEEDS`].
    pub fn with_params(task: ToyTask, setting: &str, params: ToyParams) -> Self {
        let geometry = Geometry { gap_y: 0.0, gap_half: params.gap_half };
        let state = ToyState { geometry, pos: [0.0; 2], start_remaining: 1.0, done: false, success: false };
        let info = TaskInfo::new(task.id(), task.instruction(), setting, 1.0);
        let mut env = ToyEnv {
            params,
            spec: EnvSpec::new(info, 5, 2, 300),
            obs: Observation::new(vec![0.0; 5], task.id(), task.instruction()),
            state: Arc::new(Mutex::new(state)),
            rng: ChaCha8Rng::seed_from_u64(0),
            push_at: None,
            step: 0,
        };
        env.spec.task.t_bar = env.measure_t_bar();
        env
    }

    /// Overrides the task's `T_bar` (tests of bad input).
    pub fn set_t_bar(&mut self, t_bar: f32) {
        self.spec.task.t_bar = t_bar;
    }

    /// The knobs.
    pub fn params(&self) -> &ToyParams {
        &self.params
    }

    /// An oracle monitor that reads this environment's true state.
    pub fn oracle(&self) -> OracleMonitor {
        OracleMonitor::new(self.state.clone())
    }

    /// True progress now, in [0, 1].
    pub fn progress(&self) -> f32 {
        let s = lock(&self.state);
        if s.success { 1.0 } else { s.progress_at(s.pos) }
    }

    /// The true position.
    pub fn position(&self) -> [f32; 2] {
        lock(&self.state).pos
    }

    /// Mean length of closed-loop expert episodes (the expert acts on the true state, every step).
    fn measure_t_bar(&mut self) -> f32 {
        let mut total = 0usize;
        for seed in DEMO_SEEDS {
            self.reset_state(seed);
            let mut steps = 0;
            loop {
                let s = *lock(&self.state);
                let a = s.geometry.expert_action(s.pos);
                let o = self.apply(&a);
                steps += 1;
                if o.done || steps >= self.spec.max_steps {
                    break;
                }
            }
            total += steps;
        }
        total as f32 / DEMO_SEEDS.count() as f32
    }

    fn reset_state(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        let p = self.params;
        let gap_y = self.rng.random_range(-1.0f32..=1.0) * p.gap_jitter;
        let geometry = Geometry { gap_y, gap_half: p.gap_half };
        let pos = [normal(&mut self.rng) * p.init_noise, normal(&mut self.rng) * p.init_noise];
        self.push_at = (p.push > 0.0).then(|| self.rng.random_range(20..60));
        self.step = 0;
        *lock(&self.state) =
            ToyState { geometry, pos, start_remaining: geometry.remaining(pos), done: false, success: false };
        self.observe();
    }

    fn observe(&mut self) {
        let s = *lock(&self.state);
        let n = self.params.obs_noise;
        let g = s.geometry.goal();
        let noisy = [
            s.pos[0] + n * normal(&mut self.rng),
            s.pos[1] + n * normal(&mut self.rng),
            s.geometry.gap_y + n * normal(&mut self.rng),
            g[0],
            g[1],
        ];
        self.obs.state.copy_from_slice(&noisy);
        self.obs.step = self.step;
    }

    fn apply(&mut self, action: &[f32]) -> StepOutcome {
        let p = self.params;
        let noise = [p.process_noise * normal(&mut self.rng), p.process_noise * normal(&mut self.rng)];
        let push = if self.push_at == Some(self.step) {
            let angle = self.rng.random_range(0.0..std::f32::consts::TAU);
            [p.push * angle.cos(), p.push * angle.sin()]
        } else {
            [0.0, 0.0]
        };
        self.step += 1;
        let outcome = {
            let mut s = lock(&self.state);
            let before = s.progress_at(s.pos);
            let moved = s.geometry.step(s.pos, action);
            let pos = [moved.pos[0] + noise[0] + push[0], moved.pos[1] + noise[1] + push[1]];
            s.pos = pos;
            let collided = moved.collided || s.geometry.in_wall(pos);
            s.success = !collided && s.geometry.at_goal(pos);
            s.done = collided || s.success;
            let after = if s.success { 1.0 } else { s.progress_at(pos) };
            StepOutcome {
                reward: after - before,
                done: s.done,
                success: s.success,
                stage: s.geometry.stage(pos),
            }
        };
        self.observe();
        outcome
    }
}

impl Environment for ToyEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<()> {
        self.reset_state(seed);
        Ok(())
    }

    fn observation(&self) -> &Observation {
        &self.obs
    }

    fn step(&mut self, action: &[f32]) -> Result<StepOutcome> {
        if action.len() != 2 {
            return Err(Error::Shape {
                what: "toy action".into(),
                expected: 2,
                got: action.len(),
                hint: "toy actions are (dx, dy)",
            });
        }
        crate::error::check_finite("toy action", action)?;
        if lock(&self.state).done {
            return Err(Error::config("episode", "stepped after it ended: call reset first"));
        }
        Ok(self.apply(action))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_episode() {
        let mut a = ToyEnv::new(ToyTask::Thread, "randomized");
        let mut b = ToyEnv::new(ToyTask::Thread, "randomized");
        a.reset(5).unwrap();
        b.reset(5).unwrap();
        for _ in 0..40 {
            let oa = a.step(&[0.03, 0.0]).unwrap();
            let ob = b.step(&[0.03, 0.0]).unwrap();
            assert_eq!(oa, ob);
            assert_eq!(a.observation(), b.observation());
        }
        b.reset(6).unwrap();
        a.reset(5).unwrap();
        assert_ne!(a.observation(), b.observation());
    }

    #[test]
    fn t_bar_is_the_expert_length() {
        let env = ToyEnv::new(ToyTask::Traverse, "clean");
        let t = env.spec().task.t_bar;
        assert!((70.0..76.0).contains(&t), "T_bar = {t}");
    }

    #[test]
    fn hitting_the_wall_fails_and_bad_actions_are_errors() {
        let mut env = ToyEnv::new(ToyTask::Thread, "clean");
        env.reset(1).unwrap();
        let mut last = None;
        for _ in 0..100 {
            // Straight along y = 0.3: well outside the gap.
            let p = env.position();
            let o = env.step(&[0.03, (0.3 - p[1]).clamp(-0.03, 0.03)]).unwrap();
            if o.done {
                last = Some(o);
                break;
            }
        }
        let o = last.expect("the wall ends the episode");
        assert!(!o.success && o.stage.hard);
        assert!(env.step(&[0.0, 0.0]).is_err(), "stepping after the end");
        env.reset(2).unwrap();
        assert!(matches!(env.step(&[0.0]), Err(Error::Shape { .. })));
        assert!(matches!(env.step(&[f32::NAN, 0.0]), Err(Error::NonFinite { .. })));
    }
}
