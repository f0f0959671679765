//! `sort_three`: put the red, the blue and the yellow cube each on the pad of its colour, pads
//! spread around the far side of the table.
//!
//! The observation maps its two object slots by progress: slot A is the next cube not yet on its
//! pad (in the order red, blue, yellow), slot B the one after it (0 when only one is left), and
//! the goal is slot A's pad.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::{Cube, carry_stage, uniform};
use super::sequence::{PickSequence, observe_two, scatter_all};
use crate::suite::expert::{OPEN, grasp_yaw, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::{Sim, dist_xy};
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "sort_three",
    instruction: "put each cube on the pad of its colour",
    long: true,
    max_steps: 580,
    t_bar: 341.4,
    objects,
    bind,
};

/// Nominal table positions of the cubes (a column on the left) and of their pads (spread around
/// the right), red, blue, yellow.
const CUBES: [[f64; 2]; 3] = [[-0.2, -0.15], [-0.2, 0.0], [-0.2, 0.15]];
const PADS: [[f64; 2]; 3] = [[0.2, 0.16], [0.08, -0.2], [0.22, -0.04]];
const COLOURS: [&str; 3] = ["0.8 0.25 0.2", "0.2 0.3 0.85", "0.9 0.8 0.15"];

fn objects() -> String {
    let mut s = String::new();
    for (i, name) in ["cube_a", "cube_b", "cube_c"].iter().enumerate() {
        s.push_str(&Cube::xml(name, CUBES[i], &format!("{} 1", COLOURS[i])));
        s.push('\n');
    }
    for (i, name) in ["pad_a", "pad_b", "pad_c"].iter().enumerate() {
        s.push_str(&format!(
            "    <body name=\"{name}\" mocap=\"true\" pos=\"{} {} 0\"><site name=\"{name}\" type=\"cylinder\" size=\"0.035 0.001\" rgba=\"{} 0.5\"/></body>\n",
            PADS[i][0], PADS[i][1], COLOURS[i]
        ));
    }
    s
}

#[derive(Clone)]
struct Sort {
    cubes: [Cube; 3],
    bodies: [usize; 3],
    pads: [[f64; 3]; 3],
    picks: PickSequence,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let cubes = [Cube::bind(model, "cube_a")?, Cube::bind(model, "cube_b")?, Cube::bind(model, "cube_c")?];
    Ok(Box::new(Sort {
        bodies: cubes.map(|c| c.body),
        cubes,
        pads: [[0.0; 3]; 3],
        picks: PickSequence::default(),
    }))
}

impl Sort {
    /// Whether cube `i` lies on its pad, released.
    fn sorted(&self, sim: &Sim, i: usize) -> bool {
        let c = &self.cubes[i];
        let p = c.pos(sim);
        dist_xy(p, self.pads[i]) < 0.03 && p[2] < c.half(sim) + 0.01 && !c.held(sim)
    }

    /// The first cube from `from` on still to be handled.
    fn left(&self, sim: &Sim, from: usize) -> Option<usize> {
        (from..3).find(|&i| !self.sorted(sim, i))
    }
}

impl TaskLogic for Sort {
    fn objects(&self) -> &[usize] {
        &self.bodies
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        scatter_all(sim, rng, s, &self.cubes, CUBES, [0.05, 0.02]);
        for (i, xy) in PADS.iter().enumerate() {
            let half = self.cubes[i].half(sim);
            self.pads[i] = [xy[0] + uniform(rng, 0.05 * r), xy[1] + uniform(rng, 0.05 * r), half];
            sim.data.mocap_pos_mut()[i] = [self.pads[i][0], self.pads[i][1], 0.0];
        }
        sim.forward();
        self.picks.start_at(0);
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let a = self.left(sim, 0);
        observe_two(sim, &self.cubes, a, a.and_then(|a| self.left(sim, a + 1)), out);
        out[8..11].copy_from_slice(&self.pads[a.unwrap_or(2)].map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        self.left(sim, 0).is_none()
    }

    fn failed(&self, sim: &Sim) -> bool {
        self.cubes.iter().any(|c| c.fell(sim))
    }

    fn stage(&self, sim: &Sim) -> Stage {
        let next = self.left(sim, 0).unwrap_or(2);
        carry_stage(sim, &self.cubes[next], self.pads[next])
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        match self.picks.select(self.left(sim, 0)) {
            Some(i) => {
                let (c, p) = (self.cubes[i], self.pads[i]);
                self.picks.step(sim, &c, grasp_yaw, [p[0], p[1], c.half(sim) + 0.008])
            }
            None => {
                let p = self.pads[2];
                toward(sim, [p[0], p[1], 0.16], 0.0, OPEN)
            }
        }
    }

    fn pushable(&self) -> Option<usize> {
        // The last cube waits on the table longest.
        Some(self.cubes[2].qpos)
    }
}
