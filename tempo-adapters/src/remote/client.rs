//! [`RemoteWam`]: a WAM served over the openpi websocket protocol, usable from sync and async code.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll, Wake, Waker};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use async_trait::async_trait;
use rmpv::Value;
use tempo_core::{
    AsyncWorldActionModel, ChunkOutput, Error, InferRequest, ModelSpec, Result, WorldActionModel,
};
use tokio::sync::{mpsc, oneshot};

use super::config::RemoteConfig;
use super::connection::Settings;
use super::request::RequestEncoder;
use super::response::{ResponseError, ServerMetadata, decode_response};
use super::worker::{Exchanged, Job, run_worker};

/// A model on an openpi policy server.
///
/// The socket lives on a worker thread that owns a current-thread tokio runtime, so the model works
/// from any caller: the blocking [`WorldActionModel`], the [`AsyncWorldActionModel`] on any executor,
/// or [`submit`](Self::submit) + [`poll`](Self::poll) / [`wait`](Self::wait) to keep one call in
/// flight while the robot moves. Calls are lock-step (one in flight at most). A call that fails
/// drops the connection; the next call reconnects (bounded by `reconnect`). Every fault is an
/// [`Error::Remote`] naming the server; no action of a malformed response is ever returned.
///
/// ```no_run
/// use tempo_adapters::remote::{RemoteConfig, RemoteWam};
/// let cfg = RemoteConfig { horizon: Some(50), action_dim: Some(7), ..RemoteConfig::new("ws://gpu-box:8000") };
/// let model = RemoteWam::connect(&cfg)?; // reads the metadata frame; a WorldActionModel from here on
/// # Ok::<(), tempo_core::Error>(())
/// ```
pub struct RemoteWam {
    spec: ModelSpec,
    url: String,
    action_key: String,
    encoder: RequestEncoder,
    metadata: Value,
    pending: Option<oneshot::Receiver<Exchanged>>,
    /// An answer a control tick waited for, not taken yet.
    arrived: Option<Result<ChunkOutput>>,
    /// The control period an overlapped loop runs at ([`with_control_period`](Self::with_control_period)).
    period: Option<Duration>,
    /// The next request starts an episode (`tempo/reset`).
    reset: bool,
    jobs: Option<mpsc::UnboundedSender<Job>>,
    worker: Option<JoinHandle<()>>,
}

impl RemoteWam {
    /// Connects as `cfg` says, reading the API key from the variable `cfg.api_key_env` names, and
    /// reads the server's metadata frame (blocking, bounded by the connect timeout and `reconnect`).
    pub fn connect(cfg: &RemoteConfig) -> Result<Self> {
        cfg.validate()?;
        let key = match &cfg.api_key_env {
            None => None,
            Some(var) => Some(std::env::var(var).map_err(|_| {
                Error::config(
                    "remote.api_key_env",
                    format!(
                        "names `{var}`, which is not set (or not UTF-8): export {var}=<key> before running"
                    ),
                )
            })?),
        };
        Self::connect_with_api_key(cfg, key)
    }

    /// [`connect`](Self::connect) with the API key given (from a secrets store, say) instead of read
    /// from the environment; `None` sends none.
    pub fn connect_with_api_key(cfg: &RemoteConfig, api_key: Option<String>) -> Result<Self> {
        cfg.validate()?;
        let settings = Settings::new(cfg, api_key)?;
        let (jobs, rx) = mpsc::unbounded_channel();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let url = cfg.url.clone();
        let worker = thread::Builder::new()
            .name("remote-wam".into())
            .spawn(move || run_worker(settings, rx, ready_tx))
            .map_err(|e| Error::io("cannot spawn the worker thread of remote model", &url, e))?;
        let gone = || Error::Disconnected { what: format!("the worker thread of remote model {url}") };
        let (meta, raw) = match ready_rx.recv() {
            Ok(Ok(m)) => m,
            Ok(Err(e)) => {
                let _ = worker.join();
                return Err(e);
            }
            Err(_) => return Err(gone()),
        };
        let spec = resolve_spec(cfg, &meta)?;
        let (prefix, action_dim) = (spec.inpainting, spec.action_dim);
        Ok(RemoteWam {
            spec,
            url,
            action_key: cfg.action_key.clone(),
            encoder: RequestEncoder {
                keys: cfg.keys.clone(),
                layout: cfg.image_layout,
                dtype: cfg.image_dtype,
                features: cfg.features,
                prefix,
                action_dim,
            },
            metadata: raw,
            pending: None,
            arrived: None,
            period: None,
            reset: false,
            jobs: Some(jobs),
            worker: Some(worker),
        })
    }

