//! A policy server any binary can run: our models over the openpi websocket protocol, so an
//! unmodified openpi client (or our [`RemoteWam`](super::RemoteWam)) calls them.

use std::fmt;
use std::future::Future;
use std::net::{SocketAddr, TcpListener as StdListener};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tempo_core::{BoxModel, Error, InferRequest, Result, TaskInfo, call_seed};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Semaphore, oneshot, watch};
use tokio::task::JoinSet;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::protocol::{CloseFrame, Role, WebSocketConfig};

use super::config::ServerConfig;
use super::http::{self, Route};
use super::request::{DecodedRequest, decode_request};
use super::response::{ServerMetadata, ServerTiming, encode_response};

/// Makes one model per connection (called off the event loop; loading may take a while).
pub type ModelFactory = Arc<dyn Fn() -> Result<BoxModel> + Send + Sync>;

/// openpi's close reason after an error frame.
const ERROR_REASON: &str = "Internal server error. Traceback included in previous frame.";

/// One finished connection, for the log.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct ConnectionLog {
    /// The client's address.
    pub peer: SocketAddr,
    /// Calls answered.
    pub calls: usize,
    /// From accept to close.
    pub duration: Duration,
    /// How it ended (`client closed (1000)`, `error: ...`, `server shutdown (1001)`, ...).
    pub end: String,
}

impl fmt::Display for ConnectionLog {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "connection {}: {} calls in {:.3} s, {}",
            self.peer,
            self.calls,
            self.duration.as_secs_f64(),
            self.end
        )
    }
}

/// What a server did between start and shutdown.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct ServeSummary {
    /// Websocket connections served.
    pub connections: usize,
    /// Calls answered, over every connection.
    pub calls: usize,
}

type Log = Arc<dyn Fn(&ConnectionLog) + Send + Sync>;

/// Everything a connection needs, shared.
struct Shared {
    factory: ModelFactory,
    cfg: ServerConfig,
    api_key: Option<String>,
    log: Log,
    slots: Arc<Semaphore>,
    shutdown: watch::Receiver<bool>,
}

/// A bound policy server; [`run`](Self::run) or [`spawn`](Self::spawn) it.
pub struct PolicyServer {
    listener: StdListener,
    factory: ModelFactory,
    cfg: ServerConfig,
    api_key: Option<String>,
    log: Log,
}

impl PolicyServer {
    /// Binds `addr` (`host:port`; port 0 picks a free one) to serve models from `factory` as `cfg` says; the API
    /// key is read from the variable `cfg.api_key_env` names.
    pub fn bind(addr: &str, factory: ModelFactory, cfg: ServerConfig) -> Result<Self> {
        let listener = StdListener::bind(addr).map_err(|e| {
            Error::refused(format!(
                "cannot listen on {addr}: {e}; pick another address or port, or stop the program that holds it"
            ))
        })?;
        Self::from_listener(listener, factory, cfg)
    }

    /// Serves on a listener the caller bound.
    pub fn from_listener(listener: StdListener, factory: ModelFactory, cfg: ServerConfig) -> Result<Self> {
        cfg.validate()?;
        let api_key = match &cfg.api_key_env {
            None => None,
            Some(var) => Some(std::env::var(var).map_err(|_| {
                Error::config(
                    "server.api_key_env",
                    format!("names `{var}`, which is not set: export {var}=<key> first"),
                )
            })?),
        };
        let log: Log = Arc::new(|l: &ConnectionLog| eprintln!("tempo serve: {l}"));
        Ok(PolicyServer { listener, factory, cfg, api_key, log })
    }

    /// Sets the API key clients must send (instead of reading it from `api_key_env`); `None` admits all.
    pub fn with_api_key(mut self, key: Option<String>) -> Self {
        self.api_key = key;
        self
    }

