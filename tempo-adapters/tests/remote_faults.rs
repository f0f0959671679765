//! Every fault of a remote model against a server that misbehaves on purpose: each is a typed
//! `Error::Remote` naming the server and saying what to do, and nothing hangs past its timeout.

use std::net::{TcpListener, TcpStream};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use tempo_adapters::remote::codec::{f32_array, str_map, to_bytes};
use tempo_adapters::remote::{ReconnectConfig, RemoteConfig, RemoteWam};
use tempo_core::testing::{ToyEnv, ToyTask};
use tempo_core::{
    Error, Executor, FixedScheme, InferRequest, Observation, StopReason, TaskInfo, WorldActionModel,
};
use tokio_tungstenite::tungstenite::protocol::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::{Message, WebSocket, accept};

type Ws = WebSocket<TcpStream>;

/// A one-connection server on 127.0.0.1 that runs `script` after the upgrade.
fn misbehaving(script: impl FnOnce(&mut Ws) + Send + 'static) -> (String, JoinHandle<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind loopback");
    let url = format!("ws://{}", listener.local_addr().expect("local addr"));
    let handle = thread::spawn(move || {
        let (stream, _) = listener.accept().expect("accept");
        let mut ws = accept(stream).expect("websocket upgrade");
        script(&mut ws);
    });
    (url, handle)
}

/// The empty metadata map real openpi servers send.
fn metadata(ws: &mut Ws) {
    ws.send(Message::Binary(vec![0x80].into())).expect("send metadata");
}

/// Reads one request frame; false when the client went away.
fn request(ws: &mut Ws) -> bool {
    loop {
        match ws.read() {
            Ok(Message::Binary(_)) => return true,
            Ok(Message::Close(_)) | Err(_) => return false,
            Ok(_) => {}
        }
    }
}

/// Waits for the client to go away.
fn drain(ws: &mut Ws) {
    while request(ws) {}
}

fn actions(values: &[f32], shape: &[usize]) -> Vec<u8> {
    to_bytes(&str_map(vec![("actions", f32_array(values, shape))]))
}

fn reply(ws: &mut Ws, bytes: Vec<u8>) {
    ws.send(Message::Binary(bytes.into())).expect("send response");
}

/// Horizon 4, action dim 2 (the toy's), 300 ms timeouts, no retry.
fn config(url: &str) -> RemoteConfig {
    RemoteConfig {
        horizon: Some(4),
        action_dim: Some(2),
        connect_timeout_ms: 300,
        call_timeout_ms: 300,
        reconnect: ReconnectConfig { max_attempts: 1, backoff_ms: 0, max_backoff_ms: 0 },
        ..RemoteConfig::new(url)
    }
}

fn call(model: &mut RemoteWam) -> tempo_core::Result<tempo_core::ChunkOutput> {
    let obs = Observation::new(vec![0.1, 0.2], "reach", "reach the cube");
    let task = TaskInfo::new("reach", "reach the cube", "clean", 40.0);
    model.infer(&InferRequest::new(&obs, &task, 1))
}

/// The reason of an `Error::Remote` for `url`; panics on any other error.
fn remote_reason(err: Error, url: &str) -> String {
    match err {
        Error::Remote { server, reason, .. } => {
            assert_eq!(server, url);
            reason
        }
        other => panic!("expected Error::Remote, got {other}"),
    }
}

/// Connects and makes one call against a server that answers it with `response`.
fn one_call(response: Vec<u8>) -> (String, Error) {
    let (url, server) = misbehaving(move |ws| {
        metadata(ws);
        if request(ws) {
            reply(ws, response);
        }
        drain(ws);
    });
    let mut model = RemoteWam::connect(&config(&url)).expect("connects");
    let err = call(&mut model).expect_err("the response is malformed");
    drop(model);
    server.join().expect("server thread");
    (url, err)
}

