//! `open_drawer`: grasp a drawer's handle and pull it open.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::cabinet::{Cabinet, PARTIAL};
use super::common::uniform;
use crate::suite::expert::{CLOSED, Phase, at, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::Sim;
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

/// Opening (m) that counts as open.
const OPENED: f64 = 0.1;

fn objects() -> String {
    Cabinet::xml([0.0, 0.2], false)
}

#[derive(Clone)]
struct Drawer {
    cabinet: Cabinet,
    phase: Phase,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    Ok(Box::new(Drawer { cabinet: Cabinet::bind(model)?, phase: Phase::default() }))
}

impl TaskLogic for Drawer {
    fn objects(&self) -> &[usize] {
        std::slice::from_ref(&self.cabinet.drawer)
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        sim.data.mocap_pos_mut()[0] = [uniform(rng, 0.1 * r), 0.2 + uniform(rng, 0.04 * r), 0.0];
        sim.forward();
        self.phase = Phase::default();
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let h = self.cabinet.handle(sim);
        out[..3].copy_from_slice(&h.map(|v| v as f32));
        out[3] = self.cabinet.opening(sim) as f32;
    }

    fn success(&self, sim: &Sim) -> bool {
        self.cabinet.opening(sim) > OPENED
    }

    fn stage(&self, sim: &Sim) -> Stage {
        self.cabinet.handle_stage(sim, "pull")
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        let h = self.cabinet.handle(sim);
        let held = self.cabinet.holds_handle(sim);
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
