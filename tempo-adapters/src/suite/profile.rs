//! Where a TempoBench step's time goes: MuJoCo's own timers (collision, constraint assembly and
//! solve, integration), the contacts and constraint rows of the last physics step, and the
//! solver's iterations.
//!
//! MuJoCo records its timers only while a clock callback (`mjcb_time`) is installed; [`PhaseClock`]
//! installs one for its lifetime. The callback is one global of the process and costs every timed
//! phase a clock read, so throughput is measured without it and the phases with it, one after the
//! other.

use std::sync::OnceLock;
use std::time::Instant;

use mujoco_rs::mujoco_c::{mjtNum, mjtTimer};
use serde::Serialize;

use super::env::BenchEnv;

/// Values in a MuJoCo timer array.
pub const NTIMER: usize = mjtTimer::mjNTIMER as usize;

/// The index in [`StepStats::timer_us`] of the whole `mj_step`, whose timer encloses the others.
pub const STEP_TIMER: usize = mjtTimer::mjTIMER_STEP as usize;
const STEP: usize = STEP_TIMER;

/// The clock MuJoCo reads while a [`PhaseClock`] lives: microseconds since the first read.
extern "C" fn clock_us() -> mjtNum {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    EPOCH.get_or_init(Instant::now).elapsed().as_secs_f64() * 1e6
}

/// MuJoCo's phase timers, on while this guard lives (the process's `mjcb_time` callback).
///
/// Install it only while no other thread steps a simulation: the callback is one global of the
/// process, read by every `mj_step`.
pub struct PhaseClock(());

impl PhaseClock {
    /// Turns MuJoCo's timers on.
    pub fn install() -> PhaseClock {
        // SAFETY: `mjcb_time` is MuJoCo's documented clock hook, a plain function pointer that
        // `mj_step` reads at each timed phase; `clock_us` is an `extern "C"` function that lives for
        // the program's lifetime and does not unwind. The caller keeps other threads from stepping
        // while it is written (see the type's documentation).
        #[allow(unsafe_code)]
        unsafe {
            mujoco_rs::mujoco_c::mjcb_time = Some(clock_us);
        }
        PhaseClock(())
    }
}

impl Drop for PhaseClock {
    fn drop(&mut self) {
        // SAFETY: as in `install`; `None` turns the timers off again.
        #[allow(unsafe_code)]
        unsafe {
            mujoco_rs::mujoco_c::mjcb_time = None;
        }
    }
}

/// What one environment step left in MuJoCo's data: the last physics step's contacts, constraint
/// rows and solver iterations, and the timers of all its physics steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    /// Contacts detected (`mjData.ncon`).
    pub ncon: usize,
    /// Scalar constraint rows (`mjData.nefc`): contacts' friction pyramid edges, joint limits,
    /// the fingers' equality.
    pub nefc: usize,
    /// Constraint islands solved separately (`mjData.nisland`).
    pub nisland: usize,
    /// Solver iterations, summed over the islands (`mjData.solver_niter`).
    pub solver_iter: usize,
    /// Microseconds per MuJoCo timer (`mjtTimer` order) since the last call, all zero unless a
    /// [`PhaseClock`] is installed.
    pub timer_us: [f64; NTIMER],
}

impl StepStats {
    /// Microseconds inside `mj_step` (the timer that encloses all the others).
    pub fn mj_step_us(&self) -> f64 {
        self.timer_us[STEP]
    }
}

impl BenchEnv {
    /// The statistics of the last step (see [`StepStats`]); the timers are read and set back to
    /// zero, so each call reports the physics steps since the previous one (or the reset).
    pub fn take_step_stats(&mut self) -> StepStats {
        let d = &mut self.sim.data;
        let nisland = d.nisland().max(0) as usize;
        let solver_iter = d.solver_niter()[..nisland.max(1)].iter().map(|&n| n.max(0) as usize).sum();
        let mut timer_us = [0.0; NTIMER];
        for (t, stat) in timer_us.iter_mut().zip(d.timer_mut().iter_mut()) {
            *t = stat.duration;
            stat.duration = 0.0;
            stat.number = 0;
        }
        StepStats {
            ncon: d.ncon().max(0) as usize,
            nefc: d.nefc().max(0) as usize,
            nisland,
            solver_iter,
            timer_us,
        }
    }
}

/// Shares of the timed `mj_step` (fractions; with `other` they sum to 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PhaseShares {
    /// Forward kinematics, body inertias, velocity-dependent and actuator forces
    /// (`mjTIMER_POS_KINEMATICS`, `_POS_INERTIA`, `_VELOCITY`, `_ACTUATION`).
    pub smooth: f64,
    /// Collision detection, broad and narrow phase (`mjTIMER_POS_COLLISION`).
    pub collision: f64,
    /// Constraint assembly: rows, Jacobians, the constraint-space inertia (`mjTIMER_POS_MAKE`,
    /// `_POS_PROJECT`).
    pub constraint_make: f64,
    /// The constraint solver (`mjTIMER_CONSTRAINT`).
    pub solver: f64,
    /// Integration (`mjTIMER_ADVANCE`).
    pub integration: f64,
    /// The rest of `mj_step`, outside its timed phases.
    pub other: f64,
}

/// Mean per environment step of [`StepStats`] over many steps, with the wall time of the steps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Phases {
    steps: usize,
    wall_us: f64,
    ncon: f64,
    nefc: f64,
    nisland: f64,
    solver_iter: f64,
    timer_us: [f64; NTIMER],
}

