//! `reach`: bring the tool point to a marked point in free space.

use mujoco_rs::prelude::MjModel;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use crate::suite::expert::{OPEN, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::{Sim, dist};
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "reach",
    instruction: "move the gripper to the green marker",
    long: false,
    max_steps: 80,
    t_bar: 11.0,
    objects,
    bind,
};

const TOL: f64 = 0.015;

fn objects() -> String {
    r#"    <body name="goal" mocap="true" pos="0.1 0.1 0.1"><site name="goal" size="0.012" rgba="0.1 0.9 0.2 0.6"/></body>"#
        .to_string()
}

#[derive(Clone)]
struct Reach {
    goal: [f64; 3],
}

fn bind(_model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    Ok(Box::new(Reach { goal: [0.0; 3] }))
}

impl TaskLogic for Reach {
    fn objects(&self) -> &[usize] {
        &[]
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        self.goal = [
            0.1 + rng.random_range(-0.15..=0.15) * r,
            0.1 + rng.random_range(-0.15..=0.15) * r,
            0.1 + rng.random_range(-0.06..=0.06) * r,
        ];
        sim.data.mocap_pos_mut()[0] = self.goal;
        sim.forward();
    }

    fn observe(&self, _sim: &Sim, out: &mut [f32]) {
        for (o, g) in out[8..11].iter_mut().zip(self.goal) {
            *o = g as f32;
        }
    }

    fn success(&self, sim: &Sim) -> bool {
        dist(sim.tcp(), self.goal) < TOL
    }

    fn stage(&self, sim: &Sim) -> Stage {
        if dist(sim.tcp(), self.goal) > 0.05 { Stage::easy("transport") } else { Stage::hard("align") }
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        toward(sim, self.goal, 0.0, OPEN)
    }

    fn pushable(&self) -> Option<usize> {
        None
    }
}
