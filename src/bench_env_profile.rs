//! Where one TempoBench environment step spends its time, per task: MuJoCo's phase timers
//! (kinematics, collision, constraint assembly, the solver, integration), the contacts, constraint
//! rows and solver iterations of a step, and our wrapper's share (the step's time outside `mj_step`).
//!
//! Measured on one thread after the throughput rounds, with MuJoCo's timers on
//! ([`PhaseClock`]); their clock reads make `mj_step` slower, so the phases are reported as shares
//! of the timed `mj_step`, and the wrapper's time (which no timer touches) as a share of the untimed
//! step of the throughput rounds.

use serde::Serialize;
use tempo_adapters::suite::BenchEnv;
use tempo_adapters::suite::profile::{PhaseClock, PhaseShares, Phases};

use crate::bench_env::{EnvRate, replay};
use crate::output::Table;

/// One task's profile.
#[derive(Debug, Clone, Serialize)]
pub struct TaskProfile {
    /// Environment steps profiled.
    pub steps: usize,
    /// Mean contacts after a step (`mjData.ncon`).
    pub ncon: f64,
    /// Mean scalar constraint rows after a step (`mjData.nefc`).
    pub nefc: f64,
    /// Mean constraint islands after a step.
    pub nisland: f64,
    /// Mean solver iterations of a step's last physics step, summed over islands.
    pub solver_iter: f64,
    /// Microseconds of one untimed environment step (one over the median steps/s of the rounds).
    pub env_step_us: f64,
    /// Microseconds per environment step outside `mj_step` (our action, task and observation code).
    pub wrapper_us: f64,
    /// `wrapper_us` over `env_step_us`.
    pub wrapper_share: f64,
    /// Microseconds inside the 5 `mj_step` calls of an environment step, timers on.
    pub mj_step_us_timed: f64,
    /// Shares of the timed `mj_step`.
    pub shares: PhaseShares,
}

/// Profiles `steps` replayed steps of `env`; `steps_per_s` is its untimed median rate.
pub fn profile(
    env: &mut BenchEnv,
    actions: &[Vec<f32>],
    steps: usize,
    steps_per_s: f64,
) -> anyhow::Result<TaskProfile> {
    let mut phases = Phases::default();
    {
        let _clock = PhaseClock::install();
        env.take_step_stats(); // timers of the steps before the clock: zero, dropped
        replay(env, actions, steps, |env, wall_us| phases.add(wall_us, &env.take_step_stats()))?;
    }
    Ok(summarise(&phases, steps_per_s))
}

fn summarise(p: &Phases, steps_per_s: f64) -> TaskProfile {
    let env_step_us = 1e6 / steps_per_s;
    let wrapper_us = p.wrapper_us();
    TaskProfile {
        steps: p.steps(),
        ncon: p.ncon(),
        nefc: p.nefc(),
        nisland: p.nisland(),
        solver_iter: p.solver_iter(),
        env_step_us,
        wrapper_us,
        wrapper_share: wrapper_us / env_step_us,
        mj_step_us_timed: p.mj_step_us(),
        shares: p.shares(),
    }
}

/// The profile table.
pub fn markdown(tasks: &[EnvRate]) -> String {
    let mut table = Table::left_right(
        &["task"],
        &[
            "contacts",
            "constraint rows",
            "islands",
            "solver iters",
            "env step us",
            "wrapper",
            "smooth",
            "collision",
            "constraint make",
            "solver",
            "integration",
            "other",
        ],
    );
    let pc = |v: f64| format!("{:.0}%", 100.0 * v);
    for t in tasks {
        let p = &t.profile;
        let s = &p.shares;
        table.row([
            t.task.clone(),
            format!("{:.1}", p.ncon),
            format!("{:.1}", p.nefc),
            format!("{:.1}", p.nisland),
            format!("{:.1}", p.solver_iter),
            format!("{:.1}", p.env_step_us),
            pc(p.wrapper_share),
            pc(s.smooth),
            pc(s.collision),
            pc(s.constraint_make),
            pc(s.solver),
            pc(s.integration),
            pc(s.other),
        ]);
    }
    format!(
        "Where a step's time goes (one thread; means per environment step of 5 physics steps; \
         contacts, rows, islands and iterations after its last physics step). `wrapper`: the step's \
         time outside `mj_step` (our action, task and observation code) over the untimed step; the \
         phases are shares of `mj_step` with MuJoCo's timers on.\n\n{}",
        table.finish()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use tempo_adapters::suite::profile::{NTIMER, STEP_TIMER, StepStats};

    #[test]
    fn the_wrapper_is_the_timed_step_outside_mj_step_over_the_untimed_step() {
        let mut timer_us = [0.0; NTIMER];
        timer_us[STEP_TIMER] = 40.0;
        let stats = StepStats { ncon: 4, nefc: 16, nisland: 2, solver_iter: 6, timer_us };
        let mut p = Phases::default();
        p.add(50.0, &stats);
        // 50 us with timers, 40 in mj_step: 10 us of wrapper over an untimed step of 1e6 / 25000 = 40 us.
        let t = summarise(&p, 25_000.0);
        assert_eq!(t.env_step_us, 40.0);
        assert_eq!(t.wrapper_us, 10.0);
        assert_eq!(t.wrapper_share, 0.25);
        assert_eq!(t.mj_step_us_timed, 40.0);
        assert_eq!((t.ncon, t.nefc, t.nisland, t.solver_iter), (4.0, 16.0, 2.0, 6.0));
    }
}