#[test]
fn a_refused_connection_is_retried_a_bounded_number_of_times() {
    let port = TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port();
    let url = format!("ws://127.0.0.1:{port}");
    let cfg = RemoteConfig {
        reconnect: ReconnectConfig { max_attempts: 3, backoff_ms: 20, max_backoff_ms: 40 },
        ..config(&url)
    };
    let t0 = Instant::now();
    let err = RemoteWam::connect(&cfg).err().expect("nothing listens there");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    let chain = err.chain();
    let reason = remote_reason(err, &url);
    assert!(reason.contains("connection refused") && reason.contains("(3 tries"), "{reason}");
    assert!(reason.contains("start it, or fix `url`"), "{reason}");
    assert!(chain.contains("onnection refused"), "the socket error is the source: {chain}");
}

#[test]
fn a_server_that_dies_mid_episode_fails_the_call() {
    let (url, server) = misbehaving(|ws| {
        metadata(ws);
        request(ws);
        reply(ws, actions(&[0.5; 8], &[4, 2]));
        request(ws);
        // Dies: the socket goes without a close frame.
    });
    let mut model = RemoteWam::connect(&config(&url)).expect("connects");
    assert_eq!(call(&mut model).expect("the first call is served").actions.as_slice(), &[0.5; 8]);
    let reason = remote_reason(call(&mut model).expect_err("the server died"), &url);
    assert!(reason.contains("mid-call") && reason.contains("restart it"), "{reason}");
    server.join().expect("server thread");
    // The next call reconnects, finds nobody, and says so.
    let reason = remote_reason(call(&mut model).expect_err("still dead"), &url);
    assert!(reason.contains("connection refused"), "{reason}");
}

#[test]
fn an_error_frame_and_close_1011_carry_the_servers_traceback() {
    let (url, server) = misbehaving(|ws| {
        metadata(ws);
        request(ws);
        let tb = "Traceback (most recent call last):\n  File \"policy.py\", line 3, in infer\nKeyError: 'observation/state'\n";
        ws.send(Message::Text(tb.into())).expect("send traceback");
        let reason = "Internal server error. Traceback included in previous frame.";
        ws.close(Some(CloseFrame { code: CloseCode::Error, reason: reason.into() })).expect("close");
        drain(ws);
    });
    let mut model = RemoteWam::connect(&config(&url)).expect("connects");
    let reason = remote_reason(call(&mut model).expect_err("the policy raised"), &url);
    assert!(reason.contains("KeyError: 'observation/state'"), "{reason}");
    assert!(reason.contains("close 1011: Internal server error"), "{reason}");
    assert!(reason.contains("fix the request"), "{reason}");
    drop(model);
    server.join().expect("server thread");
}

#[test]
fn a_response_without_actions_names_the_keys_it_had() {
    let (url, err) = one_call(to_bytes(&str_map(vec![("action", f32_array(&[0.0; 8], &[4, 2]))])));
    let reason = remote_reason(err, &url);
    assert!(
        reason.contains("no `actions` (keys: [\"action\"])") && reason.contains("set `action_key`"),
        "{reason}"
    );
}

#[test]
fn a_response_of_the_wrong_shape_is_refused() {
    let (url, err) = one_call(actions(&[0.0; 6], &[3, 2]));
    let reason = remote_reason(err, &url);
    assert!(reason.contains("shape [3, 2], expected [4, 2]") && reason.contains("set `horizon`"), "{reason}");
}

