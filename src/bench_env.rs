//! `tempo bench env`: TempoBench environment throughput on 1 and 2 threads, in rounds interleaved
//! across the tasks and MuJoCo's own `mj_step` on a contact-free reference scene, so that every
//! figure is also a ratio to a reference measured in the same run; and where each task's step
//! spends its time ([`crate::bench_env_profile`]).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use tempo_adapters::suite::reference::{ReferenceScene, STEPS_PER_CONTROL};
use tempo_adapters::suite::{self, ACTION_DIM, BenchEnv, Setting, SuiteTask, expert_episode};
use tempo_core::Environment;

use crate::bench_env_profile::{TaskProfile, profile};
use crate::machine::Machine;
use crate::output::{Table, write_json};

/// Median and range of one figure over the rounds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spread {
    /// Median over the rounds.
    pub median: f64,
    /// Smallest round.
    pub min: f64,
    /// Largest round.
    pub max: f64,
    /// Every round, in order.
    pub rounds: Vec<f64>,
}

impl Spread {
    /// The spread of `rounds` (non-empty).
    pub fn of(rounds: Vec<f64>) -> Spread {
        let mut sorted = rounds.clone();
        sorted.sort_by(f64::total_cmp);
        Spread {
            median: tempo_core::quantile::linear(&sorted, 0.5),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            rounds,
        }
    }

    /// The per-round ratio `self / other` (rounds paired in order).
    pub fn ratio(&self, other: &Spread) -> Spread {
        Spread::of(self.rounds.iter().zip(&other.rounds).map(|(a, b)| a / b).collect())
    }

    /// `median [min, max]` with `digits` decimals.
    fn show(&self, digits: usize) -> String {
        format!("{:.digits$} [{:.digits$}, {:.digits$}]", self.median, self.min, self.max)
    }
}

/// One task's throughput and profile.
#[derive(Debug, Clone, Serialize)]
pub struct EnvRate {
    /// Task id.
    pub task: String,
    /// Environment steps per second on one thread (state observations; median over the rounds).
    pub steps_per_s_1_thread: f64,
    /// The same per round.
    pub one_thread: Spread,
    /// Steps per second over `reach`'s in the same round.
    pub over_reach: Spread,
    /// Steps per second on one thread with MuJoCo's sleep off (resting objects simulated every
    /// step, the suite's physics before it let them sleep), measured right after each round's
    /// run with sleep.
    pub sleep_off: Spread,
    /// `one_thread` over `sleep_off`, per round: what sleep saves.
    pub sleep_speedup: Spread,
    /// Environment steps per second over two threads together (median over the rounds).
    pub steps_per_s_2_threads: f64,
    /// The same per round.
    pub two_threads: Spread,
    /// Ratio of the two medians (ideal: 2).
    pub scaling: f64,
    /// Where one step's time goes (one thread, MuJoCo's timers on).
    pub profile: TaskProfile,
}

/// The reference: MuJoCo's `mj_step` on its contact-free scene in a bare loop.
#[derive(Debug, Clone, Serialize)]
pub struct Reference {
    /// What it is.
    pub scene: String,
    /// Physics steps per second, per round (one thread; the mean of the runs just before and just
    /// after `reach`'s).
    pub mj_steps_per_s: Spread,
    /// `reach`'s environment steps per second over the reference's physics steps per second divided
    /// by the physics steps of one environment step (5): how close `reach` runs to bare MuJoCo.
    pub reach_over_reference: Spread,
}

/// The whole benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct EnvBench {
    /// Setting.
    pub setting: String,
    /// Steps measured per task, thread and round.
    pub steps: usize,
    /// Rounds; each runs every task (and the reference) once, in suite order.
    pub rounds: usize,
    /// The machine.
    pub machine: Machine,
    /// The reference measured beside the tasks.
    pub reference: Reference,
    /// Per task.
    pub tasks: Vec<EnvRate>,
    /// Frames per second of 64x64 RGB rendering (with a step per frame) on `pick_place`, when built
    /// with the `renderer` feature.
    pub render_fps: Option<f64>,
}

#[cfg(feature = "renderer")]
fn render_fps(setting: &Setting, frames: usize) -> anyhow::Result<Option<f64>> {
    use tempo_adapters::suite::camera::Camera;
    let mut env = BenchEnv::new("pick_place", setting.clone())?;
    let mut cam = Camera::new(&env)?;
    env.reset(0)?;
    cam.capture(&mut env)?; // the first frame sets up the GL context
    let start = Instant::now();
    for _ in 0..frames {
        let a = env.expert_action();
        if env.step(&a)?.done {
            env.reset(0)?;
        }
        std::hint::black_box(cam.capture(&mut env)?);
    }
    Ok(Some(frames as f64 / start.elapsed().as_secs_f64()))
}

