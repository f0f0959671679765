//! `open_drawer`: grasp a drawer's handle and pull it open.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::uniform;
use crate::suite::expert::{CLOSED, Phase, at, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::{Sim, body_id, dist, joint_qpos};
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "open_drawer",
    instruction: "open the drawer",
    long: false,
    max_steps: 120,
    t_bar: 37.7,
    objects,
    bind,
};

/// Gripper command that opens the fingers 0.018 m: wide enough for the handle, narrow enough to
/// clear the drawer front.
const PARTIAL: f32 = 2.0 * (0.018 / 0.045) - 1.0;

/// Opening (m) that counts as open.
const OPENED: f64 = 0.1;

fn objects() -> String {
    r#"    <body name="cabinet" mocap="true" pos="0 0.2 0">
      <geom class="fixture" type="box" size="0.1 0.01 0.05" pos="0 0.1 0.05"/>
      <geom class="fixture" type="box" size="0.01 0.1 0.05" pos="-0.1 0 0.05"/>
      <geom class="fixture" type="box" size="0.01 0.1 0.05" pos="0.1 0 0.05"/>
      <body name="drawer" pos="0 0 0.005">
        <joint name="drawer" type="slide" axis="0 -1 0" range="0 0.16" damping="8"/>
        <geom type="box" size="0.085 0.09 0.004" pos="0 0 0.004" rgba="0.6 0.45 0.3 1" mass="0.3"/>
        <geom type="box" size="0.088 0.004 0.035" pos="0 -0.094 0.035" rgba="0.6 0.45 0.3 1" mass="0.1"/>
        <geom type="box" size="0.005 0.016 0.004" pos="-0.035 -0.112 0.045" rgba="0.3 0.3 0.3 1" mass="0.01"/>
        <geom type="box" size="0.005 0.016 0.004" pos="0.035 -0.112 0.045" rgba="0.3 0.3 0.3 1" mass="0.01"/>
        <geom name="handle" type="capsule" size="0.006 0.035" pos="0 -0.13 0.045" euler="0 1.5708 0" rgba="0.2 0.2 0.2 1" mass="0.02"/>
        <site name="handle" pos="0 -0.13 0.045" size="0.004"/>
      </body>
    </body>"#
        .to_string()
}

#[derive(Clone)]
struct Drawer {
    drawer: usize,
    joint: usize,
    handle: usize,
    phase: Phase,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    Ok(Box::new(Drawer {
        drawer: body_id(model, "drawer")?,
        joint: joint_qpos(model, "drawer")?,
        handle: crate::suite::sim::site_id(model, "handle")?,
        phase: Phase::default(),
    }))
}

impl Drawer {
    fn handle(&self, sim: &Sim) -> [f64; 3] {
        sim.data.site_xpos()[self.handle]
    }

    fn held(&self, sim: &Sim) -> bool {
        dist(sim.tcp(), self.handle(sim)) < 0.02 && sim.opening() < 0.012
    }
}

impl TaskLogic for Drawer {
    fn objects(&self) -> &[usize] {
        std::slice::from_ref(&self.drawer)
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        sim.data.mocap_pos_mut()[0] = [uniform(rng, 0.1 * r), 0.2 + uniform(rng, 0.04 * r), 0.0];
        sim.forward();
        self.phase = Phase::default();
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let h = self.handle(sim);
        out[..3].copy_from_slice(&h.map(|v| v as f32));
        out[3] = sim.q(self.joint) as f32;
    }

    fn success(&self, sim: &Sim) -> bool {
        sim.q(self.joint) > OPENED
    }

    fn stage(&self, sim: &Sim) -> Stage {
        if self.held(sim) {
            Stage::hard("pull")
        } else if dist(sim.tcp(), self.handle(sim)) < 0.05 {
            Stage::hard("grasp")
        } else {
            Stage::easy("transport")
        }
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        let h = self.handle(sim);
        let held = self.held(sim);
        let p = &mut self.phase;
        let stuck = p.tick(50);
        match p.n {
            // Above the handle, fingers straddling it.
            0 => {
                let wp = [h[0], h[1], h[2] + 0.06];
                if at(sim, wp, 0.01) {
                    p.go(1);
                }
                toward(sim, wp, 0.0, PARTIAL)
            }
            1 => {
                if at(sim, h, 0.005) {
                    p.go(2);
                } else if stuck {
                    p.go(0);
                }
                toward(sim, h, 0.0, PARTIAL)
            }
            2 => {
                if p.steps >= 6 {
                    p.go(3);
                }
                toward(sim, h, 0.0, CLOSED)
            }
            _ => {
                if !held {
                    p.go(0);
                }
                toward(sim, [h[0], h[1] - 0.03, h[2]], 0.0, CLOSED)
            }
        }
    }

    fn pushable(&self) -> Option<usize> {
        None
    }
}
