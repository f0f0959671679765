//! Our client against our policy server on loopback: outputs equal a local call's (samples,
//! attention, features included), an episode over the wire replays a local one exactly, and the
//! server's HTTP side, API key, prompts, connection limit, concurrency and shutdown behave.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use tempo_adapters::remote::{
    ModelFactory, PolicyServer, ReconnectConfig, RemoteConfig, RemoteWam, ServerConfig, ServerHandle,
};
use tempo_core::testing::{MockWam, ToyEnv, ToyTask};
use tempo_core::{
    AacParams, AacScheme, ActionChunk, AttentionMap, ChunkOutput, Config, Environment, EpisodeReport, Error,
    Executor, InferRequest, KappaTable, ModelSpec, Observation, OverlapExecutor, OverlapParams, Result,
    SharedDeltaBook, TaskInfo, WorldActionModel, block_on,
};

/// actions[i][j] = state[j % S] + 0.001 i + 0.0001 j + seed 1e-7; samples shifted by 0.5 each; a
/// uniform attention map; features = [step, seed mod 1000, samples asked, calls since reset]. A
/// state[0] above 100 makes the call take 800 ms.
struct Scripted(ModelSpec, usize);

impl WorldActionModel for Scripted {
    fn spec(&self) -> &ModelSpec {
        &self.0
    }
    fn reset(&mut self) {
        self.1 = 0;
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        self.1 += 1;
        let (h, d, s) = (self.0.horizon, self.0.action_dim, &req.obs.state);
        if s.first().is_some_and(|&v| v > 100.0) {
            thread::sleep(Duration::from_millis(800));
        }
        let chunk = |shift: f32| {
            let v = (0..h * d)
                .map(|k| s[(k % d) % s.len()] + 0.001 * (k / d) as f32 + 0.0001 * (k % d) as f32 + shift)
                .map(|x| x + (req.seed % 1000) as f32 * 1e-7)
                .collect();
            ActionChunk::new(v, h, d)
        };
        let samples = (1..req.num_samples).map(|n| chunk(0.5 * n as f32)).collect::<Result<Vec<_>>>()?;
        let mut out = ChunkOutput::new(chunk(0.0)?).with_samples(samples).with_features(vec![
            req.obs.step as f32,
            (req.seed % 1000) as f32,
            req.num_samples as f32,
            self.1 as f32,
        ]);
        if req.attention {
            out = out.with_attention(AttentionMap::new(vec![1.0 / h as f32; h * h], h)?);
        }
        Ok(out)
    }
}

fn scripted_spec() -> ModelSpec {
    ModelSpec::new("scripted", 2, 4, 3).with_max_samples(3).with_attention().with_feature_dim(4)
}

fn reach() -> TaskInfo {
    TaskInfo::new("reach", "reach the cube", "clean", 40.0)
}

/// A log line sink.
type Lines = Arc<Mutex<Vec<String>>>;

fn start(factory: ModelFactory, cfg: ServerConfig, key: Option<&str>) -> (ServerHandle, Lines) {
    let lines = Lines::default();
    let sink = lines.clone();
    let server = PolicyServer::bind("127.0.0.1:0", factory, cfg)
        .expect("bind loopback")
        .with_api_key(key.map(Into::into))
        .with_log(move |l| sink.lock().expect("log lock").push(l.to_string()))
        .spawn()
        .expect("spawn the server");
    (server, lines)
}

fn scripted_server(cfg: ServerConfig, key: Option<&str>) -> (ServerHandle, Lines) {
    start(Arc::new(|| Ok(Box::new(Scripted(scripted_spec(), 0)) as tempo_core::BoxModel)), cfg, key)
}

fn client_config(url: &str) -> RemoteConfig {
    RemoteConfig {
        connect_timeout_ms: 2000,
        call_timeout_ms: 3000,
        features: true,
        reconnect: ReconnectConfig { max_attempts: 1, backoff_ms: 0, max_backoff_ms: 0 },
        ..RemoteConfig::new(url)
    }
}

fn connect(url: &str) -> RemoteWam {
    RemoteWam::connect(&client_config(url)).expect("connects to our server")
}

fn observation(state: Vec<f32>, instruction: &str) -> Observation {
    let mut obs = Observation::new(state, "reach", instruction);
    obs.step = 7;
    obs
}