impl Phases {
    /// Adds one environment step that took `wall_us` microseconds (the whole `Environment::step`).
    pub fn add(&mut self, wall_us: f64, s: &StepStats) {
        self.steps += 1;
        self.wall_us += wall_us;
        self.ncon += s.ncon as f64;
        self.nefc += s.nefc as f64;
        self.nisland += s.nisland as f64;
        self.solver_iter += s.solver_iter as f64;
        for (t, v) in self.timer_us.iter_mut().zip(s.timer_us) {
            *t += v;
        }
    }

    /// Environment steps added.
    pub fn steps(&self) -> usize {
        self.steps
    }

    fn mean(&self, total: f64) -> f64 {
        if self.steps == 0 { 0.0 } else { total / self.steps as f64 }
    }

    /// Mean wall time of one environment step (us).
    pub fn env_step_us(&self) -> f64 {
        self.mean(self.wall_us)
    }

    /// Mean time inside `mj_step` per environment step (us): its physics steps together.
    pub fn mj_step_us(&self) -> f64 {
        self.mean(self.timer_us[STEP])
    }

    /// Mean time of one environment step outside `mj_step` (us): the action's clipping and noise,
    /// the task's success, failure, stage and observation code.
    pub fn wrapper_us(&self) -> f64 {
        (self.env_step_us() - self.mj_step_us()).max(0.0)
    }

    fn timer_sum(&self, ts: &[mjtTimer]) -> f64 {
        ts.iter().map(|&t| self.mean(self.timer_us[t as usize])).sum()
    }

    /// The phases' shares of the timed `mj_step` (all zero when nothing was timed).
    pub fn shares(&self) -> PhaseShares {
        use mjtTimer::*;
        let mj = self.mj_step_us();
        let share = |ts: &[mjtTimer]| if mj > 0.0 { self.timer_sum(ts) / mj } else { 0.0 };
        let smooth =
            share(&[mjTIMER_POS_KINEMATICS, mjTIMER_POS_INERTIA, mjTIMER_VELOCITY, mjTIMER_ACTUATION]);
        let collision = share(&[mjTIMER_POS_COLLISION]);
        let constraint_make = share(&[mjTIMER_POS_MAKE, mjTIMER_POS_PROJECT]);
        let solver = share(&[mjTIMER_CONSTRAINT]);
        let integration = share(&[mjTIMER_ADVANCE]);
        let timed = smooth + collision + constraint_make + solver + integration;
        let other = if mj > 0.0 { (1.0 - timed).max(0.0) } else { 0.0 };
        PhaseShares { smooth, collision, constraint_make, solver, integration, other }
    }

    /// Mean contacts after a step.
    pub fn ncon(&self) -> f64 {
        self.mean(self.ncon)
    }

    /// Mean constraint rows after a step.
    pub fn nefc(&self) -> f64 {
        self.mean(self.nefc)
    }

    /// Mean constraint islands after a step.
    pub fn nisland(&self) -> f64 {
        self.mean(self.nisland)
    }

    /// Mean solver iterations of the last physics step of an environment step.
    pub fn solver_iter(&self) -> f64 {
        self.mean(self.solver_iter)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(ncon: usize, nefc: usize, iter: usize, step_us: f64, collision_us: f64) -> StepStats {
        let mut timer_us = [0.0; NTIMER];
        timer_us[STEP] = step_us;
        timer_us[mjtTimer::mjTIMER_POS_COLLISION as usize] = collision_us;
        timer_us[mjtTimer::mjTIMER_CONSTRAINT as usize] = step_us / 2.0;
        timer_us[mjtTimer::mjTIMER_POS_KINEMATICS as usize] = step_us / 10.0;
        StepStats { ncon, nefc, nisland: 1, solver_iter: iter, timer_us }
    }

    #[test]
    fn phases_average_per_environment_step_and_the_wrapper_is_the_rest() {
        let mut p = Phases::default();
        assert_eq!(p.env_step_us(), 0.0);
        p.add(30.0, &stats(4, 16, 3, 20.0, 5.0));
        p.add(50.0, &stats(8, 32, 5, 40.0, 7.0));
        assert_eq!(p.steps(), 2);
        // (30 + 50) / 2 = 40 us per step, (20 + 40) / 2 = 30 inside mj_step: 10 us outside it.
        assert_eq!(p.env_step_us(), 40.0);
        assert_eq!(p.mj_step_us(), 30.0);
        assert_eq!(p.wrapper_us(), 10.0);
        // Of the 30 us in mj_step: collision (5 + 7) / 2 = 6 (20%), the solver 15 (50%), kinematics
        // 3 (10%), the remaining 20% untimed.
        let s = p.shares();
        assert!((s.collision - 0.2).abs() < 1e-12 && (s.solver - 0.5).abs() < 1e-12, "{s:?}");
        assert!((s.smooth - 0.1).abs() < 1e-12 && (s.other - 0.2).abs() < 1e-12, "{s:?}");
        assert_eq!((s.constraint_make, s.integration), (0.0, 0.0));
        assert_eq!(Phases::default().shares().other, 0.0);
        assert_eq!((p.ncon(), p.nefc(), p.solver_iter(), p.nisland()), (6.0, 24.0, 4.0, 1.0));
    }

    #[test]
    fn step_stats_are_read_once_and_zeroed() {
        use tempo_core::Environment;
        let mut env = BenchEnv::new("stack", super::super::Setting::clean()).unwrap();
        env.step(&[0.0, 0.0, -1.0, 0.0, 1.0]).unwrap();
        let s = env.take_step_stats();
        // Both cubes rest on the table: their contacts are there from the first step.
        assert!(s.ncon >= 2 && s.nefc >= s.ncon, "{s:?}");
        assert!(env.take_step_stats().timer_us.iter().all(|&t| t == 0.0));
    }
}
