//! `pick_place`: pick a cube up and put it on a marked pad.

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
    id: "pick_place",
    instruction: "pick up the red cube and place it on the green pad",
    long: true,
    max_steps: 200,
    t_bar: 69.2,
    objects,
    bind,
};

fn objects() -> String {
    format!(
        "{}\n    <body name=\"goal\" mocap=\"true\" pos=\"0.12 0.1 0\"><site name=\"goal\" type=\"cylinder\" size=\"0.035 0.001\" rgba=\"0.1 0.9 0.2 0.5\"/></body>",
        Cube::xml("cube", [-0.1, -0.05], "0.8 0.25 0.2 1")
    )
}

#[derive(Clone)]
struct PickPlace {
    cube: Cube,
    bodies: [usize; 1],
    goal: [f64; 3],
    routine: PickAndPlace,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let cube = Cube::bind(model, "cube")?;
    Ok(Box::new(PickPlace { bodies: [cube.body], cube, goal: [0.0; 3], routine: PickAndPlace::default() }))
}

impl TaskLogic for PickPlace {
    fn objects(&self) -> &[usize] {
        &self.bodies
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        self.cube.place(
            sim,
            [-0.1 + uniform(rng, 0.1 * r), -0.05 + uniform(rng, 0.1 * r)],
            rng.random_range(-1.0..=1.0) * s.yaw_range,
        );
        let half = self.cube.half(sim);
        self.goal = [0.12 + uniform(rng, 0.08 * r), 0.1 + uniform(rng, 0.08 * r), half];
        sim.data.mocap_pos_mut()[0] = [self.goal[0], self.goal[1], 0.0];
        sim.forward();
        self.routine.reset();
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        self.cube.observe(sim, &mut out[..4]);
        out[8..11].copy_from_slice(&self.goal.map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        let c = self.cube.pos(sim);
        dist_xy(c, self.goal) < 0.03 && c[2] < self.cube.half(sim) + 0.01 && !self.cube.held(sim)
    }

    fn failed(&self, sim: &Sim) -> bool {
        self.cube.fell(sim)
    }

    fn stage(&self, sim: &Sim) -> Stage {
        carry_stage(sim, &self.cube, self.goal)
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        let c = self.cube.pos(sim);
        let half = self.cube.half(sim);
        let target = PickTarget {
            obj: c,
            yaw: grasp_yaw(self.cube.yaw(sim)),
            grasp_dz: 0.002,
            held: self.cube.held(sim),
            place: [self.goal[0], self.goal[1], half + 0.006],
            carry_z: 0.12,
        };
        if self.routine.done() {
            return toward(sim, [self.goal[0], self.goal[1], 0.14], target.yaw, OPEN);
        }
        self.routine.step(sim, &target)
    }

    fn pushable(&self) -> Option<usize> {
        Some(self.cube.qpos)
    }
}