fn remote_reason(err: Error) -> String {
    match err {
        Error::Remote { reason, .. } => reason,
        other => panic!("expected Error::Remote, got {other}"),
    }
}

#[test]
fn outputs_over_the_wire_equal_a_local_call_with_samples_attention_features_and_timing() {
    let (server, lines) = scripted_server(ServerConfig::new(vec![reach()]), None);
    let mut remote = connect(&server.url());
    assert_eq!(WorldActionModel::spec(&remote), &scripted_spec(), "the spec comes from the metadata");
    let obs = observation(vec![0.1, 0.2], "reach the cube");
    let task = reach();
    let mut local = Scripted(scripted_spec(), 0);
    for (call, req) in [
        InferRequest::new(&obs, &task, 4242),
        InferRequest::new(&obs, &task, 17).with_samples(3).with_attention(true),
    ]
    .iter()
    .enumerate()
    {
        let got = remote.infer(req).expect("served");
        let want = local.infer(req).expect("local call");
        assert_eq!(got.actions, want.actions);
        assert_eq!(got.samples, want.samples);
        assert_eq!(got.attention, want.attention);
        assert_eq!(got.features, want.features, "step, seed and samples reach the model");
        let t = got.timing.expect("a remote call is timed");
        assert!(t.round_trip_ms > 0.0 && t.server_infer_ms.is_some() && t.policy_infer_ms.is_some(), "{t:?}");
        assert_eq!(t.server_prev_total_ms.is_some(), call > 0, "prev_total_ms from the second response on");
    }
    // reset() reaches the server's model with the next call.
    WorldActionModel::reset(&mut remote);
    local.reset();
    let req = InferRequest::new(&obs, &task, 9);
    let (got, want) = (remote.infer(&req).expect("served"), local.infer(&req).expect("local"));
    assert_eq!((got.features, want.features.as_ref().map(|f| f[3])), (want.features.clone(), Some(1.0)));
    // The async twin, driven by a runtime-free executor.
    let req = InferRequest::new(&obs, &task, 5);
    let got = block_on(<RemoteWam as tempo_core::AsyncWorldActionModel>::infer(&mut remote, &req))
        .expect("served async");
    assert_eq!(got.actions, local.infer(&req).expect("local").actions);
    // submit + poll / wait: one call in flight at most.
    remote.submit(&req).expect("submitted");
    assert!(remote.in_flight());
    assert!(matches!(remote.submit(&req), Err(Error::Refused(m)) if m.contains("lock-step")));
    let got = remote.wait(Duration::from_secs(3)).expect("came in time").expect("served");
    assert_eq!(got.actions, local.infer(&req).expect("local").actions);
    assert!(remote.poll().is_none() && !remote.in_flight());
    drop(remote);
    let summary = server.stop().expect("stops");
    assert_eq!((summary.connections, summary.calls), (1, 5));
    let lines = lines.lock().expect("log lock");
    assert!(
        lines.len() == 1 && lines[0].contains("5 calls") && lines[0].contains("client closed (1000)"),
        "{lines:?}"
    );
}

/// The toy's episode, through `model`, under TempoWAM (oracle monitor) or AAC.
fn episode<M: WorldActionModel>(model: M, aac: bool, seed: u64) -> EpisodeReport {
    let mut env = ToyEnv::new(ToyTask::Thread, "randomized");
    let mut report = if aac {
        let params =
            AacParams { translation: vec![0, 1], rotation: vec![], gripper: vec![], ..AacParams::default() };
        let mut exec =
            Executor::builder(model).scheme(AacScheme::new(params)).build().expect("aac fits the mock");
        exec.run_episode(&mut env, seed).expect("episode runs")
    } else {
        let scheme = Config::default()
            .tempo
            .build(env.oracle(), KappaTable::default(), SharedDeltaBook::in_memory())
            .expect("default config");
        let mut exec = Executor::builder(model).scheme(scheme).build().expect("the mock fits");
        exec.run_episode(&mut env, seed).expect("episode runs")
    };
    report.model_seconds = 0.0;
    report.decide_seconds = 0.0;
    report
}

