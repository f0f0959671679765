//! The pipelined model interface: submit a request, poll for its answer, one request in flight.

use crate::chunk::ChunkOutput;
use crate::error::{Error, Result};
use crate::model::{InferRequest, WorldActionModel};
use crate::spec::ModelSpec;

/// A WAM called without blocking: [`submit`](Self::submit) sends a request on the then-current
/// observation and [`poll`](Self::poll) returns its answer once it is there. One request is in
/// flight at most (the openpi websocket protocol is lock-step), so a second `submit` before the
/// answer was polled is an error.
///
/// The overlapped loops ([`super::OverlapExecutor`], [`super::LeRobotAsync`]) call
/// [`tick`](Self::tick) once per control period; a model in virtual time ([`SimulatedLatency`])
/// counts the ticks, a real client (a websocket connection, a worker thread) ignores them and
/// answers when its answer has come. A non-blocking client implements it in a few lines:
///
/// ```
/// use tempo_core::overlap::PipelinedModel;
/// use tempo_core::{ActionChunk, ChunkOutput, InferRequest, ModelSpec, Result};
/// /// Answers every request on the second poll after it.
/// struct SlowHold { spec: ModelSpec, polls: Option<u32> }
/// impl PipelinedModel for SlowHold {
///     fn spec(&self) -> &ModelSpec { &self.spec }
///     fn submit(&mut self, _req: &InferRequest<'_>) -> Result<()> { self.polls = Some(0); Ok(()) }
///     fn poll(&mut self) -> Option<Result<ChunkOutput>> {
///         let n = self.polls.as_mut()?;
///         *n += 1;
///         let (h, d) = (self.spec.horizon, self.spec.action_dim);
///         (*n == 2).then(|| { self.polls = None; ActionChunk::new(vec![0.0; h * d], h, d).map(ChunkOutput::new) })
///     }
/// }
/// let mut m = SlowHold { spec: ModelSpec::new("hold", 2, 8, 6), polls: None };
/// # let obs = tempo_core::Observation::new(vec![0.0; 2], "t", "hold still");
/// # let task = tempo_core::TaskInfo::new("t", "hold still", "clean", 50.0);
/// m.submit(&InferRequest::new(&obs, &task, 7))?;
/// assert!(m.poll().is_none());
/// assert_eq!(m.poll().unwrap()?.actions.horizon(), 8);
/// # Ok::<(), tempo_core::Error>(())
/// ```
pub trait PipelinedModel: Send {
    /// What the model produces.
    fn spec(&self) -> &ModelSpec;
    /// Sends one request; fails when one is already in flight.
    fn submit(&mut self, req: &InferRequest<'_>) -> Result<()>;
    /// The answer of the request in flight, once it has arrived (`None` before, and when nothing
    /// was submitted).
    fn poll(&mut self) -> Option<Result<ChunkOutput>>;
    /// One control period passed.
    fn tick(&mut self) {}
    /// Called at the start of every episode (drops an answer still in flight).
    fn reset(&mut self) {}
}

impl<P: PipelinedModel + ?Sized> PipelinedModel for Box<P> {
    fn spec(&self) -> &ModelSpec {
        (**self).spec()
    }
    fn submit(&mut self, req: &InferRequest<'_>) -> Result<()> {
        (**self).submit(req)
    }
    fn poll(&mut self) -> Option<Result<ChunkOutput>> {
        (**self).poll()
    }
    fn tick(&mut self) {
        (**self).tick()
    }
    fn reset(&mut self) {
        (**self).reset()
    }
}

/// Control ticks a call of `latency_ms` takes at a control period of `period_ms`:
/// `ceil(latency / period)` (0 for a zero latency: the answer is there in the tick it was asked in).
pub fn latency_ticks(latency_ms: f64, period_ms: f64) -> usize {
    // A hair below the exact quotient, so that 50 / 25 is 2 ticks and not 3 from rounding.
    ((latency_ms / period_ms) * (1.0 - 1e-12)).ceil().max(0.0) as usize
}

/// A blocking [`WorldActionModel`] made pipelined in virtual time: the chunk is computed at
/// submission, on the observation of that moment, and [`poll`](PipelinedModel::poll) returns it
/// [`latency_ticks`] control ticks later. Deterministic: no thread, no clock, no sleep.
pub struct SimulatedLatency<M> {
    model: M,
    ticks: usize,
    latency_ms: f64,
    in_flight: Option<(Result<ChunkOutput>, usize)>,
}

impl<M: WorldActionModel> SimulatedLatency<M> {
    /// `model` answering `latency_ms` after each request, at control period `period_ms`.
    ///
    /// Fails with [`Error::Config`] unless the latency is finite and >= 0 and the period finite
    /// and positive.
    pub fn new(model: M, latency_ms: f64, period_ms: f64) -> Result<Self> {
        if !(latency_ms.is_finite() && latency_ms >= 0.0) {
            return Err(Error::config(
                "overlap.latency_ms",
                format!("= {latency_ms}: must be >= 0 and finite"),
            ));
        }
        check_period(period_ms)?;
        Ok(SimulatedLatency {
            model,
            ticks: latency_ticks(latency_ms, period_ms),
            latency_ms,
            in_flight: None,
        })
    }

