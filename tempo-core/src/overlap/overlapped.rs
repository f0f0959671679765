//! Overlapped execution of any [`ExecutionScheme`]: the robot keeps executing while the next call
//! is out, and the call starts early when the monitor's ratio trends toward the replan threshold.

use std::time::Duration;

use super::align::{align_index, blend_weight, start_step, trends_below};
use super::metrics::OverlapReport;
use super::params::OverlapParams;
use super::pipeline::PipelinedModel;
use super::timeline::{Arrival, Link, Mix, Timeline, mix_into, reset_report};
use crate::chunk::ChunkOutput;
use crate::clock::{Clock, SystemClock};
use crate::environment::Environment;
use crate::error::{Error, Result};
use crate::executor::start_episode;
use crate::report::{ChunkEnd, ChunkRecord, DecisionRecord};
use crate::scheme::{ChunkContext, Decision, DecisionContext, ExecutionScheme};
use crate::spec::TaskInfo;

/// The chunk being executed.
struct Active {
    out: ChunkOutput,
    call: usize,
    s0: usize,
    start: usize,
    i: usize,
    prefix: usize,
    /// Actions run while `i < budget` (the prefix, then each decided slice).
    budget: usize,
    /// Where the scheme's plan ends: the horizon when it decides slices, else the prefix's end.
    plan_end: usize,
    slice: Option<usize>,
    ended: Option<ChunkEnd>,
    fell_back: bool,
    /// The step at which the trend wants the next call started.
    early_at: Option<usize>,
    switch_u: usize,
}

impl Active {
    fn record(&self, end: ChunkEnd) -> ChunkRecord {
        let horizon = self.out.actions.horizon();
        ChunkRecord {
            call: self.call,
            u: self.s0,
            horizon,
            prefix: self.prefix,
            executed: self.i - self.start,
            end,
            timing: self.out.timing,
        }
    }
}

/// The chunk a new one blends in from.
struct Prev {
    out: ChunkOutput,
    s0: usize,
    call: usize,
}

/// Runs episodes of an [`ExecutionScheme`] with a [`PipelinedModel`] on a control loop of one
/// action per period, the way [`crate::Executor`] runs them (the prefix `n_p`, then slice
/// decisions, the same decisions in the same places), with one request in flight that can start
/// before the chunk is done with:
///
/// - **early start**: a call starts when the actions the plan has left are no more than the
///   round trip (the longest seen this episode, in ticks) plus `margin`, and when the calibrated
///   ratio of the episode's last `trend_window` decisions, extrapolated to the chunk's next
///   decision, falls below `threshold`, timed so that the answer is there at that decision;
/// - **switch**: a chunk that came back takes over when the current one has ended (the scheme
///   replanned or its plan ran out), at once if it is already there; with `bridge` the robot
///   executes the discarded actions while it waits, else it holds. A chunk started early for a
///   replan that the scheme did not make is dropped (counted in `dropped_chunks`), unless the
///   current chunk runs out before another call could come back;
/// - **alignment**: a chunk asked at step `s0` that takes over at step `s1` is used from index
///   `s1 - s0` ([`align_index`]), with its first `blend` actions ramped in from the old chunk's
///   actions for the same steps ([`blend_weight`]).
pub struct OverlapExecutor<P, S> {
    link: Link<P>,
    scheme: S,
    params: OverlapParams,
    clock: Box<dyn Clock>,
    max_steps: Option<usize>,
    task: TaskInfo,
    scratch: Vec<f32>,
    window: Vec<(usize, f32)>,
}

/// Per-episode state of the loop.
#[derive(Default)]
struct Run {
    active: Option<Active>,
    prev: Option<Prev>,
    pending: Option<Arrival>,
    t: usize,
    decide_time: Duration,
    /// The answer in flight is to be dropped (the replan it was started for did not come).
    stale: bool,
}

