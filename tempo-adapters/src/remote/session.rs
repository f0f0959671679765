//! One client connection of the policy server: its HTTP request, then the websocket session that
//! serves its model call by call.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tempo_core::{BoxModel, InferRequest, Result, TaskInfo, call_seed};
use tokio::net::TcpStream;
use tokio::sync::watch;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::protocol::{CloseFrame, Role, WebSocketConfig};

use super::http::{self, Route};
use super::request::{DecodedRequest, decode_request};
use super::response::{ServerMetadata, ServerTiming, encode_response};
use super::server::{ConnectionLog, Shared};

/// openpi's close reason after an error frame.
const ERROR_REASON: &str = "Internal server error. Traceback included in previous frame.";

/// One client, from its request head to its close; the calls answered when it was a websocket.
pub(crate) async fn connection(
    mut stream: TcpStream,
    peer: SocketAddr,
    shared: Arc<Shared>,
) -> Option<usize> {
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

/// One model call for a decoded request (resetting the model first when it asks).
fn infer(
    model: &mut BoxModel,
    req: &DecodedRequest,
    task: &TaskInfo,
    seed: u64,
) -> Result<tempo_core::ChunkOutput> {
    if req.reset {
        model.reset();
    }
    let obs = req.observation(&task.task, &task.instruction);
    let spec = model.spec();
    if !req.prefix.is_empty() && (!spec.inpainting || req.prefix_action_dim != spec.action_dim) {
        return Err(tempo_core::Error::refused(format!(
            "`tempo/prefix` of {} values per action sent, but model `{}` {}",
            req.prefix_action_dim,
            spec.name,
            if spec.inpainting {
                format!("takes {} per action", spec.action_dim)
            } else {
                "does not honour committed actions (its metadata says no `inpainting`)".into()
            }
        )));
    }
    let call = InferRequest::new(&obs, task, seed)
        .with_samples(req.num_samples)
        .with_attention(req.attention)
        .with_prefix(&req.prefix);
    model.infer(&call)
}