    /// The metadata frame the server sent, as sent (openpi servers often send `{}`).
    pub fn metadata(&self) -> &Value {
        &self.metadata
    }

    /// The server's URL.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Whether a submitted call has not been taken yet.
    pub fn in_flight(&self) -> bool {
        self.pending.is_some() || self.arrived.is_some()
    }

    /// Paces an overlapped loop ([`tempo_core::OverlapExecutor`]) on the wall clock: each control
    /// tick with a call out waits for its answer up to `period` (the robot moved for one period),
    /// so a call of latency L takes about L / period ticks, as on the robot.
    pub fn with_control_period(mut self, period: Duration) -> Self {
        self.period = Some(period);
        self
    }

    /// Sends `req` without waiting for the answer; take it with [`poll`](Self::poll) or
    /// [`wait`](Self::wait). Fails when a call is already in flight.
    pub fn submit(&mut self, req: &InferRequest<'_>) -> Result<()> {
        if self.in_flight() {
            return Err(Error::refused(format!(
                "a call to {} is already in flight: take its result with poll or wait first (the openpi protocol is lock-step)",
                self.url
            )));
        }
        if self.spec.inpainting {
            req.check_prefix(&self.spec)?;
        }
        let request = self.encoder.encode(req, self.reset);
        let (reply, rx) = oneshot::channel();
        let jobs = self.jobs.as_ref().ok_or_else(|| self.gone())?;
        jobs.send(Job { request, reply }).map_err(|_| self.gone())?;
        self.pending = Some(rx);
        self.reset = false;
        Ok(())
    }

    /// The submitted call's result, if it has come; `None` while it is out (or when none was submitted).
    pub fn poll(&mut self) -> Option<Result<ChunkOutput>> {
        self.arrived.take().or_else(|| self.wait_until(Some(Instant::now())))
    }

    /// Waits up to `timeout` for the submitted call's result; `None` if it has not come by then (it
    /// stays in flight) or none was submitted.
    pub fn wait(&mut self, timeout: Duration) -> Option<Result<ChunkOutput>> {
        self.arrived.take().or_else(|| self.wait_until(Some(Instant::now() + timeout)))
    }

    /// Waits for the call in flight until `deadline` (`None`: until it ends, which the worker bounds
    /// by the call timeout and the reconnect policy).
    fn wait_until(&mut self, deadline: Option<Instant>) -> Option<Result<ChunkOutput>> {
        struct Unpark(thread::Thread);
        impl Wake for Unpark {
            fn wake(self: Arc<Self>) {
                self.0.unpark();
            }
        }
        let waker = Waker::from(Arc::new(Unpark(thread::current())));
        let mut cx = Context::from_waker(&waker);
        loop {
            let rx = self.pending.as_mut()?;
            if let Poll::Ready(r) = Pin::new(rx).poll(&mut cx) {
                self.pending = None;
                return Some(self.finish(r.unwrap_or_else(|_| Err(self.gone()))));
            }
            match deadline {
                None => thread::park(),
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        return None;
                    }
                    thread::park_timeout(d - now);
                }
            }
        }
    }

    fn gone(&self) -> Error {
        Error::Disconnected { what: format!("the worker thread of remote model {}", self.url) }
    }

    /// Decodes a response, checked against the spec, and stamps its round trip.
    fn finish(&self, exchanged: Exchanged) -> Result<ChunkOutput> {
        let (bytes, took) = exchanged?;
        let mut out = decode_response(&bytes, &self.action_key, &self.spec).map_err(
            |ResponseError { reason, source }| Error::Remote {
                server: self.url.clone(),
                reason,
                source: source.map(|e| e as tempo_core::BoxError),
            },
        )?;
        let mut timing = out.timing.unwrap_or_default();
        timing.round_trip_ms = took.as_secs_f64() * 1e3;
        out.timing = Some(timing);
        Ok(out)
    }
}

