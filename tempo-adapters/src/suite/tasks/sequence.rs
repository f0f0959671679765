//! Cubes picked and placed one after the other with one routine, in a fixed order
//! (`two_in_bin`, `three_in_bin`, `sort_three`, `drawer_stow`).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::common::{Cube, uniform};
use crate::suite::expert::{PickAndPlace, PickTarget};
use crate::suite::setting::Setting;
use crate::suite::sim::Sim;

/// Puts `cube` near `xy`: first a yaw within `s.yaw_range`, then x and y offsets within
/// `spread` times `s.pose_range`.
pub fn scatter(
    sim: &mut Sim,
    rng: &mut ChaCha8Rng,
    s: &Setting,
    cube: &Cube,
    xy: [f64; 2],
    spread: [f64; 2],
) {
    let r = s.pose_range;
    let yaw = rng.random_range(-1.0..=1.0) * s.yaw_range;
    cube.place(sim, [xy[0] + uniform(rng, spread[0] * r), xy[1] + uniform(rng, spread[1] * r)], yaw);
}

/// [`scatter`]s every cube around its nominal position, in order, with the same `spread`.
pub fn scatter_all<const N: usize>(
    sim: &mut Sim,
    rng: &mut ChaCha8Rng,
    s: &Setting,
    cubes: &[Cube; N],
    nominal: [[f64; 2]; N],
    spread: [f64; 2],
) {
    for (cube, xy) in cubes.iter().zip(nominal) {
        scatter(sim, rng, s, cube, xy, spread);
    }
}

/// Two object slots mapped by progress (`out[..8]`): slot A is cube `a`, slot B cube `b`, zeros
/// where there is none.
pub fn observe_two(sim: &Sim, cubes: &[Cube], a: Option<usize>, b: Option<usize>, out: &mut [f32]) {
    out[..8].fill(0.0);
    if let Some(a) = a {
        cubes[a].observe(sim, &mut out[..4]);
    }
    if let Some(b) = b {
        cubes[b].observe(sim, &mut out[4..8]);
    }
}

/// The expert's side: one [`PickAndPlace`] routine that works on one cube at a time.
#[derive(Debug, Clone, Copy, Default)]
pub struct PickSequence {
    routine: PickAndPlace,
    current: usize,
}

impl PickSequence {
    /// Starts over at cube `i`.
    pub fn start_at(&mut self, i: usize) {
        self.routine.reset();
        self.current = i;
    }

    /// The cube to work on. It switches to `next` (the first cube still to handle) only once the
    /// routine has let go and risen: moving on while the hand is still low would sweep the
    /// fingers through the cube just placed. `None` once the routine is done and no cube is left.
    pub fn select(&mut self, next: Option<usize>) -> Option<usize> {
        if self.routine.done() {
            self.start_at(next?);
        }
        Some(self.current)
    }

    /// The next action on the selected cube `cube`: grasped with the hand yaw that `hand_yaw`
    /// gives for the cube's yaw and released with the tool point at `place`.
    pub fn step(&mut self, sim: &Sim, cube: &Cube, hand_yaw: fn(f64) -> f64, place: [f64; 3]) -> [f32; 5] {
        let target = PickTarget {
            obj: cube.pos(sim),
            yaw: hand_yaw(cube.yaw(sim)),
            grasp_dz: 0.002,
            held: cube.held(sim),
            place,
            carry_z: 0.14,
        };
        self.routine.step(sim, &target)
    }
}
