//! LeRobot's asynchronous inference (`lerobot.async_inference`'s robot client) as a baseline on the
//! same control loop: an action queue, a request when the queue falls to a fraction `g` of the
//! chunk, and the overlap of old and new chunk merged by a weighted average.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::metrics::OverlapReport;
use super::pipeline::{PipelinedModel, check_period};
use super::timeline::{Link, Mix, Timeline, reset_report};
use crate::chunk::ActionChunk;
use crate::clock::{Clock, SystemClock};
use crate::environment::Environment;
use crate::error::{Error, Result};
use crate::executor::start_episode;
use crate::report::{ChunkEnd, ChunkRecord};
use crate::scheme::SchemeNeeds;
use crate::spec::TaskInfo;

/// The knobs of [`LeRobotAsync`], with LeRobot's defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeRobotParams {
    /// Control period (ms).
    pub period_ms: f64,
    /// `chunk_size_threshold` g: a request goes out when `queue / chunk <= g` (0.5).
    pub g: f64,
    /// Weight of the queued (old) action where old and new chunk overlap; the new one gets the
    /// rest (`aggregate_fn` `weighted_average`: 0.3 old + 0.7 new).
    pub old_weight: f32,
    /// The longest hold (ticks) before the episode fails: a model that never answers.
    pub max_wait_ticks: usize,
}

impl Default for LeRobotParams {
    fn default() -> Self {
        LeRobotParams { period_ms: 25.0, g: 0.5, old_weight: 0.3, max_wait_ticks: 400 }
    }
}

impl LeRobotParams {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        check_period(self.period_ms)?;
        if !(self.g.is_finite() && (0.0..=1.0).contains(&self.g)) {
            return Err(Error::config("lerobot.g", format!("= {}: must be in [0, 1]", self.g)));
        }
        if !(0.0..=1.0).contains(&self.old_weight) {
            return Err(Error::config(
                "lerobot.old_weight",
                format!("= {}: must be in [0, 1]", self.old_weight),
            ));
        }
        if self.max_wait_ticks == 0 {
            return Err(Error::config("lerobot.max_wait_ticks", "= 0: must be >= 1"));
        }
        Ok(())
    }
}

/// LeRobot's trigger: send an observation when `queue / chunk <= g`.
pub fn lerobot_ready(queue: usize, chunk: usize, g: f64) -> bool {
    queue as f64 / chunk as f64 <= g
}

/// LeRobot's aggregation of a new chunk into the queue. The queue holds `old` (flat, `dim`
/// values per action) for the steps from `old_step` on; `new` was predicted at `new_step`. The
/// result holds the actions for the steps from `now` to the new chunk's last one: where the queue
/// has one, `old_weight * old + (1 - old_weight) * new`; elsewhere the new action. Queued actions
/// past the new chunk are dropped, as LeRobot's client does. Returns the number of merged steps.
pub fn lerobot_merge(
    old: &[f32],
    old_step: usize,
    new: &ActionChunk,
    new_step: usize,
    now: usize,
    old_weight: f32,
    out: &mut Vec<f32>,
) -> usize {
    let dim = new.action_dim();
    let old_end = old_step + old.len() / dim;
    out.clear();
    let mut merged = 0;
    for step in now.max(new_step)..new_step + new.horizon() {
        let n = new.action(step - new_step);
        if (old_step..old_end).contains(&step) {
            let o = &old[(step - old_step) * dim..(step - old_step + 1) * dim];
            out.extend(o.iter().zip(n).map(|(o, n)| old_weight * o + (1.0 - old_weight) * n));
            merged += 1;
        } else {
            out.extend_from_slice(n);
        }
    }
    merged
}

/// LeRobot's async robot client on the control loop: one request in flight, sent when the
/// queue falls to `g` of the chunk, on the then-current observation; its chunk, asked at step
/// `s0`, is aligned by the step it arrives at and merged into the queue ([`lerobot_merge`]).
pub struct LeRobotAsync<P> {
    link: Link<P>,
    params: LeRobotParams,
    clock: Box<dyn Clock>,
    max_steps: Option<usize>,
    task: TaskInfo,
    queue: Vec<f32>,
    tags: Vec<Mix>,
    merged: Vec<f32>,
}

impl<P: PipelinedModel> LeRobotAsync<P> {
    /// Checks `params` and the model's spec.
    pub fn new(model: P, params: LeRobotParams) -> Result<Self> {
        params.validate()?;
        model.spec().validate()?;
        Ok(LeRobotAsync {
            link: Link::new(model),
            params,
            clock: Box::new(SystemClock::default()),
            max_steps: None,
            task: TaskInfo::new("", "", "", 1.0),
            queue: Vec::new(),
            tags: Vec::new(),
            merged: Vec::new(),
        })
    }

    /// Overrides the environment's step limit (>= 1).
    pub fn with_max_steps(mut self, max_steps: usize) -> Result<Self> {
        if max_steps == 0 {
            return Err(Error::config("executor.max_steps", "= 0: must be >= 1"));
        }
        self.max_steps = Some(max_steps);
        Ok(self)
    }

    /// The model.
    pub fn model(&self) -> &P {
        &self.link.model
    }