/// The report without its timings, and whether every chunk had one.
fn untimed(mut report: EpisodeReport) -> (EpisodeReport, bool) {
    let timed = report.chunks.iter().all(|c| c.timing.is_some());
    for c in &mut report.chunks {
        c.timing = None;
    }
    (report, timed)
}

/// The toy's mock WAM (on `Thread`, `randomized`) and a server of it.
fn mock_server() -> (MockWam, ServerHandle) {
    let env = ToyEnv::new(ToyTask::Thread, "randomized");
    let task = env.spec().task.clone();
    let mock = MockWam::for_env(&env);
    let factory: ModelFactory = {
        let mock = mock.clone();
        Arc::new(move || Ok(Box::new(mock.clone()) as tempo_core::BoxModel))
    };
    let (server, _) = start(factory, ServerConfig::new(vec![task]), None);
    (mock, server)
}

#[test]
fn an_episode_over_the_wire_replays_the_local_one_exactly() {
    let (mock, server) = mock_server();
    for aac in [false, true] {
        let remote = RemoteWam::connect(&client_config(&server.url())).expect("connects");
        let (remote_report, timed) = untimed(episode(remote, aac, 3));
        assert!(remote_report.calls > 1 && timed, "every remote chunk records its call's timing");
        assert_eq!(remote_report, episode(mock.clone(), aac, 3), "aac: {aac}");
    }
    server.stop().expect("stops");
}

/// Sends a raw HTTP request and returns the whole answer.
#[test]
fn the_overlapped_loop_runs_over_the_wire_and_its_synchronous_mode_replays_the_executor() {
    let (mock, server) = mock_server();
    let scheme = |env: &ToyEnv| {
        Config::default()
            .tempo
            .build(env.oracle(), KappaTable::default(), SharedDeltaBook::in_memory())
            .expect("default config")
    };
    for (params, synchronous) in [(OverlapParams::synchronous(), true), (OverlapParams::overlapped(), false)]
    {
        let mut env = ToyEnv::new(ToyTask::Thread, "randomized");
        // Ticks of 5 ms on the wall clock: a loopback call to the mock comes back within one.
        let remote = RemoteWam::connect(&client_config(&server.url()))
            .expect("connects")
            .with_control_period(std::time::Duration::from_millis(5));
        let mut exec = OverlapExecutor::new(remote, scheme(&env), params).expect("the mock fits");
        let report = exec.run_episode(&mut env, 3).expect("episode runs");
        assert!(report.episode.calls > 1 && report.episode.steps > 0, "{:?}", report.episode);
        if synchronous {
            // The robot holds while each call is out: the episode is the blocking executor's.
            let (mut remote_episode, _) = untimed(report.episode);
            remote_episode.model_seconds = 0.0;
            remote_episode.decide_seconds = 0.0;
            assert_eq!(remote_episode, episode(mock.clone(), false, 3));
        }
    }
    server.stop().expect("stops");
}

fn http(addr: std::net::SocketAddr, request: &str) -> String {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(2))).expect("timeout");
    s.write_all(request.as_bytes()).expect("write");
    let mut out = String::new();
    s.read_to_string(&mut out).expect("read");
    out
}