    /// Sends each connection's log line to `log` instead of standard error.
    pub fn with_log(mut self, log: impl Fn(&ConnectionLog) + Send + Sync + 'static) -> Self {
        self.log = Arc::new(log);
        self
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> Result<SocketAddr> {
        self.listener
            .local_addr()
            .map_err(|e| Error::io("cannot read the address of", "the server socket", e))
    }

    /// Serves until `shutdown` resolves, on a runtime of its own (one event-loop thread; inference on
    /// its blocking pool), then closes every connection with 1001.
    pub fn run(self, shutdown: impl Future<Output = ()>) -> Result<ServeSummary> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| Error::io("cannot start the server's tokio runtime for", "the server", e))?;
        let grace = Duration::from_millis(self.cfg.shutdown_grace_ms);
        let summary = rt.block_on(self.serve(shutdown));
        // A model call still running past the grace is left to finish on its own.
        rt.shutdown_timeout(grace);
        summary
    }

    /// Serves on a thread of its own until the handle stops it.
    pub fn spawn(self) -> Result<ServerHandle> {
        let addr = self.local_addr()?;
        let (stop, stopped) = oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("policy-server".into())
            .spawn(move || {
                self.run(async {
                    let _ = stopped.await;
                })
            })
            .map_err(|e| Error::io("cannot spawn the server thread for", addr.to_string(), e))?;
        Ok(ServerHandle { addr, stop: Some(stop), thread: Some(thread) })
    }

    /// Serves on the caller's tokio runtime until `shutdown` resolves.
    pub async fn serve(self, shutdown: impl Future<Output = ()>) -> Result<ServeSummary> {
        let io = |e| Error::io("cannot serve on", "the server socket", e);
        self.listener.set_nonblocking(true).map_err(io)?;
        let listener = TcpListener::from_std(self.listener).map_err(io)?;
        let (stop_tx, stop_rx) = watch::channel(false);
        let grace = Duration::from_millis(self.cfg.shutdown_grace_ms);
        let shared = Arc::new(Shared {
            slots: Arc::new(Semaphore::new(self.cfg.max_connections)),
            factory: self.factory,
            cfg: self.cfg,
            api_key: self.api_key,
            log: self.log,
            shutdown: stop_rx,
        });
        let mut tasks = JoinSet::new();
        let mut summary = ServeSummary::default();
        let mut shutdown = std::pin::pin!(shutdown);
        loop {
            tokio::select! {
                () = &mut shutdown => break,
                accepted = listener.accept() => match accepted {
                    Ok((stream, peer)) => {
                        let _ = stream.set_nodelay(true);
                        tasks.spawn(connection(stream, peer, shared.clone()));
                    }
                    // A failed accept (out of file descriptors, say) hits one client only.
                    Err(e) => eprintln!("tempo serve: cannot accept a connection: {e}"),
                },
                Some(Ok(calls)) = tasks.join_next(), if !tasks.is_empty() => add(&mut summary, calls),
            }
        }
        drop(listener);
        let _ = stop_tx.send(true);
        let _ = tokio::time::timeout(grace, async {
            while let Some(done) = tasks.join_next().await {
                if let Ok(calls) = done {
                    add(&mut summary, calls);
                }
            }
        })
        .await;
        tasks.abort_all();
        Ok(summary)
    }
}

fn add(summary: &mut ServeSummary, calls: Option<usize>) {
    if let Some(calls) = calls {
        summary.connections += 1;
        summary.calls += calls;
    }
}

/// [`PolicyServer::from_listener`] + [`PolicyServer::serve`]: serves `factory`'s models on `listener`
/// until `shutdown` resolves (on the caller's tokio runtime).
pub async fn serve(
    listener: StdListener,
    factory: ModelFactory,
    cfg: ServerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<ServeSummary> {
    PolicyServer::from_listener(listener, factory, cfg)?.serve(shutdown).await
}

/// A server running on its own thread.
pub struct ServerHandle {
    addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<JoinHandle<Result<ServeSummary>>>,
}

impl ServerHandle {
    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// `ws://addr`.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Shuts it down (close 1001 to every client) and waits for it.
    pub fn stop(mut self) -> Result<ServeSummary> {
        self.stop.take().map(|s| s.send(()));
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(summary)) => summary,
            _ => Err(Error::Disconnected { what: format!("the policy server thread on {}", self.addr) }),
        }
    }
}