    /// Runs one episode seeded `seed`; the report's scheme is `lerobot-async`.
    pub fn run_episode<E: Environment + ?Sized>(&mut self, env: &mut E, seed: u64) -> Result<OverlapReport> {
        let spec = self.link.model.spec().clone();
        let max_steps = start_episode(env, seed, &spec, self.max_steps, &mut self.task)?;
        let mut report = OverlapReport::default();
        reset_report(&mut report, "lerobot-async", &spec.name, &self.task, seed);
        self.link.reset();
        self.queue.clear();
        self.tags.clear();
        let (dim, chunk) = (spec.action_dim, spec.horizon);
        let mut tl = Timeline::new(max_steps, self.params.max_wait_ticks);
        // The step of the queue's first action, and how many of the newest chunk have run.
        let (mut q_step, mut ran) = (0usize, 0usize);
        let needs = SchemeNeeds::default();
        while !tl.over() {
            loop {
                if let Some(arr) = self.link.poll(tl.ticks, "lerobot-async", needs, self.clock.as_ref())? {
                    let h = arr.out.actions.horizon();
                    report.predicted_actions += h;
                    if arr.s0 + h <= tl.u {
                        report.dropped_chunks += 1;
                        let end = ChunkEnd::Exhausted;
                        report.episode.chunks.push(ChunkRecord {
                            call: arr.call,
                            u: arr.s0,
                            horizon: h,
                            prefix: 0,
                            executed: 0,
                            end,
                            timing: arr.out.timing,
                        });
                        continue;
                    }
                    let po = self.params.old_weight;
                    let n = lerobot_merge(
                        &self.queue,
                        q_step,
                        &arr.out.actions,
                        arr.s0,
                        tl.u,
                        po,
                        &mut self.merged,
                    );
                    std::mem::swap(&mut self.queue, &mut self.merged);
                    let w_new = 1.0 - po;
                    let queued_new = self.tags.get(tl.u - q_step..).into_iter().flatten().map(|m| m.new);
                    let tags: Vec<Mix> = queued_new
                        .take(n)
                        .map(|old| Mix { old, new: arr.call, w_new })
                        .chain(std::iter::repeat(Mix::pure(arr.call)))
                        .take(self.queue.len() / dim)
                        .collect();
                    self.tags = tags;
                    q_step = tl.u;
                    if let Some(last) = report.episode.chunks.last_mut() {
                        last.executed = ran;
                        last.end = ChunkEnd::Replan;
                    }
                    let record = ChunkRecord {
                        call: arr.call,
                        u: arr.s0,
                        horizon: h,
                        prefix: 0,
                        executed: 0,
                        end: ChunkEnd::EpisodeEnd,
                        timing: arr.out.timing,
                    };
                    report.episode.chunks.push(record);
                    ran = 0;
                    continue;
                }
                let queued = self.tags.len() - (tl.u - q_step);
                if !self.link.busy() && lerobot_ready(queued, chunk, self.params.g) {
                    self.link.submit(
                        env.observation(),
                        &self.task,
                        seed,
                        needs,
                        &[],
                        tl.u,
                        tl.ticks,
                        self.clock.as_ref(),
                    )?;
                    continue;
                }
                break;
            }
            let k = tl.u - q_step;
            if k < self.tags.len() {
                let mix = self.tags[k];
                let action = &self.queue[k * dim..(k + 1) * dim];
                tl.execute(env, action, mix, &mut report)?;
                ran += 1;
            } else {
                tl.hold(&spec.name, self.params.period_ms)?;
            }
            self.link.model.tick();
        }
        if let Some(last) = report.episode.chunks.last_mut() {
            last.executed = ran;
        }
        if self.link.busy() {
            report.predicted_actions += chunk;
        }
        tl.finish(&mut report, self.params.period_ms);
        report.episode.calls = self.link.calls;
        report.episode.model_seconds = self.link.model_time.as_secs_f64();
        report.episode.decide_seconds = Duration::ZERO.as_secs_f64();
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_goes_out_at_half_a_chunk() {
        assert!(!lerobot_ready(17, 32, 0.5));
        assert!(lerobot_ready(16, 32, 0.5));
        assert!(lerobot_ready(0, 32, 0.5));
        assert!(!lerobot_ready(1, 32, 0.0));
    }

    #[test]
    fn overlapping_actions_merge_three_tenths_old_seven_tenths_new() {
        // Queue: steps 10..14 hold 1.0 (1-D). New chunk asked at step 11, four actions of 2.0,
        // arriving at step 12: step 11 has passed; steps 12, 13 merge to 0.3 + 1.4 = 1.7;
        // step 14 is new only.
        let new = ActionChunk::new(vec![2.0; 4], 4, 1).unwrap();
        let mut out = Vec::new();
        let merged = lerobot_merge(&[1.0; 4], 10, &new, 11, 12, 0.3, &mut out);
        assert_eq!(merged, 2);
        assert_eq!(out.len(), 3);
        assert!((out[0] - 1.7).abs() < 1e-6 && (out[1] - 1.7).abs() < 1e-6);
        assert_eq!(out[2], 2.0);
        // Queued actions past the new chunk are dropped; an empty queue takes the chunk as it is.
        let mut out = Vec::new();
        assert_eq!(lerobot_merge(&[1.0; 10], 0, &new, 0, 0, 0.3, &mut out), 4);
        assert_eq!(out.len(), 4);
        assert_eq!(lerobot_merge(&[], 0, &new, 5, 5, 0.3, &mut out), 0);
        assert_eq!(out, [2.0; 4]);
    }

    #[test]
    fn params_are_checked() {
        assert!(LeRobotParams::default().validate().is_ok());
        assert!(LeRobotParams { g: 1.5, ..Default::default() }.validate().is_err());
        assert!(LeRobotParams { old_weight: -0.1, ..Default::default() }.validate().is_err());
    }
}
