//! `push`: push a cube across the table onto a marked goal, without grasping it.

use mujoco_rs::prelude::MjModel;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::{Cube, uniform};
use crate::suite::expert::{Phase, at, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::{Sim, dist_xy};
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "push",
    instruction: "push the red cube onto the green goal",
    long: false,
    max_steps: 150,
    t_bar: 38.8,
    objects,
    bind,
};

const TOL: f64 = 0.03;
/// Gripper command for a 0.015 m opening: the two fingers form a fork whose contacts span the
/// cube's face, so the cube does not spin while pushed.
const FORK: f32 = 2.0 * (0.015 / 0.045) - 1.0;

fn objects() -> String {
    format!(
        "{}\n    <body name=\"goal\" mocap=\"true\" pos=\"0.1 0 0\"><site name=\"goal\" type=\"cylinder\" size=\"0.03 0.001\" rgba=\"0.1 0.9 0.2 0.5\"/></body>",
        Cube::xml("cube", [-0.08, 0.0], "0.8 0.25 0.2 1")
    )
}

#[derive(Clone)]
struct Push {
    cube: Cube,
    bodies: [usize; 1],
    goal: [f64; 3],
    phase: Phase,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let cube = Cube::bind(model, "cube")?;
    Ok(Box::new(Push { bodies: [cube.body], cube, goal: [0.0; 3], phase: Phase::default() }))
}

impl Push {
    /// Unit direction from the cube to the goal, in the plane.
    fn dir(&self, c: [f64; 3]) -> [f64; 2] {
        let (dx, dy) = (self.goal[0] - c[0], self.goal[1] - c[1]);
        let n = (dx * dx + dy * dy).sqrt().max(1e-9);
        [dx / n, dy / n]
    }
}

impl TaskLogic for Push {
    fn objects(&self) -> &[usize] {
        &self.bodies
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        self.cube.place(
            sim,
            [-0.08 + uniform(rng, 0.06 * r), uniform(rng, 0.1 * r)],
            rng.random_range(-1.0..=1.0) * s.yaw_range,
        );
        self.goal = [0.1 + uniform(rng, 0.05 * r), uniform(rng, 0.1 * r), 0.0];
        sim.data.mocap_pos_mut()[0] = self.goal;
        sim.forward();
        self.phase = Phase::default();
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        self.cube.observe(sim, &mut out[..4]);
        out[8..11].copy_from_slice(&self.goal.map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        dist_xy(self.cube.pos(sim), self.goal) < TOL
    }

    fn failed(&self, sim: &Sim) -> bool {
        self.cube.fell(sim)
    }

    fn stage(&self, sim: &Sim) -> Stage {
        let c = self.cube.pos(sim);
        let t = sim.tcp();
        if dist_xy(t, c) < 0.06 && t[2] < c[2] + 0.03 {
            Stage::hard("push")
        } else {
            Stage::easy("transport")
        }
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        let c = self.cube.pos(sim);
        let half = self.cube.half(sim);
        let d = self.dir(c);
        let yaw = d[1].atan2(d[0]).clamp(-1.5, 1.5);
        // Behind the cube, on the line to the goal, fingertips just above the table.
        let back = half + 0.03;
        let z = half.max(0.021);
        let pre = [c[0] - d[0] * back, c[1] - d[1] * back, z];
        let p = &mut self.phase;
        let stuck = p.tick(80);
        match p.n {
            0 => {
                let wp = [pre[0], pre[1], 0.08];
                if at(sim, wp, 0.012) {
                    p.go(1);
                }
                toward(sim, wp, yaw, FORK)
            }
            1 => {
                if at(sim, pre, 0.008) {
                    p.go(2);
                } else if stuck {
                    p.go(0);
                }
                toward(sim, pre, yaw, FORK)
            }
            _ => {
                // Off the push line (the cube turned or slid sideways): back off and line up again.
                let t = sim.tcp();
                let (rx, ry) = (c[0] - t[0], c[1] - t[1]);
                let lateral = (rx * d[1] - ry * d[0]).abs();
                if lateral > 0.02 || stuck {
                    p.go(0);
                }
                let end = [self.goal[0] - d[0] * (half + 0.006), self.goal[1] - d[1] * (half + 0.006), z];
                toward(sim, end, yaw, FORK)
            }
        }
    }

    fn pushable(&self) -> Option<usize> {
        None
    }
}
