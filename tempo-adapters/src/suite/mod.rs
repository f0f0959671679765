//! TempoBench: a MuJoCo manipulation suite with easy free-space stages and hard contact-rich ones.
//!
//! See [`env::ACTION_DIM`] and [`env::STATE_DIM`] for the action and observation layout, [`Setting`]
//! for the `clean` and `randomized` settings and [`task::all`] for the tasks.

#[cfg(feature = "renderer")]
pub mod camera;
pub mod env;
pub mod expert;
pub mod planner;
pub mod profile;
pub mod reference;
pub mod rollout;
pub mod scene;
pub mod setting;
pub mod sim;
pub mod task;
mod tasks;
pub mod warnings;

pub use env::{ACTION_DIM, BenchEnv, STATE_DIM, SuiteTask};
pub use rollout::{ExpertEpisode, Perturbation, expert_episode, expert_episode_with};
pub use setting::{Push, Setting};
pub use task::{DEMO_SEEDS, TaskDef, all, find, known_by};

/// A standard normal draw (Box-Muller).
pub(crate) fn normal(rng: &mut impl rand::Rng) -> f64 {
    use rand::RngExt;
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    tempo_core::normal::box_muller(u1, rng.random()).0
}
