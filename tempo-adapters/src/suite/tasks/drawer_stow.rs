//! `drawer_stow`: open a lidded drawer, put the red and the blue cube inside, close it again.
//!
//! The cabinet has a lid over all but the front 4 cm of the drawer (room for the hand at the
//! handle), so the cubes go in only through the opened drawer. The observation maps
//! its slots by progress: slot A is the next cube still outside the drawer (red, then blue; 0 once
//! both are in), slot B holds the handle's position with the drawer's opening (m) in its yaw
//! value, and the goal is where slot A's cube is released in the drawer (it moves with the
//! drawer), or, once both cubes are in, the handle's position with the drawer shut.

use std::f64::consts::FRAC_PI_2;

use mujoco_rs::prelude::MjModel;
use rand_chacha::ChaCha8Rng;
use tempo_core::{Result, Stage};

use super::cabinet::{Cabinet, PARTIAL};
use super::common::{Cube, carry_stage, uniform};
use super::sequence::{PickSequence, scatter_all};
use crate::suite::expert::{CLOSED, Phase, at, grasp_yaw, toward};
use crate::suite::setting::Setting;
use crate::suite::sim::Sim;
use crate::suite::task::{TaskDef, TaskLogic};

/// The task.
pub const DEF: TaskDef = TaskDef {
    id: "drawer_stow",
    instruction: "open the drawer, put the red and the blue cube inside and close it",
    long: true,
    max_steps: 520,
    t_bar: 304.2,
    objects,
    bind,
};

/// Opening (m) the expert pulls the drawer to, and the least at which it counts as open for the
/// stage labels.
const PULL_TO: f64 = 0.15;
const OPENED: f64 = 0.12;
/// Opening (m) below which the drawer counts as shut.
const SHUT: f64 = 0.015;
/// Release points of the cubes in the drawer's frame: side by side across it, in the part of the
/// drawer that sticks out of the cabinet when it is open.
const SLOTS: [[f64; 2]; 2] = [[-0.05, -0.045], [0.05, -0.045]];
/// Nominal positions of the cabinet and the cubes.
const CABINET: [f64; 2] = [0.0, 0.22];
const CUBES: [[f64; 2]; 2] = [[-0.22, -0.12], [0.22, -0.12]];

fn objects() -> String {
    format!(
        "{}\n{}\n{}",
        Cube::xml("cube_a", CUBES[0], "0.8 0.25 0.2 1"),
        Cube::xml("cube_b", CUBES[1], "0.2 0.3 0.85 1"),
        Cabinet::xml(CABINET, true),
    )
}

#[derive(Clone)]
struct Stow {
    cubes: [Cube; 2],
    bodies: [usize; 2],
    cabinet: Cabinet,
    phase: Phase,
    picks: PickSequence,
}

fn bind(model: &MjModel) -> Result<Box<dyn TaskLogic>> {
    let cubes = [Cube::bind(model, "cube_a")?, Cube::bind(model, "cube_b")?];
    Ok(Box::new(Stow {
        bodies: cubes.map(|c| c.body),
        cubes,
        cabinet: Cabinet::bind(model)?,
        phase: Phase::default(),
        picks: PickSequence::default(),
    }))
}

/// Expert phases (`Phase::n`): reach the handle (three phases: above it, down to it, close on it)
/// and pull it open, let go and rise; stow the cubes; reach the handle again and push it shut.
mod step {
    pub const REACH: u8 = 0;
    pub const PULL: u8 = 3;
    pub const LET_GO: u8 = 4;
    pub const RISE: u8 = 5;
    pub const STOW: u8 = 6;
    pub const REACH_AGAIN: u8 = 7;
    pub const PUSH: u8 = 10;
}

impl Stow {
    /// Whether cube `c` lies in the drawer, released.
    fn inside(&self, sim: &Sim, c: &Cube) -> bool {
        let (p, d) = (c.pos(sim), sim.body_pos(self.cabinet.drawer));
        (p[0] - d[0]).abs() < 0.085 && (p[1] - d[1]).abs() < 0.09 && p[2] - d[2] < 0.06 && !c.held(sim)
    }

    /// The first cube still outside the drawer.
    fn left(&self, sim: &Sim) -> Option<usize> {
        (0..2).find(|&i| !self.inside(sim, &self.cubes[i]))
    }

    /// Where cube `i` is released (tool point), in world coordinates.
    fn slot(&self, sim: &Sim, i: usize) -> [f64; 3] {
        let d = sim.body_pos(self.cabinet.drawer);
        let half = self.cubes[i].half(sim);
        [d[0] + SLOTS[i][0], d[1] + SLOTS[i][1], d[2] + 0.008 + half + 0.012]
    }

    /// The handle's position with the drawer shut.
    fn shut_handle(&self, sim: &Sim) -> [f64; 3] {
        let h = self.cabinet.handle(sim);
        [h[0], h[1] + self.cabinet.opening(sim), h[2]]
    }