#[test]
fn nan_actions_are_refused_and_the_executor_stops_before_executing_them() {
    let mut nan = vec![0.01; 8];
    nan[5] = f32::NAN;
    let (url, err) = one_call(actions(&nan, &[4, 2]));
    let chain = err.chain();
    assert!(chain.contains("is not a valid chunk; no action of it is used"), "{chain}");
    assert!(chain.contains("non-finite value (NaN) at index 5"), "{chain}");
    assert!(matches!(err.root(), Error::Remote { .. }));
    let _ = url;

    // Through the executor: the first chunk runs, the NaN chunk ends the episode with nothing of it run.
    let (url, server) = misbehaving(move |ws| {
        metadata(ws);
        request(ws);
        reply(ws, actions(&[0.01; 8], &[4, 2]));
        if request(ws) {
            reply(ws, actions(&nan, &[4, 2]));
        }
        drain(ws);
    });
    let mut env = ToyEnv::new(ToyTask::Traverse, "clean");
    let model = RemoteWam::connect(&config(&url)).expect("connects");
    let mut exec = Executor::builder(model)
        .scheme(FixedScheme::new(4))
        .stop_on_model_error(true)
        .build()
        .expect("fixed-4 fits a horizon of 4");
    let report = exec.run_episode(&mut env, 3).expect("the episode ends, the run does not");
    assert_eq!(report.stop, StopReason::ModelError);
    assert_eq!((report.steps, report.calls, report.chunks.len()), (4, 2, 1));
    let error = report.error.expect("the report says why");
    assert!(error.contains(&url) && error.contains("non-finite"), "{error}");
    drop(exec);
    server.join().expect("server thread");
}

#[test]
fn a_call_past_its_timeout_fails_within_it() {
    let (url, server) = misbehaving(|ws| {
        metadata(ws);
        request(ws);
        // Never answers; waits for the client to give up.
        drain(ws);
    });
    let mut model = RemoteWam::connect(&config(&url)).expect("connects");
    let t0 = Instant::now();
    let reason = remote_reason(call(&mut model).expect_err("no answer"), &url);
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(300) && took < Duration::from_millis(1500), "{took:?}");
    assert!(
        reason.contains("longer than call_timeout_ms = 300") && reason.contains("raise call_timeout_ms"),
        "{reason}"
    );
    drop(model);
    server.join().expect("server thread");
}

#[test]
fn a_server_that_never_sends_metadata_fails_the_connect_within_its_timeout() {
    let (url, server) = misbehaving(drain);
    let t0 = Instant::now();
    let err = RemoteWam::connect(&config(&url)).err().expect("no metadata");
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(300) && took < Duration::from_millis(1500), "{took:?}");
    let reason = remote_reason(err, &url);
    assert!(reason.contains("sent no metadata frame within connect_timeout_ms = 300"), "{reason}");
    server.join().expect("server thread");
}

#[test]
fn metadata_without_sizes_needs_them_in_the_config() {
    let (url, server) = misbehaving(|ws| {
        metadata(ws);
        drain(ws);
    });
    let cfg = RemoteConfig { horizon: None, ..config(&url) };
    let reason = remote_reason(RemoteWam::connect(&cfg).err().expect("no horizon anywhere"), &url);
    assert!(reason.contains("names no `horizon`: set `horizon` in the remote config"), "{reason}");
    server.join().expect("server thread");
}

#[test]
fn an_idle_client_answers_the_servers_pings() {
    let (ponged, got_pong) = std::sync::mpsc::channel();
    let (url, server) = misbehaving(move |ws| {
        metadata(ws);
        ws.send(Message::Ping(b"keepalive".to_vec().into())).expect("ping");
        ws.get_mut().set_read_timeout(Some(Duration::from_secs(2))).expect("read timeout");
        let pong = ws.read().expect("an answer while the client is idle");
        ws.get_mut().set_read_timeout(None).expect("read timeout");
        let _ = ponged.send(pong);
        if request(ws) {
            reply(ws, actions(&[0.25; 8], &[4, 2]));
        }
        drain(ws);
    });
    let mut model = RemoteWam::connect(&config(&url)).expect("connects");
    // No call is out: the worker answers on its own.
    let pong = got_pong.recv_timeout(Duration::from_secs(3)).expect("the server got an answer");
    assert_eq!(pong, Message::Pong(b"keepalive".to_vec().into()));
    assert_eq!(call(&mut model).expect("served after the ping").actions.as_slice(), &[0.25; 8]);
    drop(model);
    server.join().expect("server thread");
}
