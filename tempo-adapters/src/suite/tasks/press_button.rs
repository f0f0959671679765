//! `press_button`: press a spring-loaded button down until it clicks.

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::common::uniform;
use crate::suite::expert::{CLOSED, Phase, at, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::{Sim, body_id, dist_xy, joint_qpos};
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "press_button",
    instruction: "press the red button",
    long: false,
    max_steps: 100,
    t_bar: 20.2,
    objects,
    bind,
};

/// Travel (m) at which the button counts as pressed; its full travel is 0.016.
const PRESSED: f64 = -0.011;
const TOP: f64 = 0.05;

fn objects() -> String {
    format!(
        r#"    <body name="button_base" mocap="true" pos="0.1 0.1 0">
      <geom class="fixture" type="box" size="0.035 0.035 0.02" pos="0 0 0.02"/>
      <body name="button" pos="0 0 {TOP}">
        <joint name="button" type="slide" axis="0 0 1" range="-0.016 0" stiffness="300" damping="3" springref="0.01"/>
        <geom name="button" type="cylinder" size="0.018 0.01" pos="0 0 -0.005" rgba="0.85 0.15 0.15 1" mass="0.02"/>
      </body>
    </body>"#
    )
}

#[derive(Clone)]
struct Button {
    body: usize,
    joint: usize,
    phase: Phase,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    Ok(Box::new(Button {
        body: body_id(model, "button")?,
        joint: joint_qpos(model, "button")?,
        phase: Phase::default(),
    }))
}

impl TaskLogic for Button {
    fn objects(&self) -> &[usize] {
        &[]
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        let pos = [0.1 + uniform(rng, 0.12 * r), 0.1 + uniform(rng, 0.12 * r), 0.0];
        sim.data.mocap_pos_mut()[0] = pos;
        sim.forward();
        self.phase = Phase::default();
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let p = sim.body_pos(self.body);
        out[..3].copy_from_slice(&p.map(|v| v as f32));
        out[8..11].copy_from_slice(&p.map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        sim.q(self.joint) < PRESSED
    }

    fn stage(&self, sim: &Sim) -> Stage {
        let b = sim.body_pos(self.body);
        let t = sim.tcp();
        if dist_xy(t, b) < 0.04 && t[2] < b[2] + 0.05 {
            Stage::hard("press")
        } else {
            Stage::easy("transport")
        }
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        let b = sim.body_pos(self.body);
        // The closed fingertips are 0.019 below the tool point.
        let tip = 0.019;
        let p = &mut self.phase;
        let stuck = p.tick(40);
        match p.n {
            0 => {
                let wp = [b[0], b[1], b[2] + tip + 0.05];
                if at(sim, wp, 0.01) {
                    p.go(1);
                }
                toward(sim, wp, 0.0, CLOSED)
            }
            _ => {
                if stuck || dist_xy(sim.tcp(), b) > 0.015 {
                    p.go(0);
                }
                toward(sim, [b[0], b[1], b[2] + tip - 0.03], 0.0, CLOSED)
            }
        }
    }

    fn pushable(&self) -> Option<usize> {
        None
    }
}