#[cfg(not(feature = "renderer"))]
fn render_fps(_setting: &Setting, _frames: usize) -> anyhow::Result<Option<f64>> {
    Ok(None)
}

/// Replays recorded expert actions (so only the environment is timed) for `steps` steps, calling
/// `each` after every step with the step's wall time in microseconds; returns steps per second.
pub(crate) fn replay(
    env: &mut BenchEnv,
    actions: &[Vec<f32>],
    steps: usize,
    mut each: impl FnMut(&mut BenchEnv, f64),
) -> anyhow::Result<f64> {
    let start = Instant::now();
    let mut n = 0;
    'outer: loop {
        for (seed, ep) in actions.iter().enumerate() {
            env.reset(seed as u64)?;
            for a in ep.chunks_exact(ACTION_DIM) {
                let t = Instant::now();
                let o = env.step(a)?;
                each(env, t.elapsed().as_secs_f64() * 1e6);
                n += 1;
                if n >= steps {
                    break 'outer;
                }
                if o.done {
                    break;
                }
            }
        }
    }
    Ok(n as f64 / start.elapsed().as_secs_f64())
}

/// A task compiled, with its environment and the expert actions it replays.
struct Case {
    id: &'static str,
    task: Arc<SuiteTask>,
    env: BenchEnv,
    /// The same task with MuJoCo's sleep off.
    awake: BenchEnv,
    actions: Vec<Vec<f32>>,
}

fn two_threads(case: &Case, setting: &Setting, steps: usize) -> anyhow::Result<f64> {
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|_| {
                let (task, setting, actions) = (case.task.clone(), setting.clone(), &case.actions);
                s.spawn(move || -> anyhow::Result<f64> {
                    let mut env = BenchEnv::with_task(task, setting)?;
                    replay(&mut env, actions, steps, |_, _| {})
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("bench thread panicked")).sum::<anyhow::Result<f64>>()
    })
}

/// Runs the benchmark (`rounds` rounds of `steps` steps per task and thread) and writes `json` if
/// given.
pub fn run(setting: &str, steps: usize, rounds: usize, json: Option<&PathBuf>) -> anyhow::Result<EnvBench> {
    anyhow::ensure!(steps > 0 && rounds > 0, "--steps and --rounds must be at least 1");
    let machine = Machine::read();
    let setting = Setting::named(setting)?;
    let mut cases = Vec::new();
    for def in suite::all() {
        let task = SuiteTask::load(def.id)?;
        let mut env = BenchEnv::with_task(task.clone(), setting.clone())?;
        let actions: Vec<Vec<f32>> =
            (0..4).map(|s| expert_episode(&mut env, s, true).map(|e| e.actions)).collect::<Result<_, _>>()?;
        let mut awake = BenchEnv::with_task(SuiteTask::load_awake(def.id)?, setting.clone())?;
        replay(&mut env, &actions, steps / 10, |_, _| {})?; // warm-up
        replay(&mut awake, &actions, steps / 10, |_, _| {})?;
        cases.push(Case { id: def.id, task, env, awake, actions });
    }
    let mut reference = ReferenceScene::new()?;
    reference.mj_steps_per_s(steps); // warm-up
    // Rounds interleaved: each round measures the reference and every task once, so a change in
    // the machine's load moves all of them in the same round, not one task.
    // The reference runs just before and just after `reach`, which runs first.
    let reach_at = cases.iter().position(|c| c.id == "reach").context("the suite has no task `reach`")?;
    let mut ref_rounds = Vec::with_capacity(rounds);
    let mut one = vec![Vec::with_capacity(rounds); cases.len()];
    let mut off = vec![Vec::with_capacity(rounds); cases.len()];
    let physics_steps = steps * STEPS_PER_CONTROL;
    for _ in 0..rounds {
        let mut order: Vec<usize> = (0..cases.len()).collect();
        order.swap(0, reach_at);
        let before = reference.mj_steps_per_s(physics_steps);
        for (n, &i) in order.iter().enumerate() {
            let case = &mut cases[i];
            one[i].push(replay(&mut case.env, &case.actions, steps, |_, _| {})?);
            if n == 0 {
                ref_rounds.push(0.5 * (before + reference.mj_steps_per_s(physics_steps)));
            }
            off[i].push(replay(&mut case.awake, &case.actions, steps, |_, _| {})?);
        }
    }
    let mut two = vec![Vec::with_capacity(rounds); cases.len()];
    for _ in 0..rounds {
        for (case, r) in cases.iter().zip(&mut two) {
            r.push(two_threads(case, &setting, steps)?);
        }
    }
    let one: Vec<Spread> = one.into_iter().map(Spread::of).collect();
    let reach = one[reach_at].clone();
    let mj = Spread::of(ref_rounds);
    let per_env_step = Spread::of(mj.rounds.iter().map(|r| r / STEPS_PER_CONTROL as f64).collect());
    let reference = Reference {
        scene: "the gantry arm alone, contacts disabled (tempo_adapters::suite::reference)".into(),
        reach_over_reference: reach.ratio(&per_env_step),
        mj_steps_per_s: mj,
    };
    let mut tasks = Vec::new();
    for (((case, one), off), two) in cases.iter_mut().zip(one).zip(off).zip(two) {
        let profile = profile(&mut case.env, &case.actions, steps, one.median)?;
        let (off, two) = (Spread::of(off), Spread::of(two));
        tasks.push(EnvRate {
            task: case.id.into(),
            steps_per_s_1_thread: one.median,
            over_reach: one.ratio(&reach),
            sleep_speedup: one.ratio(&off),
            sleep_off: off,
            steps_per_s_2_threads: two.median,
            scaling: two.median / one.median,
            one_thread: one,
            two_threads: two,
            profile,
        });
    }
    let render_fps = render_fps(&setting, (steps / 10).max(100))?;
    let bench = EnvBench {
        setting: setting.name.clone(),
        steps,
        rounds,
        machine: machine.finish(),
        reference,
        tasks,
        render_fps,
    };
    if let Some(p) = json {
        write_json(p, &bench)?;
        tempo_core::write_atomic(&p.with_extension("md"), bench.to_markdown().as_bytes())?;
    }
    Ok(bench)
}

