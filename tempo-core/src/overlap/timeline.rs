//! The control loop's time line: one action or one hold per control tick, and the request in
//! flight with the step it was made at.

use std::time::Duration;

use crate::chunk::ChunkOutput;
use crate::clock::Clock;
use crate::environment::{Environment, Stage};
use crate::error::{Error, Result};
use crate::executor::call_seed;
use crate::model::InferRequest;
use crate::observation::Observation;
use crate::report::StopReason;
use crate::scheme::SchemeNeeds;
use crate::spec::TaskInfo;

use super::metrics::OverlapReport;
use super::pipeline::PipelinedModel;

/// Where an executed action came from: the older and the newer chunk (by call index) and the
/// newer one's weight; a plain action of one chunk is `old == new`, weight 1. A step whose mix
/// differs from the previous step's is a chunk switch for the jerk metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Mix {
    pub old: usize,
    pub new: usize,
    pub w_new: f32,
}

impl Mix {
    /// An action of chunk `call` alone.
    pub fn pure(call: usize) -> Self {
        Mix { old: call, new: call, w_new: 1.0 }
    }
}

/// `(1 - w) * old + w * new`, element by element, into `out`.
pub(crate) fn mix_into(out: &mut Vec<f32>, old: &[f32], new: &[f32], w_new: f32) {
    out.clear();
    out.extend(old.iter().zip(new).map(|(o, n)| (1.0 - w_new) * o + w_new * n));
}

/// Per-episode counters of the control loop: ticks, holds, steps, and the executed actions.
pub(crate) struct Timeline {
    /// Control ticks so far.
    pub ticks: usize,
    /// Ticks the robot held for want of an action.
    pub starved: usize,
    /// Those before the first action.
    startup: usize,
    /// Steps executed (`u`).
    pub u: usize,
    pub max_steps: usize,
    max_wait: usize,
    waited: usize,
    pub stop: Option<StopReason>,
    pub stage: Stage,
    total_reward: f32,
    last_mix: Option<Mix>,
}

impl Timeline {
    /// A fresh time line; a hold of more than `max_wait` ticks in a row is an error.
    pub fn new(max_steps: usize, max_wait: usize) -> Self {
        Timeline {
            ticks: 0,
            starved: 0,
            startup: 0,
            u: 0,
            max_steps,
            max_wait,
            waited: 0,
            stop: None,
            stage: Stage::easy("start"),
            total_reward: 0.0,
            last_mix: None,
        }
    }

    /// Whether the episode is over (stopped, or at the step limit, which it then records).
    pub fn over(&mut self) -> bool {
        if self.stop.is_none() && self.u >= self.max_steps {
            self.stop = Some(StopReason::StepLimit);
        }
        self.stop.is_some()
    }

    /// Executes `action` in this tick, recording it in `report`.
    pub fn execute<E: Environment + ?Sized>(
        &mut self,
        env: &mut E,
        action: &[f32],
        mix: Mix,
        report: &mut OverlapReport,
    ) -> Result<()> {
        let o = env.step(action)?;
        self.u += 1;
        self.ticks += 1;
        self.waited = 0;
        self.total_reward += o.reward;
        self.stage = o.stage;
        report.actions.extend_from_slice(action);
        report.transitions.push(self.last_mix.is_some_and(|m| m != mix));
        self.last_mix = Some(mix);
        if o.done || o.success {
            self.stop = Some(if o.success { StopReason::Success } else { StopReason::Failure });
        }
        Ok(())
    }

    /// Holds in this tick (nothing to execute): a starved tick. Fails when the robot has held
    /// longer than the limit, so that a model that never answers cannot hang the loop.
    pub fn hold(&mut self, model: &str, period_ms: f64) -> Result<()> {
        self.ticks += 1;
        self.starved += 1;
        self.startup += usize::from(self.u == 0);
        self.waited += 1;
        if self.waited > self.max_wait {
            return Err(Error::Refused(format!(
                "model `{model}` gave no answer within {} control ticks ({:.0} ms): give it a call timeout, or raise overlap.max_wait_ticks",
                self.max_wait,
                self.max_wait as f64 * period_ms
            )));
        }
        Ok(())
    }

    /// Writes the episode's outcome and counters into `report`.
    pub fn finish(&self, report: &mut OverlapReport, period_ms: f64) {
        let stop = self.stop.unwrap_or(StopReason::StepLimit);
        let ep = &mut report.episode;
        ep.success = stop == StopReason::Success;
        ep.stop = stop;
        ep.steps = self.u;
        ep.total_reward = self.total_reward;
        report.period_ms = period_ms;
        report.ticks = self.ticks;
        report.starved_ticks = self.starved;
        report.startup_ticks = self.startup;
    }
}

/// The request in flight.
struct Flight {
    s0: usize,
    call: usize,
    tick: usize,
}

/// A chunk that came back: the step its observation was taken at and its call index.
pub(crate) struct Arrival {
    pub out: ChunkOutput,
    pub s0: usize,
    pub call: usize,
}

