//! `peg_in_hole`: pick up a peg and insert it into a square hole with 6 mm of clearance.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::uniform;
use crate::suite::expert::{OPEN, PickAndPlace, PickTarget, holding, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::{Sim, body_id, dist_xy, joint_qpos};
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "peg_in_hole",
    instruction: "insert the peg into the hole",
    long: true,
    max_steps: 200,
    t_bar: 64.4,
    objects,
    bind,
};

/// Wall height of the fixture.
const DEPTH: f64 = 0.04;
/// Tool point above the peg's centre when holding it.
const GRASP_DZ: f64 = 0.012;

fn objects() -> String {
    r#"    <body name="peg" pos="-0.1 -0.05 0.03"><freejoint name="peg"/><geom name="peg" class="obj" type="cylinder" size="0.012 0.03" rgba="0.9 0.6 0.1 1"/></body>
    <body name="fixture" mocap="true" pos="0.1 0.1 0">
      <geom class="fixture" type="box" size="0.028 0.005 0.02" pos="0 0.023 0.02"/>
      <geom class="fixture" type="box" size="0.028 0.005 0.02" pos="0 -0.023 0.02"/>
      <geom class="fixture" type="box" size="0.005 0.018 0.02" pos="0.023 0 0.02"/>
      <geom class="fixture" type="box" size="0.005 0.018 0.02" pos="-0.023 0 0.02"/>
    </body>"#
        .to_string()
}

#[derive(Clone)]
struct Peg {
    peg: [usize; 1],
    qpos: usize,
    geom: usize,
    hole: [f64; 3],
    routine: PickAndPlace,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let peg = body_id(model, "peg")?;
    Ok(Box::new(Peg {
        peg: [peg],
        qpos: joint_qpos(model, "peg")?,
        geom: model.body_geomadr()[peg] as usize,
        hole: [0.0; 3],
        routine: PickAndPlace::default(),
    }))
}

impl Peg {
    fn size(&self, sim: &Sim) -> [f64; 2] {
        let s = sim.model().geom_size()[self.geom];
        [s[0], s[1]]
    }
}

impl TaskLogic for Peg {
    fn objects(&self) -> &[usize] {
        &self.peg
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        let [_, half_h] = self.size(sim);
        sim.place_free(
            self.qpos,
            [-0.1 + uniform(rng, 0.08 * r), -0.05 + uniform(rng, 0.08 * r), half_h],
            0.0,
        );
        self.hole = [0.1 + uniform(rng, 0.08 * r), 0.1 + uniform(rng, 0.08 * r), 0.0];
        sim.data.mocap_pos_mut()[0] = self.hole;
        sim.forward();
        self.routine.reset();
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let p = sim.body_pos(self.peg[0]);
        out[..3].copy_from_slice(&p.map(|v| v as f32));
        out[8..11].copy_from_slice(&self.hole.map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        let p = sim.body_pos(self.peg[0]);
        let [_, half_h] = self.size(sim);
        dist_xy(p, self.hole) < 0.012 && p[2] - half_h < DEPTH / 2.0
    }

    fn failed(&self, sim: &Sim) -> bool {
        sim.body_pos(self.peg[0])[2] < -0.05
    }

    fn stage(&self, sim: &Sim) -> Stage {
        let p = sim.body_pos(self.peg[0]);
        let t = sim.tcp();
        if dist_xy(p, self.hole) < 0.04 {
            Stage::hard("insert")
        } else if holding(sim, p, self.size(sim)[0]) {
            Stage::easy("carry")
        } else if dist_xy(t, p) < 0.05 && t[2] < p[2] + 0.07 {
            Stage::hard("grasp")
        } else {
            Stage::easy("transport")
        }
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        let p = sim.body_pos(self.peg[0]);
        let [radius, half_h] = self.size(sim);
        let target = PickTarget {
            obj: p,
            yaw: 0.0,
            grasp_dz: GRASP_DZ,
            held: holding(sim, p, radius),
            place: [self.hole[0], self.hole[1], half_h + GRASP_DZ + 0.004],
            carry_z: 0.14,
        };
        if self.routine.done() {
            return toward(sim, [self.hole[0], self.hole[1], 0.16], 0.0, OPEN);
        }
        self.routine.step(sim, &target)
    }

    fn pushable(&self) -> Option<usize> {
        Some(self.qpos)
    }
}
