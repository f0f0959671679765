//! `two_in_bin`: put both cubes into the bin, one after the other.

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
        r#"{}
{}
    <body name="bin" mocap="true" pos="0.12 0.1 0">
      <geom class="fixture" type="box" size="{o} 0.005 {h}" pos="0 {w} {h}"/>
      <geom class="fixture" type="box" size="{o} 0.005 {h}" pos="0 -{w} {h}"/>
      <geom class="fixture" type="box" size="0.005 {i} {h}" pos="{w} 0 {h}"/>
      <geom class="fixture" type="box" size="0.005 {i} {h}" pos="-{w} 0 {h}"/>
    </body>"#,
        Cube::xml("cube_a", [-0.12, -0.06], "0.8 0.25 0.2 1"),
        Cube::xml("cube_b", [-0.02, -0.14], "0.2 0.3 0.85 1"),
        o = INNER + 0.01,
        h = WALL / 2.0,
        w = INNER + 0.005,
        i = INNER,
    )
}

#[derive(Clone)]
struct Bin {
    cubes: [Cube; 2],
    bodies: [usize; 2],
    bin: [f64; 3],
    routine: PickAndPlace,
    current: usize,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let (a, b) = (Cube::bind(model, "cube_a")?, Cube::bind(model, "cube_b")?);
    Ok(Box::new(Bin {
        bodies: [a.body, b.body],
        cubes: [a, b],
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
        let ya = rng.random_range(-1.0..=1.0) * s.yaw_range;
        self.cubes[0].place(sim, [-0.12 + uniform(rng, 0.05 * r), -0.06 + uniform(rng, 0.05 * r)], ya);
        let yb = rng.random_range(-1.0..=1.0) * s.yaw_range;
        self.cubes[1].place(sim, [-0.02 + uniform(rng, 0.05 * r), -0.14 + uniform(rng, 0.04 * r)], yb);
        self.bin = [0.12 + uniform(rng, 0.06 * r), 0.1 + uniform(rng, 0.06 * r), 0.0];
        sim.data.mocap_pos_mut()[0] = self.bin;
        sim.forward();
        self.routine.reset();
        self.current = 0;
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
        // Switch cubes only once the routine has let go and risen: moving on while the hand is still
        // low in the bin would sweep the fingers through the cube just placed.
        if self.routine.done() {
            match (0..2).find(|&i| !self.inside(sim, &self.cubes[i])) {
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
        // The second cube waits on the table while the first is carried.
        Some(self.cubes[1].qpos)
    }
}
