//! A policy server any binary can run: our models over the openpi websocket protocol, so an
//! unmodified openpi client (or our [`RemoteWam`](super::RemoteWam)) calls them.

use std::fmt;
use std::future::Future;
use std::net::{SocketAddr, TcpListener as StdListener};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use tempo_core::{BoxModel, Error, Result};
use tokio::net::TcpListener;
use tokio::sync::{Semaphore, oneshot, watch};
use tokio::task::JoinSet;

use super::config::ServerConfig;
use super::session::connection;

/// Makes one model per connection (called off the event loop; loading may take a while).
pub type ModelFactory = Arc<dyn Fn() -> Result<BoxModel> + Send + Sync>;

/// Resolves on the first SIGINT or SIGTERM (Ctrl-C where there are no Unix signals): the shutdown
/// of a server run from a command line, `PolicyServer::run(shutdown_signal())`. It must be polled
/// on a tokio runtime with signals enabled, which [`PolicyServer::run`] is.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let (Ok(mut int), Ok(mut term)) =
            (signal(SignalKind::interrupt()), signal(SignalKind::terminate()))
        {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
            return;
        }
    }
    // Without Unix signals (or when they cannot be registered), Ctrl-C alone; should even that
    // fail, the server runs until it is killed.
    if tokio::signal::ctrl_c().await.is_err() {
        std::future::pending::<()>().await;
    }
}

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
pub(crate) struct Shared {
    pub(crate) factory: ModelFactory,
    pub(crate) cfg: ServerConfig,
    pub(crate) api_key: Option<String>,
    pub(crate) log: Log,
    pub(crate) slots: Arc<Semaphore>,
    pub(crate) shutdown: watch::Receiver<bool>,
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