    /// Control ticks between a request and its answer.
    pub fn latency_ticks(&self) -> usize {
        self.ticks
    }

    /// The simulated latency (ms).
    pub fn latency_ms(&self) -> f64 {
        self.latency_ms
    }

    /// The wrapped model.
    pub fn model(&self) -> &M {
        &self.model
    }
}

/// Checks a control period.
pub(crate) fn check_period(period_ms: f64) -> Result<()> {
    if period_ms.is_finite() && period_ms > 0.0 {
        Ok(())
    } else {
        Err(Error::config("overlap.period_ms", format!("= {period_ms}: must be positive and finite")))
    }
}

impl<M: WorldActionModel> PipelinedModel for SimulatedLatency<M> {
    fn spec(&self) -> &ModelSpec {
        self.model.spec()
    }

    fn submit(&mut self, req: &InferRequest<'_>) -> Result<()> {
        if self.in_flight.is_some() {
            return Err(in_flight_error(&self.model.spec().name));
        }
        self.in_flight = Some((self.model.infer(req), self.ticks));
        Ok(())
    }

    fn poll(&mut self) -> Option<Result<ChunkOutput>> {
        match &self.in_flight {
            Some((_, 0)) => self.in_flight.take().map(|(out, _)| out),
            _ => None,
        }
    }

    fn tick(&mut self) {
        if let Some((_, left)) = &mut self.in_flight {
            *left = left.saturating_sub(1);
        }
    }

    fn reset(&mut self) {
        self.in_flight = None;
        self.model.reset();
    }
}

/// The error of a second request while one is in flight.
pub(crate) fn in_flight_error(model: &str) -> Error {
    Error::Refused(format!(
        "model `{model}` already has a request in flight: poll its answer before submitting another (one request at a time, as the openpi protocol)"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::ActionChunk;
    use crate::observation::Observation;
    use crate::spec::TaskInfo;

    /// Answers with its call count in every value.
    struct Count(ModelSpec, f32);
    impl WorldActionModel for Count {
        fn spec(&self) -> &ModelSpec {
            &self.0
        }
        fn infer(&mut self, _req: &InferRequest<'_>) -> Result<ChunkOutput> {
            self.1 += 1.0;
            Ok(ChunkOutput::new(ActionChunk::new(vec![self.1; 4], 4, 1)?))
        }
    }

    #[test]
    fn latency_rounds_up_to_whole_ticks() {
        assert_eq!(latency_ticks(0.0, 25.0), 0);
        assert_eq!(latency_ticks(1.0, 25.0), 1);
        assert_eq!(latency_ticks(50.0, 25.0), 2);
        assert_eq!(latency_ticks(60.0, 25.0), 3);
        assert_eq!(latency_ticks(200.0, 25.0), 8);
        assert_eq!(latency_ticks(0.3 * 3.0, 0.3), 3);
    }

    #[test]
    fn the_answer_comes_after_its_ticks_and_one_request_flies_at_a_time() {
        let obs = Observation::new(vec![0.0], "t", "i");
        let task = TaskInfo::new("t", "i", "clean", 10.0);
        let req = InferRequest::new(&obs, &task, 1);
        let mut m = SimulatedLatency::new(Count(ModelSpec::new("c", 1, 4, 3), 0.0), 50.0, 25.0).unwrap();
        assert_eq!(m.latency_ticks(), 2);
        assert!(m.poll().is_none(), "nothing submitted");
        m.submit(&req).unwrap();
        let err = m.submit(&req).unwrap_err();
        assert!(err.to_string().contains("already has a request in flight"), "{err}");
        assert!(m.poll().is_none());
        m.tick();
        assert!(m.poll().is_none());
        m.tick();
        assert_eq!(m.poll().unwrap().unwrap().actions.as_slice()[0], 1.0);
        assert!(m.poll().is_none(), "an answer is returned once");
        // Latency 0: the answer is there at once.
        let mut m = SimulatedLatency::new(Count(ModelSpec::new("c", 1, 4, 3), 0.0), 0.0, 25.0).unwrap();
        m.submit(&req).unwrap();
        assert!(m.poll().is_some());
        assert!(SimulatedLatency::new(Count(ModelSpec::new("c", 1, 4, 3), 0.0), -1.0, 25.0).is_err());
        assert!(SimulatedLatency::new(Count(ModelSpec::new("c", 1, 4, 3), 0.0), 1.0, 0.0).is_err());
    }
}
