//! `two_in_bin`: put both cubes into the bin, one after the other.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::{Cube, bin_xml, carry_stage, in_bin, uniform};
use super::sequence::{PickSequence, scatter};
use crate::suite::expert::{OPEN, grasp_yaw, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::Sim;
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "two_in_bin",
    instruction: "put the red and the blue cube into the bin",
    long: true,
    max_steps: 300,
    t_bar: 174.1,
    objects,
    bind,
};

/// Inner half-width and wall height of the bin.
const INNER: f64 = 0.06;
const WALL: f64 = 0.04;

fn objects() -> String {
    format!(
        "{}\n{}\n{}",
        Cube::xml("cube_a", [-0.12, -0.06], "0.8 0.25 0.2 1"),
        Cube::xml("cube_b", [-0.02, -0.14], "0.2 0.3 0.85 1"),
        bin_xml([0.12, 0.1], INNER, WALL),
    )
}

#[derive(Clone)]
struct Bin {
    cubes: [Cube; 2],
    bodies: [usize; 2],
    bin: [f64; 3],
    picks: PickSequence,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let (a, b) = (Cube::bind(model, "cube_a")?, Cube::bind(model, "cube_b")?);
    Ok(Box::new(Bin {
        bodies: [a.body, b.body],
        cubes: [a, b],
        bin: [0.0; 3],
        picks: PickSequence::default(),
    }))
}

impl Bin {
    fn inside(&self, sim: &Sim, c: &Cube) -> bool {
        in_bin(sim, c, self.bin, INNER, WALL)
    }

    /// Where cube `i` is released: its own half of the bin.
    fn slot(&self, i: usize, half: f64) -> [f64; 3] {
        let dx = if i == 0 { -0.025 } else { 0.025 };
        [self.bin[0] + dx, self.bin[1], half + 0.015]
    }
}

impl TaskLogic for Bin {
    fn objects(&self) -> &[usize] {
        &self.bodies
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        scatter(sim, rng, s, &self.cubes[0], [-0.12, -0.06], [0.05, 0.05]);
        scatter(sim, rng, s, &self.cubes[1], [-0.02, -0.14], [0.05, 0.04]);
        self.bin = [0.12 + uniform(rng, 0.06 * r), 0.1 + uniform(rng, 0.06 * r), 0.0];
        sim.data.mocap_pos_mut()[0] = self.bin;
        sim.forward();
        self.picks.start_at(0);
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        self.cubes[0].observe(sim, &mut out[..4]);
        self.cubes[1].observe(sim, &mut out[4..8]);
        out[8..11].copy_from_slice(&self.bin.map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        self.cubes.iter().all(|c| self.inside(sim, c))
    }

    fn failed(&self, sim: &Sim) -> bool {
        self.cubes.iter().any(|c| c.fell(sim))
    }

    fn stage(&self, sim: &Sim) -> Stage {
        let next = self.cubes.iter().find(|c| !self.inside(sim, c)).unwrap_or(&self.cubes[1]);
        carry_stage(sim, next, self.bin)
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        match self.picks.select((0..2).find(|&i| !self.inside(sim, &self.cubes[i]))) {
            Some(i) => {
                let place = self.slot(i, self.cubes[i].half(sim));
                self.picks.step(sim, &self.cubes[i], grasp_yaw, place)
            }
            None => toward(sim, [self.bin[0], self.bin[1], 0.16], 0.0, OPEN),
        }
    }

    fn pushable(&self) -> Option<usize> {
        // The second cube waits on the table while the first is carried.
        Some(self.cubes[1].qpos)
    }
}
