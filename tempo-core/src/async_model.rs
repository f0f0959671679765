//! The async twin of [`WorldActionModel`] and the adapters between the two.
//!
//! - [`ThreadedModel`] turns a blocking model into an async one: the model lives on its own worker
//!   thread and `infer` awaits its answer, so an async caller never blocks its runtime.
//! - [`BlockingModel`] turns an async model (a remote server client, say) into a blocking one by
//!   driving its futures with [`block_on`]. Futures that need a specific runtime's reactor (tokio
//!   sockets) must be driven by that runtime instead: wrap them in a model that owns it.

use std::future::Future;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Wake, Waker};
use std::thread::{self, JoinHandle};

use async_trait::async_trait;

use crate::chunk::ChunkOutput;
use crate::error::{Error, Result};
use crate::model::{InferRequest, WorldActionModel};
use crate::observation::Observation;
use crate::spec::{ModelSpec, TaskInfo};

/// A WAM whose calls are asynchronous (remote servers, GPU queues).
#[async_trait]
pub trait AsyncWorldActionModel: Send {
    /// What the model produces.
    fn spec(&self) -> &ModelSpec;
    /// One call: a chunk for `req.obs`.
    async fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput>;
    /// Called at the start of every episode.
    async fn reset(&mut self) -> Result<()> {
        Ok(())
    }
}

#[async_trait]
impl<M: AsyncWorldActionModel + ?Sized> AsyncWorldActionModel for Box<M> {
    fn spec(&self) -> &ModelSpec {
        (**self).spec()
    }
    async fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        (**self).infer(req).await
    }
    async fn reset(&mut self) -> Result<()> {
        (**self).reset().await
    }
}

/// Runs a future to completion on the current thread, parking it while the future waits.
pub fn block_on<F: Future>(fut: F) -> F::Output {
    struct Unpark(thread::Thread);
    impl Wake for Unpark {
        fn wake(self: Arc<Self>) {
            self.0.unpark();
        }
    }
    let mut fut = std::pin::pin!(fut);
    let waker = Waker::from(Arc::new(Unpark(thread::current())));
    let mut cx = Context::from_waker(&waker);
    loop {
        if let Poll::Ready(out) = fut.as_mut().poll(&mut cx) {
            return out;
        }
        thread::park();
    }
}

/// An async model used through the blocking [`WorldActionModel`] trait.
pub struct BlockingModel<A> {
    inner: A,
}

impl<A: AsyncWorldActionModel> BlockingModel<A> {
    /// Wraps an async model.
    pub fn new(inner: A) -> Self {
        BlockingModel { inner }
    }

    /// The wrapped model.
    pub fn into_inner(self) -> A {
        self.inner
    }
}

impl<A: AsyncWorldActionModel> WorldActionModel for BlockingModel<A> {
    fn spec(&self) -> &ModelSpec {
        self.inner.spec()
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        block_on(self.inner.infer(req))
    }
    fn reset(&mut self) {
        // The blocking trait's reset cannot fail; a failing async reset shows up on the next call.
        let _ = block_on(self.inner.reset());
    }
}

/// One-shot slot shared by the worker (writer) and the awaiting future (reader).
#[derive(Default)]
struct Slot {
    value: Option<Result<ChunkOutput>>,
    waker: Option<Waker>,
    closed: bool,
}

struct Reply(Arc<Mutex<Slot>>);

impl Reply {
    fn send(self, value: Result<ChunkOutput>) {
        if let Ok(mut slot) = self.0.lock() {
            slot.value = Some(value);
            if let Some(w) = slot.waker.take() {
                w.wake();
            }
        }
    }
}

impl Drop for Reply {
    fn drop(&mut self) {
        if let Ok(mut slot) = self.0.lock() {
            slot.closed = true;
            if let Some(w) = slot.waker.take() {
                w.wake();
            }
        }
    }
}

struct Pending {
    slot: Arc<Mutex<Slot>>,
    what: String,
}

impl Future for Pending {
    type Output = Result<ChunkOutput>;
    fn poll(self: std::pin::Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let disconnected = || Error::Disconnected { what: self.what.clone() };
        let Ok(mut slot) = self.slot.lock() else { return Poll::Ready(Err(disconnected())) };
        if let Some(v) = slot.value.take() {
            return Poll::Ready(v);
        }
        if slot.closed {
            return Poll::Ready(Err(disconnected()));
        }
        slot.waker = Some(cx.waker().clone());
        Poll::Pending
    }
}

enum Job {
    Infer(Box<InferJob>),
    Reset,
}

