//! `stack`: put the red cube on top of the blue one.

use mujoco_rs::prelude::MjModel;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::{Cube, carry_stage, uniform};
use crate::suite::expert::{OPEN, PickAndPlace, PickTarget, grasp_yaw, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::{Sim, dist_xy};
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "stack",
    instruction: "stack the red cube on the blue cube",
    long: true,
    max_steps: 200,
    t_bar: 68.0,
    objects,
    bind,
};

fn objects() -> String {
    format!(
        "{}\n{}",
        Cube::xml("cube_a", [-0.1, -0.08], "0.8 0.25 0.2 1"),
        Cube::xml("cube_b", [0.1, 0.08], "0.2 0.3 0.85 1")
    )
}

#[derive(Clone)]
struct Stack {
    a: Cube,
    b: Cube,
    bodies: [usize; 2],
    routine: PickAndPlace,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let (a, b) = (Cube::bind(model, "cube_a")?, Cube::bind(model, "cube_b")?);
    Ok(Box::new(Stack { bodies: [a.body, b.body], a, b, routine: PickAndPlace::default() }))
}

impl Stack {
    fn on_top_z(&self, sim: &Sim) -> f64 {
        self.b.pos(sim)[2] + self.b.half(sim) + self.a.half(sim)
    }
}

impl TaskLogic for Stack {
    fn objects(&self) -> &[usize] {
        &self.bodies
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        let yaw = |rng: &mut ChaCha8Rng| rng.random_range(-1.0..=1.0) * s.yaw_range;
        let ya = yaw(rng);
        self.a.place(sim, [-0.1 + uniform(rng, 0.08 * r), -0.08 + uniform(rng, 0.08 * r)], ya);
        let yb = yaw(rng);
        self.b.place(sim, [0.1 + uniform(rng, 0.08 * r), 0.08 + uniform(rng, 0.08 * r)], yb);
        sim.forward();
        self.routine.reset();
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        self.a.observe(sim, &mut out[..4]);
        self.b.observe(sim, &mut out[4..8]);
        let b = self.b.pos(sim);
        out[8..11].copy_from_slice(&[b[0] as f32, b[1] as f32, self.on_top_z(sim) as f32]);
    }

    fn success(&self, sim: &Sim) -> bool {
        let (a, b) = (self.a.pos(sim), self.b.pos(sim));
        dist_xy(a, b) < 0.02 && (a[2] - self.on_top_z(sim)).abs() < 0.01 && !self.a.held(sim)
    }

    fn failed(&self, sim: &Sim) -> bool {
        self.a.fell(sim) || self.b.fell(sim)
    }

    fn stage(&self, sim: &Sim) -> Stage {
        carry_stage(sim, &self.a, self.b.pos(sim))
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        let b = self.b.pos(sim);
        let target = PickTarget {
            obj: self.a.pos(sim),
            yaw: grasp_yaw(self.a.yaw(sim)),
            grasp_dz: 0.002,
            held: self.a.held(sim),
            place: [b[0], b[1], self.on_top_z(sim) + 0.008],
            carry_z: 0.14,
        };
        if self.routine.done() {
            return toward(sim, [b[0], b[1], 0.16], target.yaw, OPEN);
        }
        self.routine.step(sim, &target)
    }

    fn pushable(&self) -> Option<usize> {
        Some(self.a.qpos)
    }
}