    /// Handle phases shared by opening and closing: above it, down to it, close on it. Returns
    /// the action, moving on to `next` once the fingers are closed.
    fn reach_handle(&mut self, sim: &Sim, first: u8, next: u8) -> [f32; 5] {
        let h = self.cabinet.handle(sim);
        let p = &mut self.phase;
        let stuck = p.tick(50);
        match p.n - first {
            0 => {
                let wp = [h[0], h[1], h[2] + 0.06];
                if at(sim, wp, 0.01) && sim.yaw().abs() < 0.06 {
                    p.go(first + 1);
                }
                toward(sim, wp, 0.0, PARTIAL)
            }
            1 => {
                if at(sim, h, 0.005) {
                    p.go(first + 2);
                } else if stuck {
                    p.go(first);
                }
                toward(sim, h, 0.0, PARTIAL)
            }
            _ => {
                if p.steps >= 6 {
                    p.go(next);
                }
                toward(sim, h, 0.0, CLOSED)
            }
        }
    }
}

/// The hand yaw that grasps a cube of yaw `object_yaw` with the fingers across the drawer's
/// width: a quarter turn from [`grasp_yaw`], within the hand's range.
fn across_yaw(object_yaw: f64) -> f64 {
    let y = grasp_yaw(object_yaw);
    if y < 0.0 { y + FRAC_PI_2 } else { y - FRAC_PI_2 }
}

impl TaskLogic for Stow {
    fn objects(&self) -> &[usize] {
        &self.bodies
    }

    fn reset(&mut self, sim: &mut Sim, rng: &mut ChaCha8Rng, s: &Setting) {
        let r = s.pose_range;
        scatter_all(sim, rng, s, &self.cubes, CUBES, [0.05, 0.05]);
        sim.data.mocap_pos_mut()[0] =
            [CABINET[0] + uniform(rng, 0.06 * r), CABINET[1] + uniform(rng, 0.03 * r), 0.0];
        sim.forward();
        self.phase = Phase::default();
        self.picks.start_at(0);
    }

    fn observe(&self, sim: &Sim, out: &mut [f32]) {
        let left = self.left(sim);
        match left {
            Some(i) => self.cubes[i].observe(sim, &mut out[..4]),
            None => out[..4].fill(0.0),
        }
        let h = self.cabinet.handle(sim);
        out[4..7].copy_from_slice(&h.map(|v| v as f32));
        out[7] = self.cabinet.opening(sim) as f32;
        let goal = match left {
            Some(i) => self.slot(sim, i),
            None => self.shut_handle(sim),
        };
        out[8..11].copy_from_slice(&goal.map(|v| v as f32));
    }

    fn success(&self, sim: &Sim) -> bool {
        self.cabinet.opening(sim) < SHUT && self.left(sim).is_none()
    }

    fn failed(&self, sim: &Sim) -> bool {
        self.cubes.iter().any(|c| c.fell(sim))
    }

    fn stage(&self, sim: &Sim) -> Stage {
        match self.left(sim) {
            None => self.cabinet.handle_stage(sim, "push"),
            Some(_) if self.cabinet.opening(sim) < OPENED => self.cabinet.handle_stage(sim, "pull"),
            Some(i) => carry_stage(sim, &self.cubes[i], self.slot(sim, i)),
        }
    }

    fn expert(&mut self, sim: &Sim) -> [f32; 5] {
        use step::*;
        let h = self.cabinet.handle(sim);
        match self.phase.n {
            REACH..PULL => self.reach_handle(sim, REACH, PULL),
            PULL => {
                if self.cabinet.opening(sim) > PULL_TO {
                    self.phase.go(LET_GO);
                } else if !self.cabinet.holds_handle(sim) {
                    self.phase.go(REACH);
                }
                toward(sim, [h[0], h[1] - 0.03, h[2]], 0.0, CLOSED)
            }
            LET_GO => {
                if self.phase.tick(5) {
                    self.phase.go(RISE);
                }
                toward(sim, h, 0.0, PARTIAL)
            }
            RISE => {
                let wp = [h[0], h[1], h[2] + 0.07];
                if at(sim, wp, 0.015) {
                    self.phase.go(STOW);
                    self.picks.start_at(self.left(sim).unwrap_or(0));
                }
                toward(sim, wp, 0.0, PARTIAL)
            }
            // Next cube only once the routine has let go and risen, as in `two_in_bin`.
            STOW => match self.picks.select(self.left(sim)) {
                Some(i) => {
                    let place = self.slot(sim, i);
                    self.picks.step(sim, &self.cubes[i], across_yaw, place)
                }
                None => {
                    self.phase.go(REACH_AGAIN);
                    self.reach_handle(sim, REACH_AGAIN, PUSH)
                }
            },
            REACH_AGAIN..PUSH => self.reach_handle(sim, REACH_AGAIN, PUSH),
            _ => {
                if !self.cabinet.holds_handle(sim) {
                    self.phase.go(REACH_AGAIN);
                }
                toward(sim, [h[0], h[1] + 0.03, h[2]], 0.0, CLOSED)
            }
        }
    }

    fn pushable(&self) -> Option<usize> {
        // The blue cube waits on the table while the drawer is opened and the red one stowed.
        Some(self.cubes[1].qpos)
    }
}
