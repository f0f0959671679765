//! Test doubles (feature `testing`): a scripted 2-D toy task with an easy and a hard stage, a mock
//! WAM whose chunks degrade with depth, and an oracle monitor that reads the true progress.
//!
//! The toy: a point starts near the origin, travels in free space (stage `transport`, easy) to a
//! wall, threads a gap in it (stage `thread`, hard: touching the wall fails the episode) and stops
//! at a goal behind it (stage `approach`, easy). Two tasks differ in the gap's width
//! ([`ToyTask::Traverse`]: wide, [`ToyTask::Thread`]: narrow); two settings in noise
//! (`clean`: small initial-pose noise; `randomized`: wider initial poses and gap positions, process
//! and observation noise, and one random push mid-episode).
//!
//! [`MockWam`] plans a chunk open loop from the observed state, like an expert that cannot see the
//! future: every planned step carries a bias drawn per call, small in free space and larger near
//! the wall, so long open-loop prefixes drift off the gap. [`OracleMonitor`] simulates the
//! candidate slice from the true state with the nominal dynamics.

pub mod fuzz;
mod geometry;
mod mock_wam;
mod oracle;
mod state;
mod toy_env;

pub use geometry::{Geometry, ToyParams, ToyTask};
pub use mock_wam::MockWam;
pub use oracle::OracleMonitor;
pub use toy_env::{DEMO_SEEDS, ToyEnv};

use rand::RngExt;

/// A standard normal draw (Box-Muller), so the toy needs no distribution crate. In `f32`, unlike
/// [`crate::normal::box_muller`]: the golden trace is recorded with this arithmetic.
pub(crate) fn normal(rng: &mut impl rand::Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}
