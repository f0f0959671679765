//! `three_in_bin`: put the red, the blue and the yellow cube into a wide bin, one after the other.
//!
//! The observation maps its two object slots by progress: slot A is the next cube still outside
//! the bin (in the order red, blue, yellow), slot B the one after it (0 when only one is left),
//! and the goal is where slot A's cube goes: its own place on the bin's floor (the bin's centre
//! once all three are in).

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::{Cube, bin_xml, carry_stage, in_bin, uniform};
use super::sequence::{PickSequence, observe_two, scatter_all};
use crate::suite::expert::{OPEN, grasp_yaw, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::Sim;
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "three_in_bin",
    instruction: "put the red, the blue and the yellow cube into the bin",
    long: true,
    max_steps: 540,
    t_bar: 317.2,
    objects,
    bind,
};

/// Inner half-width and wall height of the bin (wide enough for three cubes side by side).
const INNER: f64 = 0.1;
const WALL: f64 = 0.04;
/// Release points along the bin's x axis, one per cube: across the fingers' opening direction,
/// so the open fingers come down beside the cubes already placed, not onto them.
const SLOTS: [f64; 3] = [-0.058, 0.0, 0.058];
/// Nominal table positions of the cubes and the bin.
const CUBES: [[f64; 2]; 3] = [[-0.14, -0.04], [0.02, -0.18], [-0.24, 0.12]];
const BIN: [f64; 2] = [0.15, 0.12];

fn objects() -> String {
    format!(
        "{}\n{}\n{}\n{}",
        Cube::xml("cube_a", CUBES[0], "0.8 0.25 0.2 1"),
        Cube::xml("cube_b", CUBES[1], "0.2 0.3 0.85 1"),
        Cube::xml("cube_c", CUBES[2], "0.9 0.8 0.15 1"),
        bin_xml(BIN, INNER, WALL),
    )
}

#[derive(Clone)]
struct Bin {
    cubes: [Cube; 3],
    bodies: [usize; 3],
    bin: [f64; 3],
    picks: PickSequence,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let cubes = [Cube::bind(model, "cube_a")?, Cube::bind(model, "cube_b")?, Cube::bind(model, "cube_c")?];
    Ok(Box::new(Bin { bodies: cubes.map(|c| c.body), cubes, bin: [0.0; 3], picks: PickSequence::default() }))
}

impl Bin {
    /// The first cube from `from` on still to be handled.
    fn left(&self, sim: &Sim, from: usize) -> Option<usize> {
        (from..3).find(|&i| !in_bin(sim, &self.cubes[i], self.bin, INNER, WALL))
    }

    /// Where cube `i` is released: its own third of the bin.
    fn slot(&self, i: usize, half: f64) -> [f64; 3] {
        [self.bin[0] + SLOTS[i], self.bin[1], half + 0.015]
    }
}

impl TaskLogic for Bin {
    fn objects(&self) -> &[usize] {
        &self.bodies
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        scatter_all(sim, rng, s, &self.cubes, CUBES, [0.05, 0.04]);
        self.bin = [BIN[0] + uniform(rng, 0.05 * r), BIN[1] + uniform(rng, 0.05 * r), 0.0];
        sim.data.mocap_pos_mut()[0] = self.bin;
        sim.forward();
        self.picks.start_at(0);
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let a = self.left(sim, 0);
        observe_two(sim, &self.cubes, a, a.and_then(|a| self.left(sim, a + 1)), out);
        let goal = a.map_or(self.bin, |i| [self.bin[0] + SLOTS[i], self.bin[1], 0.0]);
        out[8..11].copy_from_slice(&goal.map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        self.left(sim, 0).is_none()
    }

    fn failed(&self, sim: &Sim) -> bool {
        self.cubes.iter().any(|c| c.fell(sim))
    }

    fn stage(&self, sim: &Sim) -> Stage {
        let next = self.left(sim, 0).unwrap_or(2);
        let slot = [self.bin[0] + SLOTS[next], self.bin[1], 0.0];
        carry_stage(sim, &self.cubes[next], slot)
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        match self.picks.select(self.left(sim, 0)) {
            Some(i) => {
                let place = self.slot(i, self.cubes[i].half(sim));
                self.picks.step(sim, &self.cubes[i], grasp_yaw, place)
            }
            None => toward(sim, [self.bin[0], self.bin[1], 0.16], 0.0, OPEN),
        }
    }

    fn pushable(&self) -> Option<usize> {
        // The last cube waits on the table longest.
        Some(self.cubes[2].qpos)
    }
}
