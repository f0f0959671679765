//! `three_in_bin`: put the red, the blue and the yellow cube into a wide bin, one after the other.
//!
//! The observation maps its two object slots by progress: slot A is the next cube still outside
//! the bin (in the order red, blue, yellow), slot B the one after it (0 when only one is left),
//! and the goal is where slot A's cube goes: its own place on the bin's floor (the bin's centre
//! once all three are in).

use mujoco_rs::prelude::MjModel;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::{Cube, carry_stage, uniform};
use crate::suite::expert::{OPEN, PickAndPlace, PickTarget, grasp_yaw, toward};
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
        r#"{}
{}
{}
    <body name="bin" mocap="true" pos="{} {} 0">
      <geom class="fixture" type="box" size="{o} 0.005 {h}" pos="0 {w} {h}"/>
      <geom class="fixture" type="box" size="{o} 0.005 {h}" pos="0 -{w} {h}"/>
      <geom class="fixture" type="box" size="0.005 {i} {h}" pos="{w} 0 {h}"/>
      <geom class="fixture" type="box" size="0.005 {i} {h}" pos="-{w} 0 {h}"/>
    </body>"#,
        Cube::xml("cube_a", CUBES[0], "0.8 0.25 0.2 1"),
        Cube::xml("cube_b", CUBES[1], "0.2 0.3 0.85 1"),
        Cube::xml("cube_c", CUBES[2], "0.9 0.8 0.15 1"),
        BIN[0],
        BIN[1],
        o = INNER + 0.01,
        h = WALL / 2.0,
        w = INNER + 0.005,
        i = INNER,
    )
}

#[derive(Clone)]
struct Bin {
    cubes: [Cube; 3],
    bodies: [usize; 3],
    bin: [f64; 3],
    routine: PickAndPlace,
    current: usize,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let cubes = [Cube::bind(model, "cube_a")?, Cube::bind(model, "cube_b")?, Cube::bind(model, "cube_c")?];
    Ok(Box::new(Bin {
        bodies: cubes.map(|c| c.body),
        cubes,
        bin: [0.0; 3],
        routine: PickAndPlace::default(),
        current: 0,
    }))
}

impl Bin {
    fn inside(&self, sim: &Sim, c: &Cube) -> bool {
        let p = c.pos(sim);
        let m = INNER - 0.5 * c.half(sim);
        (p[0] - self.bin[0]).abs() < m && (p[1] - self.bin[1]).abs() < m && p[2] < WALL && !c.held(sim)
    }

    /// The first cube from `from` on still to be handled.
    fn left(&self, sim: &Sim, from: usize) -> Option<usize> {
        (from..3).find(|&i| !self.inside(sim, &self.cubes[i]))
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
        for (cube, xy) in self.cubes.iter().zip(CUBES) {
            let yaw = rng.random_range(-1.0..=1.0) * s.yaw_range;
            cube.place(sim, [xy[0] + uniform(rng, 0.05 * r), xy[1] + uniform(rng, 0.04 * r)], yaw);
        }
        self.bin = [BIN[0] + uniform(rng, 0.05 * r), BIN[1] + uniform(rng, 0.05 * r), 0.0];
        sim.data.mocap_pos_mut()[0] = self.bin;
        sim.forward();
        self.routine.reset();
        self.current = 0;
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        out[..8].fill(0.0);
        let a = self.left(sim, 0);
        if let Some(a) = a {
            self.cubes[a].observe(sim, &mut out[..4]);
        }
        if let Some(b) = a.and_then(|a| self.left(sim, a + 1)) {
            self.cubes[b].observe(sim, &mut out[4..8]);
        }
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
        // As in `two_in_bin`: move on to the next cube only once the routine has let go and risen.
        if self.routine.done() {
            match self.left(sim, 0) {
                Some(i) => {
                    self.current = i;
                    self.routine.reset();
                }
                None => return toward(sim, [self.bin[0], self.bin[1], 0.16], 0.0, OPEN),
            }
        }
        let c = self.cubes[self.current];
        let half = c.half(sim);
        let target = PickTarget {
            obj: c.pos(sim),
            yaw: grasp_yaw(c.yaw(sim)),
            grasp_dz: 0.002,
            held: c.held(sim),
            place: self.slot(self.current, half),
            carry_z: 0.14,
        };
        self.routine.step(sim, &target)
    }

    fn pushable(&self) -> Option<usize> {
        // The last cube waits on the table longest.
        Some(self.cubes[2].qpos)
    }
}