impl Drop for ServerHandle {
    fn drop(&mut self) {
        self.stop.take().map(|s| s.send(()));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One client, from its request head to its close; the calls answered when it was a websocket.
async fn connection(mut stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) -> Option<usize> {
    let start = Instant::now();
    let log = |calls: usize, end: String| {
        (shared.log)(&ConnectionLog { peer, calls, duration: start.elapsed(), end })
    };
    let limit = Duration::from_millis(shared.cfg.handshake_timeout_ms);
    let (head, rest) = match tokio::time::timeout(limit, http::read_head(&mut stream)).await {
        Ok(Ok(Some(h))) => h,
        Ok(Ok(None)) | Ok(Err(_)) => return None,
        Err(_) => {
            log(0, format!("no HTTP request within handshake_timeout_ms = {}", limit.as_millis()));
            return None;
        }
    };
    let key = match http::route(&head, shared.api_key.as_deref()) {
        Route::Health => {
            let _ = http::reply(&mut stream, "200 OK", "OK\n").await;
            return None;
        }
        Route::Refuse { status, body, why } => {
            let _ = http::reply(&mut stream, status, &body).await;
            log(0, why);
            return None;
        }
        Route::Upgrade { key } => key,
    };
    if http::accept(&mut stream, &key).await.is_err() {
        return None;
    }
    let config = WebSocketConfig::default().max_message_size(None).max_frame_size(None);
    let mut ws = WebSocketStream::from_partially_read(stream, rest, Role::Server, Some(config)).await;
    let Ok(_slot) = shared.slots.clone().try_acquire_owned() else {
        let n = shared.cfg.max_connections;
        let text = format!(
            "server busy: it serves at most {n} connections at once (max_connections); try again later"
        );
        let _ = ws.send(Message::Text(text.clone().into())).await;
        let _ = ws.close(Some(CloseFrame { code: CloseCode::Again, reason: "server busy".into() })).await;
        log(0, format!("refused: {text}"));
        return None;
    };
    let (calls, end) = Session::new(&shared).run(&mut ws).await;
    log(calls, end);
    Some(calls)
}

/// Sends an error frame and closes with 1011, as openpi.
async fn fail(ws: &mut WebSocketStream<TcpStream>, text: &str) {
    let _ = ws.send(Message::Text(text.to_owned().into())).await;
    let _ = ws.close(Some(CloseFrame { code: CloseCode::Error, reason: ERROR_REASON.into() })).await;
}

/// One websocket connection's model and counters.
struct Session<'a> {
    shared: &'a Shared,
    calls: usize,
}

impl<'a> Session<'a> {
    fn new(shared: &'a Shared) -> Self {
        Session { shared, calls: 0 }
    }