impl EnvBench {
    /// The markdown tables: throughput, then the profile.
    pub fn to_markdown(&self) -> String {
        let mut table = Table::left_right(
            &["task"],
            &[
                "steps/s, 1 thread",
                "x reach",
                "steps/s, 2 threads",
                "scaling",
                "sleep off: steps/s",
                "sleep speed-up",
            ],
        );
        for t in &self.tasks {
            table.row([
                t.task.clone(),
                t.one_thread.show(0),
                t.over_reach.show(2),
                t.two_threads.show(0),
                format!("{:.2}", t.scaling),
                t.sleep_off.show(0),
                t.sleep_speedup.show(2),
            ]);
        }
        let r = &self.reference;
        let mut s = format!(
            "Median [min, max] over {} rounds interleaved across the tasks; `x reach` is the ratio to \
             `reach` in the same round; `sleep off` is the same task with MuJoCo's sleep turned off, \
             run right after it in each round.\n\n{}",
            self.rounds,
            table.finish()
        );
        s.push_str(&format!(
            "\nReference, MuJoCo's `mj_step` in a bare loop on {} (run just before and just after \
             `reach` in each round): {} physics steps/s; `reach` runs at {} of it (env steps/s over \
             the reference's physics steps/s / 5).\n",
            r.scene,
            r.mj_steps_per_s.show(0),
            r.reach_over_reference.show(3),
        ));
        s.push_str(&format!("\n{}\n", crate::bench_env_profile::markdown(&self.tasks)));
        match self.render_fps {
            Some(f) => s.push_str(&format!(
                "\n64x64 RGB rendering (pick_place, one step per frame): {f:.0} frames/s\n"
            )),
            None => s.push_str("\nrendering not measured: build with `--features renderer`\n"),
        }
        s.push_str(&format!("\nMachine: {}\n", self.machine.summary()));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_median_and_range_and_ratios_pair_rounds() {
        let a = Spread::of(vec![30.0, 10.0, 20.0, 40.0]);
        // Sorted 10, 20, 30, 40: the median interpolates between 20 and 30.
        assert_eq!((a.median, a.min, a.max), (25.0, 10.0, 40.0));
        assert_eq!(a.rounds, vec![30.0, 10.0, 20.0, 40.0]);
        let b = Spread::of(vec![10.0, 10.0, 5.0, 20.0]);
        // Per round: 3, 1, 4, 2 -> median 2.5.
        let r = a.ratio(&b);
        assert_eq!(r.rounds, vec![3.0, 1.0, 4.0, 2.0]);
        assert_eq!((r.median, r.min, r.max), (2.5, 1.0, 4.0));
        assert_eq!(r.show(1), "2.5 [1.0, 4.0]");
    }
}
