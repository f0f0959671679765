//! A pipelined model in real time, for `tempo bench overlap --backbone ws://...`: its
//! [`tick`](PipelinedModel::tick) waits for the end of the control period. The overlapped loops call
//! `tick` once per period, so they run at the robot's pace while a request is out. It also measures
//! each call's latency (from `submit` to the `poll` that returns the answer) and counts the periods
//! whose work ran past their end.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tempo_core::{ChunkOutput, InferRequest, ModelSpec, PipelinedModel, Result};

/// What waits: `std::thread::sleep`, or a recorder in tests.
pub type Sleep = Box<dyn FnMut(Duration) + Send>;

/// What a [`Paced`] model measured, shared with whoever reads it while the model runs inside a
/// loop.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PaceStats {
    /// Latency of every answered call so far (ms).
    pub call_ms: Vec<f64>,
    /// Periods whose work ended after the period did (the loop then starts the next one at once).
    pub overruns: usize,
}

/// `inner` paced to a control period (see the module docs).
pub struct Paced<P> {
    inner: P,
    period: Duration,
    sleep: Sleep,
    /// End of the current control period; set at the first tick after a reset.
    period_end: Option<Instant>,
    sent: Option<Instant>,
    stats: Arc<Mutex<PaceStats>>,
}

impl<P: PipelinedModel> Paced<P> {
    /// `inner` at a control period of `period_ms` (> 0), waiting with `std::thread::sleep`.
    pub fn new(inner: P, period_ms: f64) -> Self {
        Self::with_sleep(inner, period_ms, Box::new(std::thread::sleep))
    }

    /// The same, waiting with `sleep`.
    pub fn with_sleep(inner: P, period_ms: f64, sleep: Sleep) -> Self {
        Paced {
            inner,
            period: Duration::from_secs_f64(period_ms.max(0.0) / 1e3),
            sleep,
            period_end: None,
            sent: None,
            stats: Arc::default(),
        }
    }

    /// Its measurements, readable while the model runs inside a loop.
    pub fn stats(&self) -> Arc<Mutex<PaceStats>> {
        self.stats.clone()
    }

    fn record(&self, f: impl FnOnce(&mut PaceStats)) {
        f(&mut self.stats.lock().unwrap_or_else(|e| e.into_inner()));
    }
}

impl<P: PipelinedModel> PipelinedModel for Paced<P> {
    fn spec(&self) -> &ModelSpec {
        self.inner.spec()
    }

    fn submit(&mut self, req: &InferRequest<'_>) -> Result<()> {
        // Timed from before the request leaves: a thread descheduled after handing it over must
        // not shorten the latency it measures.
        let start = Instant::now();
        self.inner.submit(req)?;
        self.sent = Some(start);
        Ok(())
    }

    fn poll(&mut self) -> Option<Result<ChunkOutput>> {
        let answer = self.inner.poll();
        if answer.is_some()
            && let Some(sent) = self.sent.take()
        {
            let ms = sent.elapsed().as_secs_f64() * 1e3;
            self.record(|s| s.call_ms.push(ms));
        }
        answer
    }

    fn tick(&mut self) {
        self.inner.tick();
        let now = Instant::now();
        let end = *self.period_end.get_or_insert(now + self.period);
        if now < end {
            (self.sleep)(end - now);
            self.period_end = Some(end + self.period);
        } else {
            // Ran over: the next period starts now rather than catching up in a burst.
            self.record(|s| s.overruns += 1);
            self.period_end = Some(now + self.period);
        }
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.period_end = None;
        self.sent = None;
    }
}

#[cfg(test)]
mod tests {
    use tempo_core::{ActionChunk, Observation, TaskInfo};

    use super::*;

    /// Answers a request on the first poll after a tick.
    struct NextTick {
        spec: ModelSpec,
        state: Option<bool>,
    }

    impl PipelinedModel for NextTick {
        fn spec(&self) -> &ModelSpec {
            &self.spec
        }
        fn submit(&mut self, _req: &InferRequest<'_>) -> Result<()> {
            self.state = Some(false);
            Ok(())
        }
        fn poll(&mut self) -> Option<Result<ChunkOutput>> {
            match self.state {
                Some(true) => {
                    self.state = None;
                    Some(ActionChunk::new(vec![0.0; 8 * 6], 8, 6).map(ChunkOutput::new))
                }
                _ => None,
            }
        }
        fn tick(&mut self) {
            if let Some(ticked) = &mut self.state {
                *ticked = true;
            }
        }
    }

    #[test]
    fn every_tick_waits_out_its_period_and_answered_calls_are_timed() {
        let waits = Arc::new(Mutex::new(Vec::new()));
        let record = waits.clone();
        let inner = NextTick { spec: ModelSpec::new("next-tick", 2, 8, 6), state: None };
        let mut m = Paced::with_sleep(inner, 1000.0, Box::new(move |d| record.lock().unwrap().push(d)));
        let obs = Observation::new(vec![0.0; 2], "t", "hold");
        let task = TaskInfo::new("t", "hold", "clean", 10.0);
        m.submit(&InferRequest::new(&obs, &task, 0)).unwrap();
        assert!(m.poll().is_none());
        for _ in 0..3 {
            m.tick();
        }
        assert!(m.poll().unwrap().is_ok());
        assert!(m.poll().is_none(), "one answer per call");
        // The recorder does not sleep, so the clock barely moves: the k-th tick waits for the end
        // of the k-th 1 s period, and none ran over.
        let waits = waits.lock().unwrap().clone();
        assert_eq!(waits.len(), 3);
        for (k, d) in waits.iter().enumerate() {
            let end = Duration::from_secs(k as u64 + 1);
            assert!(*d > end - Duration::from_millis(100) && *d <= end, "{waits:?}");
        }
        let stats = m.stats().lock().unwrap().clone();
        assert_eq!((stats.call_ms.len(), stats.overruns), (1, 0));
        assert!(stats.call_ms[0] < 900.0, "the answer came without real waiting: {stats:?}");
    }

    #[test]
    fn a_period_that_ran_over_counts_and_restarts_the_pace() {
        let inner = NextTick { spec: ModelSpec::new("next-tick", 2, 8, 6), state: None };
        // A zero period: every tick has run over before it waits.
        let mut m = Paced::with_sleep(inner, 0.0, Box::new(|_| panic!("nothing to wait for")));
        m.tick();
        m.tick();
        assert_eq!(m.stats().lock().unwrap().overruns, 2);
    }
}