impl<P: PipelinedModel, S: ExecutionScheme> OverlapExecutor<P, S> {
    /// Checks `params`, the model's spec and the scheme against it.
    pub fn new(model: P, mut scheme: S, params: OverlapParams) -> Result<Self> {
        params.validate()?;
        model.spec().validate()?;
        scheme.bind(model.spec())?;
        if params.inpaint && !model.spec().inpainting {
            return Err(Error::Capability {
                scheme: format!("{}, overlapped with inpaint", scheme.name()),
                model: model.spec().name.clone(),
                need: "calls that honour a committed prefix (ModelSpec::inpainting: the zoo's FastWAM-style models on runtime burn have it)".into(),
            });
        }
        Ok(OverlapExecutor {
            link: Link::new(model),
            scheme,
            params,
            clock: Box::new(SystemClock::default()),
            max_steps: None,
            task: TaskInfo::new("", "", "", 1.0),
            scratch: Vec::new(),
            window: Vec::new(),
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

    /// Sets the clock that times model calls and decisions (default: [`SystemClock`]).
    pub fn with_clock(mut self, clock: impl Clock + 'static) -> Self {
        self.clock = Box::new(clock);
        self
    }

    /// The knobs.
    pub fn params(&self) -> &OverlapParams {
        &self.params
    }

    /// The model.
    pub fn model(&self) -> &P {
        &self.link.model
    }

    /// The scheme (calibration state lives there).
    pub fn scheme(&self) -> &S {
        &self.scheme
    }

    /// Runs one episode seeded `seed`.
    pub fn run_episode<E: Environment + ?Sized>(&mut self, env: &mut E, seed: u64) -> Result<OverlapReport> {
        let mut report = OverlapReport::default();
        self.run_episode_into(env, seed, &mut report)?;
        Ok(report)
    }

    /// Runs one episode into `report`, reusing its buffers.
    pub fn run_episode_into<E: Environment + ?Sized>(
        &mut self,
        env: &mut E,
        seed: u64,
        report: &mut OverlapReport,
    ) -> Result<()> {
        let max_steps = start_episode(env, seed, self.link.model.spec(), self.max_steps, &mut self.task)?;
        let model = self.link.model.spec().name.clone();
        reset_report(report, self.scheme.name(), &model, &self.task, seed);
        self.link.reset();
        self.scheme.on_episode_start(&self.task)?;
        let mut tl = Timeline::new(max_steps, self.params.max_wait_ticks);
        let mut run = Run::default();
        self.window.clear();
        while !tl.over() {
            while self.settle(env, seed, &tl, &mut run, report)? {}
            match self.next_action(&mut run, tl.u) {
                Some(mix) => {
                    tl.execute(env, &self.scratch, mix, report)?;
                    if let Some(a) = run.active.as_mut() {
                        a.i += 1;
                    }
                }
                None => tl.hold(&model, self.params.period_ms)?,
            }
            self.link.model.tick();
        }
        if let Some(a) = &run.active {
            report.episode.chunks.push(a.record(ChunkEnd::EpisodeEnd));
        }
        if self.link.busy() {
            report.predicted_actions += self.link.model.spec().horizon;
        }
        tl.finish(report, self.params.period_ms);
        let ep = &mut report.episode;
        ep.calls = self.link.calls;
        ep.model_seconds = self.link.model_time.as_secs_f64();
        ep.decide_seconds = run.decide_time.as_secs_f64();
        self.scheme.on_episode_end(ep.success)
    }

    /// One round of what happens between two ticks: an answer comes in, a chunk takes over, the
    /// scheme decides a slice, a call starts. Returns whether anything happened (the loop repeats
    /// rounds until nothing does, so a zero-latency answer is used in the tick it was asked in).
    fn settle<E: Environment + ?Sized>(
        &mut self,
        env: &E,
        seed: u64,
        tl: &Timeline,
        run: &mut Run,
        report: &mut OverlapReport,
    ) -> Result<bool> {
        let needs = self.scheme.needs();
        if run.pending.is_none()
            && let Some(arr) = self.link.poll(tl.ticks, self.scheme.name(), needs, self.clock.as_ref())?
        {
            report.predicted_actions += arr.out.actions.horizon();
            // An answer the scheme's continue made unneeded is still the freshest chunk if the
            // scheme has replanned since.
            let running = run.active.as_ref().is_some_and(|a| a.ended.is_none());
            if std::mem::take(&mut run.stale) && running {
                dropped(report, &arr);
            } else {
                run.pending = Some(arr);
            }
            return Ok(true);
        }
        if run.active.as_ref().is_none_or(|a| a.ended.is_some())
            && let Some(arr) = run.pending.take()
        {
            self.switch(arr, tl, run, report)?;
            return Ok(true);
        }
        if let Some(a) = run.active.as_mut()
            && a.ended.is_none()
            && a.i == a.budget
        {
            match a.slice.filter(|_| a.i < a.plan_end) {
                None => a.ended = Some(ChunkEnd::Exhausted),
                Some(slice) => {
                    let h = a.out.actions.horizon();
                    let n_t = slice.min(h - a.i);
                    let t0 = self.clock.now();
                    let cx = DecisionContext::new(
                        env.observation(),
                        &self.task,
                        &a.out,
                        a.out.actions.steps(a.i, h),
                        n_t,
                        tl.u,
                        run.t,
                    );
                    let outcome = self.scheme.decide(&cx)?;
                    run.decide_time += self.clock.now().saturating_sub(t0);
                    if outcome.fallback && !a.fell_back {
                        a.fell_back = true;
                        report.episode.monitor_failures += 1;
                    }
                    report.episode.decisions.push(DecisionRecord {
                        call: a.call,
                        t: run.t,
                        u: tl.u,
                        n_t,
                        decision: outcome.decision,
                        stage: tl.stage.clone(),
                        fallback: outcome.fallback,
                        signals: outcome.signals,
                    });
                    run.t += 1;
                    let ratio = outcome.signals.ratio;
                    if self.params.early_start && ratio.is_finite() {
                        if self.window.len() == self.params.trend_window {
                            self.window.remove(0);
                        }
                        self.window.push((tl.u, ratio));
                    }
                    if outcome.decision == Decision::Continue {
                        a.budget = a.i + n_t;
                        // An early chunk was insurance against this replan: drop it unless the
                        // chunk runs out before another could come back.
                        let lead = self.link.latency + self.params.margin;
                        if a.plan_end - a.i > lead {
                            if let Some(arr) = run.pending.take() {
                                dropped(report, &arr);
                            }
                            run.stale = self.link.busy();
                        }
                        a.early_at = self.early_at(tl.u, tl.u + n_t);
                    } else {
                        a.ended = Some(ChunkEnd::Replan);
                    }
                }
            }
            return Ok(true);
        }
        if self.link.busy() || run.pending.is_some() {
            return Ok(false);
        }
        let need = run.active.as_ref().is_none_or(|a| a.ended.is_some());
        let early = !need
            && self.params.early_start
            && run.active.as_ref().is_some_and(|a| {
                a.plan_end - a.i <= self.link.latency + self.params.margin
                    || a.early_at.is_some_and(|s| tl.u >= s)
            });
        if !(need || early) {
            return Ok(false);
        }
        let prefix = match run.active.as_ref() {
            Some(a) if self.params.inpaint => committed(a, self.params.bridge, self.link.latency),
            _ => &[],
        };
        self.link.submit(
            env.observation(),
            &self.task,
            seed,
            needs,
            prefix,
            tl.u,
            tl.ticks,
            self.clock.as_ref(),
        )?;
        report.early_starts += usize::from(early);
        if let Some(a) = run.active.as_mut() {
            a.early_at = None;
        }
        Ok(true)
    }

    /// When to start a call whose answer is due at the decision at step `due`, if the ratio trends
    /// below the threshold by then (`None`: no early start).
    fn early_at(&self, now: usize, due: usize) -> Option<usize> {
        (self.params.early_start && trends_below(&self.window, due, self.params.threshold))
            .then(|| start_step(now, due, self.link.latency, self.params.margin))
    }

    /// `arr` takes over from the chunk that ended, aligned by the step the robot reached.
    fn switch(
        &mut self,
        arr: Arrival,
        tl: &Timeline,
        run: &mut Run,
        report: &mut OverlapReport,
    ) -> Result<()> {
        let h = arr.out.actions.horizon();
        let Some(start) = align_index(arr.s0, tl.u, h) else {
            dropped(report, &arr);
            return Ok(());
        };
        let t0 = self.clock.now();
        let cx = ChunkContext::new(&arr.out, &self.link.obs, &self.task, tl.u, arr.call);
        let plan = self.scheme.plan_chunk(&cx)?;
        run.decide_time += self.clock.now().saturating_sub(t0);
        if let Some(old) = run.active.take() {
            report.episode.chunks.push(old.record(old.ended.unwrap_or(ChunkEnd::Replan)));
            run.prev = Some(Prev { out: old.out, s0: old.s0, call: old.call });
        }
        let prefix = plan.prefix.clamp(1, h - start);
        let slice = plan.slice.map(|s| s.max(1));
        let early_at = slice.and_then(|_| self.early_at(tl.u, tl.u + prefix));
        run.active = Some(Active {
            out: arr.out,
            call: arr.call,
            s0: arr.s0,
            start,
            i: start,
            prefix,
            budget: start + prefix,
            plan_end: if slice.is_some() { h } else { start + prefix },
            slice,
            ended: None,
            fell_back: false,
            early_at,
            switch_u: tl.u,
        });
        Ok(())
    }

    /// The action of this tick into the scratch buffer, with its mix; `None` to hold.
    fn next_action(&mut self, run: &mut Run, u: usize) -> Option<Mix> {
        let a = run.active.as_ref()?;
        let h = a.out.actions.horizon();
        let runs = match a.ended {
            None => a.i < a.budget,
            Some(_) => self.params.bridge && a.i < h,
        };
        if !runs {
            return None;
        }
        let new = a.out.actions.action(a.i);
        let j = u - a.switch_u;
        if let Some(p) =
            run.prev.as_ref().filter(|p| j < self.params.blend && u - p.s0 < p.out.actions.horizon())
        {
            let w = blend_weight(j, self.params.blend, self.params.blend_shape);
            mix_into(&mut self.scratch, p.out.actions.action(u - p.s0), new, w);
            return Some(Mix { old: p.call, new: a.call, w_new: w });
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(new);
        Some(Mix::pure(a.call))
    }
}

/// The actions of `a` the robot will surely execute during a round trip of `latency` ticks from
/// now: the plan's budget, or with `bridge` everything up to the horizon; none after a replan
/// without `bridge` (the robot holds). Fewer than the horizon, as a prefix must be.
fn committed(a: &Active, bridge: bool, latency: usize) -> &[f32] {
    let h = a.out.actions.horizon();
    let end = match (a.ended, bridge) {
        (_, true) => h,
        (None, false) => a.budget,
        (Some(_), false) => a.i,
    };
    let end = end.min(a.i + latency).min(a.i + h - 1);
    a.out.actions.steps(a.i, end.max(a.i))
}

/// Records a chunk that is not used: it came back after its last step, or as insurance against a
/// replan that did not happen.
fn dropped(report: &mut OverlapReport, arr: &Arrival) {
    report.dropped_chunks += 1;
    let (call, u, horizon, timing) = (arr.call, arr.s0, arr.out.actions.horizon(), arr.out.timing);
    report.episode.chunks.push(ChunkRecord {
        call,
        u,
        horizon,
        prefix: 0,
        executed: 0,
        end: ChunkEnd::Exhausted,
        timing,
    });
}