impl WorldActionModel for RemoteWam {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        self.submit(req)?;
        self.wait_until(None).unwrap_or_else(|| Err(self.gone()))
    }

    /// Nothing goes on the wire (as openpi); the next request carries `tempo/reset`, so a server of
    /// ours resets its model before it.
    fn reset(&mut self) {
        self.reset = true;
    }
}

/// Overlapped inference ([`tempo_core::OverlapExecutor`]): the one call the protocol allows kept in
/// flight while the robot moves.
impl tempo_core::PipelinedModel for RemoteWam {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    fn submit(&mut self, req: &InferRequest<'_>) -> Result<()> {
        RemoteWam::submit(self, req)
    }

    fn poll(&mut self) -> Option<Result<ChunkOutput>> {
        RemoteWam::poll(self)
    }

    /// With a control period set, waits up to one period for the call out (none: returns at once).
    fn tick(&mut self) {
        if let Some(period) = self.period
            && self.arrived.is_none()
            && self.pending.is_some()
        {
            self.arrived = self.wait_until(Some(Instant::now() + period));
        }
    }

    /// Drops a call still in flight (the worker then drops the connection, which is out of step, and
    /// the next call reconnects); the next request carries `tempo/reset`.
    fn reset(&mut self) {
        self.pending = None;
        self.arrived = None;
        self.reset = true;
    }
}

#[async_trait]
impl AsyncWorldActionModel for RemoteWam {
    fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    async fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        self.submit(req)?;
        let rx = self.pending.take().ok_or_else(|| self.gone())?;
        let exchanged = rx.await.unwrap_or_else(|_| Err(self.gone()));
        self.finish(exchanged)
    }

    async fn reset(&mut self) -> Result<()> {
        WorldActionModel::reset(self);
        Ok(())
    }
}

impl Drop for RemoteWam {
    fn drop(&mut self) {
        // Abandoning the call in flight makes the worker drop it; closing the queue ends the worker,
        // which closes the connection with 1000 (waiting a second at most).
        self.pending.take();
        self.jobs.take();
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// The spec from the metadata, falling back to the config; the two must agree where both say.
fn resolve_spec(cfg: &RemoteConfig, meta: &ServerMetadata) -> Result<ModelSpec> {
    let pick = |field: &str, from_server: Option<usize>, from_config: Option<usize>| match (
        from_server,
        from_config,
    ) {
        (Some(s), Some(c)) if s != c => Err(Error::config(
            format!("remote.{field}"),
            format!(
                "= {c}, but the server at {} says {s}: leave it out, or point `url` at the right server",
                cfg.url
            ),
        )),
        (s, c) => Ok(s.or(c)),
    };
    let missing = |field: &str| {
        Error::remote(
            &cfg.url,
            format!(
                "the server's metadata names no `{field}`: set `{field}` in the remote config to what its policy returns"
            ),
        )
    };
    let horizon = pick("horizon", meta.horizon, cfg.horizon)?.ok_or_else(|| missing("horizon"))?;
    let action_dim =
        pick("action_dim", meta.action_dim, cfg.action_dim)?.ok_or_else(|| missing("action_dim"))?;
    let execution =
        pick("execution_horizon", meta.execution_horizon, cfg.execution_horizon)?.unwrap_or(horizon);
    let name = meta.name.clone().unwrap_or_else(|| format!("remote {}", cfg.url));
    let mut spec =
        ModelSpec::new(name, action_dim, horizon, execution).with_max_samples(meta.max_samples.unwrap_or(1));
    if meta.attention == Some(true) {
        spec = spec.with_attention();
    }
    if let Some(f) = meta.feature_dim {
        spec = spec.with_feature_dim(f);
    }
    if meta.inpainting == Some(true) {
        spec = spec.with_inpainting();
    }
    spec.validate()?;
    Ok(spec)
}