struct InferJob {
    obs: Observation,
    task: TaskInfo,
    num_samples: usize,
    attention: bool,
    seed: u64,
    prefix: Vec<f32>,
    reply: Reply,
}

/// A blocking model moved onto a worker thread and used through [`AsyncWorldActionModel`].
///
/// Dropping it stops the worker after the call in flight.
pub struct ThreadedModel {
    spec: ModelSpec,
    jobs: Option<mpsc::Sender<Job>>,
    worker: Option<JoinHandle<()>>,
}

impl ThreadedModel {
    /// Moves `model` onto a new worker thread.
    pub fn spawn<M: WorldActionModel + 'static>(mut model: M) -> Result<Self> {
        let spec = model.spec().clone();
        let (tx, rx) = mpsc::channel::<Job>();
        let worker = thread::Builder::new()
            .name(format!("wam-{}", spec.name))
            .spawn(move || {
                for job in rx {
                    match job {
                        Job::Reset => model.reset(),
                        Job::Infer(job) => {
                            let InferJob { obs, task, num_samples, attention, seed, prefix, reply } = *job;
                            let req = InferRequest {
                                obs: &obs,
                                task: &task,
                                num_samples,
                                attention,
                                seed,
                                prefix: &prefix,
                            };
                            reply.send(model.infer(&req));
                        }
                    }
                }
            })
            .map_err(|e| Error::io("cannot spawn the model worker thread for", spec.name.clone(), e))?;
        Ok(ThreadedModel { spec, jobs: Some(tx), worker: Some(worker) })
    }

    fn what(&self) -> String {
        format!("model worker thread `{}`", self.spec.name)
    }

    fn send(&self, job: Job) -> Result<()> {
        let jobs = self.jobs.as_ref().ok_or_else(|| Error::Disconnected { what: self.what() })?;
        jobs.send(job).map_err(|_| Error::Disconnected { what: self.what() })
    }
}

#[async_trait]
impl AsyncWorldActionModel for ThreadedModel {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    async fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let slot = Arc::new(Mutex::new(Slot::default()));
        self.send(Job::Infer(Box::new(InferJob {
            obs: req.obs.clone(),
            task: req.task.clone(),
            num_samples: req.num_samples,
            attention: req.attention,
            seed: req.seed,
            prefix: req.prefix.to_vec(),
            reply: Reply(slot.clone()),
        })))?;
        Pending { slot, what: self.what() }.await
    }

    async fn reset(&mut self) -> Result<()> {
        self.send(Job::Reset)
    }
}

impl Drop for ThreadedModel {
    fn drop(&mut self) {
        self.jobs.take();
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::ActionChunk;

    struct Counter {
        spec: ModelSpec,
        calls: usize,
        panic_on: Option<usize>,
    }

    impl WorldActionModel for Counter {
        fn spec(&self) -> &ModelSpec {
            &self.spec
        }
        fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
            self.calls += 1;
            if Some(self.calls) == self.panic_on {
                panic!("worker died");
            }
            let v = self.calls as f32 + req.seed as f32;
            Ok(ChunkOutput::new(ActionChunk::new(vec![v; 4], 2, 2)?))
        }
        fn reset(&mut self) {
            self.calls = 0;
        }
    }

    fn counter(panic_on: Option<usize>) -> Counter {
        Counter { spec: ModelSpec::new("counter", 2, 2, 2), calls: 0, panic_on }
    }

    #[test]
    fn blocking_model_round_trips_through_a_worker_thread() {
        let obs = Observation::new(vec![0.0], "t", "i");
        let task = TaskInfo::new("t", "i", "clean", 10.0);
        let mut m = BlockingModel::new(ThreadedModel::spawn(counter(None)).unwrap());
        assert_eq!(m.spec().name, "counter");
        let req = InferRequest::new(&obs, &task, 10);
        assert_eq!(m.infer(&req).unwrap().actions.as_slice()[0], 11.0);
        assert_eq!(m.infer(&req).unwrap().actions.as_slice()[0], 12.0);
        m.reset();
        assert_eq!(m.infer(&req).unwrap().actions.as_slice()[0], 11.0);
    }

    #[test]
    fn a_dead_worker_gives_disconnected_not_a_hang() {
        let obs = Observation::new(vec![0.0], "t", "i");
        let task = TaskInfo::new("t", "i", "clean", 10.0);
        let mut m = BlockingModel::new(ThreadedModel::spawn(counter(Some(1))).unwrap());
        let req = InferRequest::new(&obs, &task, 0);
        let err = m.infer(&req).unwrap_err();
        assert!(matches!(err, Error::Disconnected { .. }), "{err}");
        assert!(matches!(m.infer(&req), Err(Error::Disconnected { .. })));
    }
}