/// A [`PipelinedModel`] with the loop's bookkeeping: the request in flight, the observation it
/// was made on, call seeds, and the longest round trip seen this episode (in ticks), which the
/// early starts use as the latency to plan for (alignment never uses it).
pub(crate) struct Link<P> {
    pub model: P,
    flight: Option<Flight>,
    /// The observation of the last request.
    pub obs: Observation,
    /// Requests submitted this episode.
    pub calls: usize,
    /// Longest round trip this episode, in ticks.
    pub latency: usize,
    /// Time inside `submit` and `poll`, by the loop's clock.
    pub model_time: Duration,
}

impl<P: PipelinedModel> Link<P> {
    pub fn new(model: P) -> Self {
        Link {
            model,
            flight: None,
            obs: Observation::new(Vec::new(), "", ""),
            calls: 0,
            latency: 0,
            model_time: Duration::ZERO,
        }
    }

    /// A new episode.
    pub fn reset(&mut self) {
        self.model.reset();
        self.flight = None;
        self.calls = 0;
        self.latency = 0;
        self.model_time = Duration::ZERO;
    }

    /// Whether a request is in flight.
    pub fn busy(&self) -> bool {
        self.flight.is_some()
    }

    /// Sends a request on `obs` at step `u`, tick `tick`, seeded by the episode seed and the call,
    /// with the actions the robot commits to while it is out (`prefix`, possibly empty).
    #[allow(clippy::too_many_arguments)]
    pub fn submit(
        &mut self,
        obs: &Observation,
        task: &TaskInfo,
        seed: u64,
        needs: SchemeNeeds,
        prefix: &[f32],
        u: usize,
        tick: usize,
        clock: &dyn Clock,
    ) -> Result<()> {
        if self.busy() {
            return Err(super::pipeline::in_flight_error(&self.model.spec().name));
        }
        let call = self.calls;
        let req = InferRequest::new(obs, task, call_seed(seed, call))
            .with_samples(needs.samples)
            .with_attention(needs.attention)
            .with_prefix(prefix);
        let t0 = clock.now();
        self.model.submit(&req)?;
        self.model_time += clock.now().saturating_sub(t0);
        self.obs.clone_from(obs);
        self.calls += 1;
        self.flight = Some(Flight { s0: u, call, tick });
        Ok(())
    }

    /// The answer, if it came, checked against the model's spec and what the scheme needs.
    pub fn poll(
        &mut self,
        tick: usize,
        scheme: &str,
        needs: SchemeNeeds,
        clock: &dyn Clock,
    ) -> Result<Option<Arrival>> {
        if self.flight.is_none() {
            return Ok(None);
        }
        let t0 = clock.now();
        let got = self.model.poll();
        self.model_time += clock.now().saturating_sub(t0);
        let Some(out) = got else { return Ok(None) };
        let Some(f) = self.flight.take() else { return Ok(None) };
        let out = out?;
        let spec = self.model.spec();
        out.validate(spec)?;
        if out.num_samples() < needs.samples || (needs.attention && out.attention.is_none()) {
            return Err(Error::Capability {
                scheme: scheme.into(),
                model: spec.name.clone(),
                need: format!(
                    "{} samples{} in every output (got {} samples)",
                    needs.samples,
                    if needs.attention { " and the attention map" } else { "" },
                    out.num_samples()
                ),
            });
        }
        self.latency = self.latency.max(tick - f.tick);
        Ok(Some(Arrival { out, s0: f.s0, call: f.call }))
    }
}

/// Resets `r` for a new episode, keeping its buffers.
pub(crate) fn reset_report(r: &mut OverlapReport, scheme: &str, model: &str, task: &TaskInfo, seed: u64) {
    crate::executor::reset_report(&mut r.episode, scheme, model, task, seed);
    r.ticks = 0;
    r.starved_ticks = 0;
    r.startup_ticks = 0;
    r.predicted_actions = 0;
    r.early_starts = 0;
    r.dropped_chunks = 0;
    r.actions.clear();
    r.transitions.clear();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mix_is_a_weighted_average() {
        let mut out = Vec::new();
        mix_into(&mut out, &[1.0, -2.0], &[3.0, 2.0], 0.25);
        assert_eq!(out, [1.5, -1.0]);
        assert_eq!(Mix::pure(3), Mix { old: 3, new: 3, w_new: 1.0 });
    }

    #[test]
    fn holding_too_long_is_an_error_naming_the_model() {
        let mut tl = Timeline::new(10, 2);
        tl.hold("m", 25.0).unwrap();
        tl.hold("m", 25.0).unwrap();
        let err = tl.hold("m", 25.0).unwrap_err().to_string();
        assert!(err.contains("model `m` gave no answer within 2 control ticks (50 ms)"), "{err}");
        assert_eq!((tl.ticks, tl.starved), (3, 3));
    }
}
