//! Building blocks of the scripted experts: move the commanded tool point toward a waypoint.

use std::f64::consts::FRAC_PI_2;

use super::sim::{POS_STEP, Sim, YAW_STEP, dist, dist_xy};

/// Gripper command: open.
pub const OPEN: f32 = 1.0;
/// Gripper command: closed.
pub const CLOSED: f32 = -1.0;

/// The action that moves the commanded tool point toward `wp` (at most one step per axis-scale),
/// the hand toward `yaw`, with gripper command `grip`.
pub fn toward(sim: &Sim, wp: [f64; 3], yaw: f64, grip: f32) -> [f32; 5] {
    let t = sim.tcp_target();
    let c = |d: f64, s: f64| (d / s).clamp(-1.0, 1.0) as f32;
    [
        c(wp[0] - t[0], POS_STEP),
        c(wp[1] - t[1], POS_STEP),
        c(wp[2] - t[2], POS_STEP),
        c(yaw - sim.target[3], YAW_STEP),
        grip,
    ]
}

/// Whether the actual tool point is within `tol` of `wp`.
pub fn at(sim: &Sim, wp: [f64; 3], tol: f64) -> bool {
    dist(sim.tcp(), wp) <= tol
}

/// The hand yaw that aligns the fingers with a box of yaw `object_yaw` (the nearest of its four
/// symmetric faces).
pub fn grasp_yaw(object_yaw: f64) -> f64 {
    let mut y = object_yaw % FRAC_PI_2;
    if y > FRAC_PI_2 / 2.0 {
        y -= FRAC_PI_2;
    } else if y < -FRAC_PI_2 / 2.0 {
        y += FRAC_PI_2;
    }
    y
}

/// `p` raised by `dz`.
pub fn above(p: [f64; 3], dz: f64) -> [f64; 3] {
    [p[0], p[1], p[2] + dz]
}

/// A phase counter with a step budget per phase, so an expert never waits forever.
#[derive(Debug, Clone, Copy, Default)]
pub struct Phase {
    /// Current phase.
    pub n: u8,
    /// Steps spent in it.
    pub steps: u16,
}

impl Phase {
    /// Moves to phase `n`.
    pub fn go(&mut self, n: u8) {
        self.n = n;
        self.steps = 0;
    }

    /// Counts a step; true when more than `budget` steps were spent in this phase.
    pub fn tick(&mut self, budget: u16) -> bool {
        self.steps += 1;
        self.steps > budget
    }
}

/// Where a pick-and-place goes: the object now, how to hold it and where to let go.
#[derive(Debug, Clone, Copy)]
pub struct PickTarget {
    /// Object centre.
    pub obj: [f64; 3],
    /// Hand yaw for the grasp.
    pub yaw: f64,
    /// Tool point height above the object centre when grasping.
    pub grasp_dz: f64,
    /// Whether the object is between the closed fingers now.
    pub held: bool,
    /// Tool point position at release.
    pub place: [f64; 3],
    /// Height to carry at.
    pub carry_z: f64,
}

/// The pick-and-place routine every carrying expert shares: above, down, close, lift, carry,
/// lower, open, rise. It starts over when the object is lost on the way.
#[derive(Debug, Clone, Copy, Default)]
pub struct PickAndPlace {
    phase: Phase,
}

impl PickAndPlace {
    /// Starts over.
    pub fn reset(&mut self) {
        self.phase = Phase::default();
    }

    /// Whether the routine has let go and risen.
    pub fn done(&self) -> bool {
        self.phase.n >= 8
    }

    /// The next action.
    pub fn step(&mut self, sim: &Sim, g: &PickTarget) -> [f32; 5] {
        let p = &mut self.phase;
        let stuck = p.tick(60);
        let grasp = above(g.obj, g.grasp_dz);
        match p.n {
            0 => {
                let t = sim.tcp();
                if t[2] < grasp[2] + 0.05 && dist_xy(t, g.obj) > 0.03 {
                    // Low and away from the object: rise first, never sweep low across the scene.
                    let up = sim.tcp_target();
                    return toward(sim, [up[0], up[1], g.carry_z], g.yaw, OPEN);
                }
                let wp = above(grasp, 0.07);
                if at(sim, wp, 0.012) && (sim.yaw() - g.yaw).abs() < 0.06 {
                    p.go(1);
                }
                toward(sim, wp, g.yaw, OPEN)
            }
            1 => {
                if at(sim, grasp, 0.006) {
                    p.go(2);
                } else if stuck {
                    p.go(0);
                }
                toward(sim, grasp, g.yaw, OPEN)
            }
            2 => {
                if p.steps >= 6 {
                    p.go(3);
                }
                toward(sim, grasp, g.yaw, CLOSED)
            }
            3 => {
                let t = sim.tcp_target();
                if !g.held && sim.tcp()[2] > g.obj[2] + g.grasp_dz + 0.03 {
                    p.go(0);
                } else if sim.tcp()[2] > g.carry_z - 0.015 {
                    p.go(4);
                }
                toward(sim, [t[0], t[1], g.carry_z], g.yaw, CLOSED)
            }
            4 => {
                let wp = [g.place[0], g.place[1], g.carry_z];
                if !g.held {
                    p.go(0);
                } else if at(sim, wp, 0.01) {
                    p.go(5);
                }
                toward(sim, wp, g.yaw, CLOSED)
            }
            5 => {
                if !g.held {
                    p.go(0);
                } else if at(sim, g.place, 0.006) || stuck {
                    p.go(6);
                }
                toward(sim, g.place, g.yaw, CLOSED)
            }
            6 => {
                if p.steps >= 5 {
                    p.go(7);
                }
                toward(sim, g.place, g.yaw, OPEN)
            }
            _ => {
                let wp = [g.place[0], g.place[1], g.carry_z];
                if at(sim, wp, 0.015) {
                    p.go(8);
                }
                toward(sim, wp, g.yaw, OPEN)
            }
        }
    }
}

/// Whether an object of half-width `half_width` (across the fingers) at `obj` is held: the tool
/// point is at it and the fingers are closed on it, not past it.
pub fn holding(sim: &Sim, obj: [f64; 3], half_width: f64) -> bool {
    dist(sim.tcp(), obj) < 0.025 && sim.opening() < half_width + 0.004 && sim.opening() > half_width - 0.012
}