#[test]
fn healthz_answers_ok_and_other_plain_gets_426() {
    let (server, _) = scripted_server(ServerConfig::default(), Some("k"));
    let ok = http(server.addr(), "GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(
        ok.starts_with("HTTP/1.1 200 OK\r\n")
            && ok.contains("Content-Type: text/plain")
            && ok.ends_with("\r\n\r\nOK\n"),
        "{ok}"
    );
    let plain = http(server.addr(), "GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(plain.starts_with("HTTP/1.1 426 Upgrade Required\r\n"), "{plain}");
    server.stop().expect("stops");
}

#[test]
fn the_api_key_is_checked_on_the_upgrade() {
    let (server, lines) = scripted_server(ServerConfig::new(vec![reach()]), Some("sekrit"));
    let cfg =
        RemoteConfig { api_key_env: Some("TEMPO_TEST_POLICY_KEY".into()), ..client_config(&server.url()) };
    let none = RemoteWam::connect_with_api_key(&client_config(&server.url()), None).err().expect("no key");
    assert!(remote_reason(none).contains("wants an API key (HTTP 401): set `api_key_env`"));
    let wrong = RemoteWam::connect_with_api_key(&cfg, Some("guess".into())).err().expect("wrong key");
    let reason = remote_reason(wrong);
    assert!(
        reason.contains("refused the API key (HTTP 401)") && reason.contains("`TEMPO_TEST_POLICY_KEY`"),
        "{reason}"
    );
    let mut ok = RemoteWam::connect_with_api_key(&cfg, Some("sekrit".into())).expect("the right key");
    let obs = observation(vec![0.1, 0.2], "reach the cube");
    ok.infer(&InferRequest::new(&obs, &reach(), 1)).expect("served");
    drop(ok);
    server.stop().expect("stops");
    let lines = lines.lock().expect("log lock");
    assert_eq!(lines.iter().filter(|l| l.contains("(401)")).count(), 2, "{lines:?}");
}

#[test]
fn an_unknown_prompt_is_an_error_frame_listing_the_known_ones() {
    let tasks = vec![reach(), TaskInfo::new("push", "push the block", "clean", 50.0)];
    let (server, lines) = scripted_server(ServerConfig::new(tasks), None);
    let mut remote = connect(&server.url());
    let obs = observation(vec![0.1, 0.2], "dance");
    let reason = remote_reason(remote.infer(&InferRequest::new(&obs, &reach(), 1)).expect_err("unknown"));
    assert!(reason.contains("unknown prompt `dance`"), "{reason}");
    assert!(
        reason.contains("[\"reach the cube\", \"push the block\"]") && reason.contains("close 1011"),
        "{reason}"
    );
    drop(remote);
    server.stop().expect("stops");
    assert!(lines.lock().expect("log lock")[0].contains("error: unknown prompt"));
}

#[test]
fn a_slow_call_does_not_stall_another_connection_and_the_limit_refuses_extras() {
    let cfg = ServerConfig { max_connections: 2, ..ServerConfig::new(vec![reach()]) };
    let (server, lines) = scripted_server(cfg, None);
    let (slow_obs, fast_obs) =
        (observation(vec![500.0, 0.0], "reach the cube"), observation(vec![0.1, 0.2], "reach the cube"));
    let task = reach();
    let mut slow = connect(&server.url());
    slow.submit(&InferRequest::new(&slow_obs, &task, 1)).expect("submitted");
    let t0 = Instant::now();
    let mut fast = connect(&server.url());
    for seed in 0..3 {
        fast.infer(&InferRequest::new(&fast_obs, &task, seed)).expect("served beside the slow call");
    }
    assert!(t0.elapsed() < Duration::from_millis(600), "the fast connection waited: {:?}", t0.elapsed());
    assert!(slow.poll().is_none(), "the slow call is still running");
    // A third connection is over the limit of two.
    let busy = RemoteWam::connect(&client_config(&server.url())).err().expect("over the limit");
    let reason = remote_reason(busy);
    assert!(
        reason.contains("server busy: it serves at most 2 connections")
            && reason.contains("close 1013")
            && reason.contains("try again later if it is busy"),
        "{reason}"
    );
    // With more tries, a refusal for being busy is tried again (no slot frees here, so all fail).
    let retrying = RemoteConfig {
        reconnect: ReconnectConfig { max_attempts: 3, backoff_ms: 10, max_backoff_ms: 20 },
        ..client_config(&server.url())
    };
    let reason = remote_reason(RemoteWam::connect(&retrying).err().expect("still over the limit"));
    assert!(
        reason.contains("server busy") && reason.contains("(3 tries, reconnect.max_attempts)"),
        "{reason}"
    );
    let out = slow.wait(Duration::from_secs(3)).expect("the slow call ends").expect("served");
    assert!(out.timing.expect("timed").server_infer_ms.expect("server timing") >= 700.0);
    drop((slow, fast));
    server.stop().expect("stops");
    assert!(lines.lock().expect("log lock").iter().any(|l| l.contains("refused: server busy")));
}

#[test]
fn shutdown_closes_open_connections_with_1001() {
    let (server, lines) = scripted_server(ServerConfig::new(vec![reach()]), None);
    let mut remote = connect(&server.url());
    let t0 = Instant::now();
    server.stop().expect("stops");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    let obs = observation(vec![0.1, 0.2], "reach the cube");
    let reason = remote_reason(remote.infer(&InferRequest::new(&obs, &reach(), 1)).expect_err("closed"));
    // Noticed while idle (the next call finds nobody) or on the call itself: either way it says why.
    assert!(reason.contains("(close 1001: server shutting down)"), "{reason}");
    assert!(lines.lock().expect("log lock")[0].contains("server shutdown (1001)"));
}

#[test]
fn pings_are_answered_while_a_slow_call_runs() {
    use tokio_tungstenite::tungstenite::{Message, connect};
    let (server, _) = scripted_server(ServerConfig::new(vec![reach()]), None);
    let (mut ws, _) = connect(server.url()).expect("a plain websocket client connects");
    assert!(matches!(ws.read().expect("metadata"), Message::Binary(_)));
    let slow = tempo_adapters::remote::codec::str_map(vec![
        ("state", tempo_adapters::remote::codec::f32_array(&[500.0, 0.0], &[2])),
        ("prompt", "reach the cube".into()),
    ]);
    ws.send(Message::Binary(tempo_adapters::remote::codec::to_bytes(&slow).into())).expect("request");
    let t0 = Instant::now();
    ws.send(Message::Ping(b"are you there".to_vec().into())).expect("ping");
    let first = ws.read().expect("an answer");
    assert_eq!(first, Message::Pong(b"are you there".to_vec().into()), "the pong comes before the response");
    assert!(t0.elapsed() < Duration::from_millis(500), "{:?}", t0.elapsed());
    assert!(matches!(ws.read().expect("the response"), Message::Binary(_)));
    ws.close(None).expect("close");
    drop(ws);
    server.stop().expect("stops");
}

/// [`Scripted`] that honours committed actions: its chunk starts with them.
struct Inpainting(Scripted);

impl WorldActionModel for Inpainting {
    fn spec(&self) -> &ModelSpec {
        &self.0.0
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let out = self.0.infer(req)?;
        let (h, d) = (self.0.0.horizon, self.0.0.action_dim);
        let mut v = out.actions.into_vec();
        v[..req.prefix.len()].copy_from_slice(req.prefix);
        Ok(ChunkOutput::new(ActionChunk::new(v, h, d)?))
    }
}

#[test]
fn committed_actions_reach_a_model_that_honours_them_and_stay_home_otherwise() {
    let spec = ModelSpec::new("inpainting", 2, 4, 3).with_inpainting();
    let factory = {
        let spec = spec.clone();
        Arc::new(move || Ok(Box::new(Inpainting(Scripted(spec.clone(), 0))) as tempo_core::BoxModel))
    };
    let (server, _) = start(factory, ServerConfig::new(vec![reach()]), None);
    let mut remote = connect(&server.url());
    assert!(WorldActionModel::spec(&remote).inpainting, "the metadata says inpainting");
    let obs = observation(vec![0.1, 0.2], "reach the cube");
    let task = reach();
    let prefix = [9.0, 8.0, 7.0, 6.0];
    let got = remote.infer(&InferRequest::new(&obs, &task, 3).with_prefix(&prefix)).expect("served");
    let want = Inpainting(Scripted(spec, 0)).infer(&InferRequest::new(&obs, &task, 3).with_prefix(&prefix));
    assert_eq!(got.actions, want.expect("local").actions);
    assert_eq!(&got.actions.as_slice()[..4], &prefix);
    // A malformed prefix is refused on this side, before anything is sent.
    let err = remote.infer(&InferRequest::new(&obs, &task, 3).with_prefix(&[1.0; 3])).unwrap_err();
    assert!(matches!(err, Error::Shape { .. }), "{err}");
    drop(remote);
    server.stop().expect("stops");
    // A server whose model does not honour them is not sent any.
    let (server, _) = scripted_server(ServerConfig::new(vec![reach()]), None);
    let mut remote = connect(&server.url());
    assert!(!WorldActionModel::spec(&remote).inpainting);
    let got = remote.infer(&InferRequest::new(&obs, &task, 3).with_prefix(&prefix)).expect("served");
    let want = Scripted(scripted_spec(), 0).infer(&InferRequest::new(&obs, &task, 3)).expect("local");
    assert_eq!(got.actions, want.actions);
    drop(remote);
    server.stop().expect("stops");
}