    /// Serves the connection; the calls answered and how it ended.
    async fn run(mut self, ws: &mut WebSocketStream<TcpStream>) -> (usize, String) {
        let factory = self.shared.factory.clone();
        let mut model = match tokio::task::spawn_blocking(move || factory()).await {
            Ok(Ok(m)) => m,
            Ok(Err(e)) => return self.error(ws, format!("cannot load the model: {}", e.chain())).await,
            Err(e) => return self.error(ws, format!("the model factory panicked: {e}")).await,
        };
        let spec = model.spec().clone();
        if ws.send(Message::Binary(ServerMetadata::of(&spec).encode().into())).await.is_err() {
            return (0, "client went away before the metadata".into());
        }
        let mut shutdown = self.shared.shutdown.clone();
        let mut prev_total_ms = None;
        let mut loop_start = Instant::now();
        loop {
            let frame = tokio::select! {
                f = ws.next() => f,
                () = stopped(&mut shutdown) => {
                    let _ = ws.close(Some(CloseFrame { code: CloseCode::Away, reason: "server shutting down".into() })).await;
                    return (self.calls, "server shutdown (1001)".into());
                }
            };
            let bytes = match frame {
                None => return (self.calls, "client went away".into()),
                Some(Err(e)) => return (self.calls, format!("connection broke: {e}")),
                Some(Ok(Message::Binary(b))) => b,
                Some(Ok(Message::Close(f))) => {
                    let code = f.map_or("no code".into(), |f| u16::from(f.code).to_string());
                    return (self.calls, format!("client closed ({code})"));
                }
                Some(Ok(Message::Text(_))) => {
                    return self
                        .error(ws, "got a text frame: send the observation as a binary msgpack frame".into())
                        .await;
                }
                Some(Ok(_)) => continue,
            };
            let req = match decode_request(&bytes, &self.shared.cfg.keys) {
                Ok(r) => r,
                Err(e) => return self.error(ws, e).await,
            };
            let task = match self.task(req.prompt.as_deref()) {
                Ok(t) => t,
                Err(e) => return self.error(ws, e).await,
            };
            if req.num_samples > spec.max_samples {
                let e = format!(
                    "{} samples asked, but model `{}` returns at most {}",
                    req.num_samples, spec.name, spec.max_samples
                );
                return self.error(ws, e).await;
            }
            let seed = req.seed.unwrap_or_else(|| call_seed(0, self.calls));
            let mut job = tokio::task::spawn_blocking(move || {
                let t0 = Instant::now();
                let out = infer(&mut model, &req, &task, seed);
                (model, out, t0.elapsed(), req)
            });
            // Keep reading while the model runs, so pings are answered however long the call takes.
            let joined = loop {
                tokio::select! {
                    done = &mut job => break done,
                    frame = ws.next() => match frame {
                        Some(Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_))) => {}
                        Some(Ok(Message::Close(_)) | Err(_)) | None => {
                            return (self.calls, "client went away during a call".into());
                        }
                        Some(Ok(Message::Binary(_) | Message::Text(_))) => {
                            let e = "got a request while the previous one was running: the protocol is lock-step, wait for each response";
                            return self.error(ws, e.into()).await;
                        }
                    },
                }
            };
            let (back, out, took, req) = match joined {
                Ok(done) => done,
                Err(e) => return self.error(ws, format!("the model panicked: {e}")).await,
            };
            model = back;
            let out = match out.and_then(|o| o.validate(&spec).map(|()| o)) {
                Ok(o) => o,
                Err(e) => return self.error(ws, e.chain()).await,
            };
            let timing = ServerTiming { infer_ms: took.as_secs_f64() * 1e3, prev_total_ms };
            let response = encode_response(&out, req.attention, req.features, timing);
            if let Err(e) = ws.send(Message::Binary(response.into())).await {
                return (self.calls, format!("cannot send a response: {e}"));
            }
            self.calls += 1;
            prev_total_ms = Some(loop_start.elapsed().as_secs_f64() * 1e3);
            loop_start = Instant::now();
        }
    }

    /// The task a prompt selects.
    fn task(&self, prompt: Option<&str>) -> Result<TaskInfo, String> {
        let tasks = &self.shared.cfg.tasks;
        let keys = &self.shared.cfg.keys;
        match (prompt, tasks.as_slice()) {
            (Some(p), []) => Ok(TaskInfo::new(p, p, "remote", 1.0)),
            (None, [only]) => Ok(only.clone()),
            (None, _) => Err(format!("the request has no `{}`: send the task's instruction", keys.prompt)),
            (Some(p), _) => tasks.iter().find(|t| t.instruction == p).cloned().ok_or_else(|| {
                let known: Vec<&str> = tasks.iter().map(|t| t.instruction.as_str()).collect();
                format!("unknown prompt `{p}`: this server knows the instructions {known:?}")
            }),
        }
    }

    async fn error(self, ws: &mut WebSocketStream<TcpStream>, text: String) -> (usize, String) {
        fail(ws, &text).await;
        (self.calls, format!("error: {text}"))
    }
}

/// Resolves once the server shuts down.
async fn stopped(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|&stop| stop).await;
}

fn infer(
    model: &mut BoxModel,
    req: &DecodedRequest,
    task: &TaskInfo,
    seed: u64,
) -> Result<tempo_core::ChunkOutput> {
    let obs = req.observation(&task.task, &task.instruction);
    let call =
        InferRequest::new(&obs, task, seed).with_samples(req.num_samples).with_attention(req.attention);
    model.infer(&call)
}
