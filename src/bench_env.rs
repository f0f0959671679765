//! `tempo bench env`: TempoBench environment throughput on 1 and 2 threads.

use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;
use tempo_adapters::suite::{self, ACTION_DIM, BenchEnv, Setting, SuiteTask, expert_episode};
use tempo_core::Environment;

use crate::output::{Table, write_json};

/// One task's throughput.
#[derive(Debug, Clone, Serialize)]
pub struct EnvRate {
    /// Task id.
    pub task: String,
    /// Environment steps per second on one thread (state observations; median of 3 runs).
    pub steps_per_s_1_thread: f64,
    /// Environment steps per second over two threads together.
    pub steps_per_s_2_threads: f64,
    /// Ratio of the two (ideal: 2).
    pub scaling: f64,
}

/// The whole benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct EnvBench {
    /// Setting.
    pub setting: String,
    /// Steps measured per task and thread.
    pub steps: usize,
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

/// Replays recorded expert actions (so only the environment is timed) for `steps` steps.
fn replay(env: &mut BenchEnv, actions: &[Vec<f32>], steps: usize) -> anyhow::Result<f64> {
    let start = Instant::now();
    let mut n = 0;
    'outer: loop {
        for (seed, ep) in actions.iter().enumerate() {
            env.reset(seed as u64)?;
            for a in ep.chunks_exact(ACTION_DIM) {
                let o = env.step(a)?;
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

/// Runs the benchmark and writes `json` if given.
pub fn run(setting: &str, steps: usize, json: Option<&PathBuf>) -> anyhow::Result<EnvBench> {
    let setting = Setting::named(setting)?;
    let mut tasks = Vec::new();
    for def in suite::all() {
        let task = SuiteTask::load(def.id)?;
        let mut env = BenchEnv::with_task(task.clone(), setting.clone())?;
        let actions: Vec<Vec<f32>> =
            (0..4).map(|s| expert_episode(&mut env, s, true).map(|e| e.actions)).collect::<Result<_, _>>()?;
        replay(&mut env, &actions, steps / 10)?; // warm-up
        // The median of three runs: single runs on a shared 2-core machine vary by up to 30 %.
        let mut runs = [0.0; 3];
        for r in &mut runs {
            *r = replay(&mut env, &actions, steps)?;
        }
        runs.sort_by(f64::total_cmp);
        let one = runs[1];
        let two: f64 = std::thread::scope(|s| {
            let handles: Vec<_> = (0..2)
                .map(|_| {
                    let (task, setting, actions) = (task.clone(), setting.clone(), &actions);
                    s.spawn(move || -> anyhow::Result<f64> {
                        let mut env = BenchEnv::with_task(task, setting)?;
                        replay(&mut env, actions, steps)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("bench thread panicked")).sum::<anyhow::Result<f64>>()
        })?;
        tasks.push(EnvRate {
            task: def.id.into(),
            steps_per_s_1_thread: one,
            steps_per_s_2_threads: two,
            scaling: two / one,
        });
    }
    let render_fps = render_fps(&setting, (steps / 10).max(100))?;
    let bench = EnvBench { setting: setting.name.clone(), steps, tasks, render_fps };
    if let Some(p) = json {
        write_json(p, &bench)?;
    }
    Ok(bench)
}

impl EnvBench {
    /// A markdown table.
    pub fn to_markdown(&self) -> String {
        let mut table = Table::left_right(&["task"], &["steps/s, 1 thread", "steps/s, 2 threads", "scaling"]);
        for t in &self.tasks {
            table.row([
                t.task.clone(),
                format!("{:.0}", t.steps_per_s_1_thread),
                format!("{:.0}", t.steps_per_s_2_threads),
                format!("{:.2}", t.scaling),
            ]);
        }
        let mut s = table.finish();
        match self.render_fps {
            Some(f) => s.push_str(&format!(
                "\n64x64 RGB rendering (pick_place, one step per frame): {f:.0} frames/s\n"
            )),
            None => s.push_str("\nrendering not measured: build with `--features renderer`\n"),
        }
        s
    }
}
