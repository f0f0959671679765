//! Interop with the openpi-style Python peer (`python/openpi_peer.py`, msgpack-numpy as
//! `openpi_client`, websockets as openpi's server): our `RemoteWam` against its scripted server, and
//! its client against our policy server, including the error path and the API key. Loopback only.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::mpsc;
use std::thread;
use std::time::Duration;

use serde_json::Value as Json;
use tempo_adapters::remote::{
    PolicyServer, ReconnectConfig, RemoteConfig, RemoteWam, ServerConfig, ServerHandle,
};
use tempo_core::{
    ActionChunk, BoxModel, ChunkOutput, Error, InferRequest, ModelSpec, Observation, Result, TaskInfo,
    WorldActionModel,
};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The project venv's Python; fails the test with what to do when it is missing.
fn python() -> PathBuf {
    let py = root().join(".venv/bin/python");
    assert!(py.exists(), "{} is missing: run scripts/setup.sh to create the project venv", py.display());
    py
}

fn peer() -> Command {
    let mut cmd = Command::new(python());
    cmd.arg(root().join("python/openpi_peer.py"));
    cmd
}

/// The peer's scripted policy: `float32(f64(state[j % S]) + 0.001 i + 0.0001 j)`.
fn scripted(state: &[f32], horizon: usize, action_dim: usize) -> Vec<f32> {
    (0..horizon)
        .flat_map(|i| {
            (0..action_dim).map(move |j| {
                (f64::from(state[j % state.len()]) + 0.001 * i as f64 + 0.0001 * j as f64) as f32
            })
        })
        .collect()
}

/// The Python server, killed on drop.
struct PyServer {
    child: Child,
    url: String,
}

impl PyServer {
    fn start(horizon: usize, action_dim: usize, extra: &[&str]) -> Self {
        let mut child = peer()
            .args(["serve", "--host", "127.0.0.1", "--port", "0"])
            .args(["--horizon", &horizon.to_string(), "--action-dim", &action_dim.to_string()])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start python/openpi_peer.py serve");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, rx) = mpsc::channel();
        thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(std::result::Result::ok) {
                if let Some(port) = line.strip_prefix("PORT ") {
                    let _ = tx.send(port.trim().to_owned());
                }
            }
        });
        let port = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(p) => p,
            Err(_) => {
                let _ = child.kill();
                panic!("python/openpi_peer.py serve printed no `PORT <n>` within 30 s");
            }
        };
        PyServer { child, url: format!("ws://127.0.0.1:{port}") }
    }
}

impl Drop for PyServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn config(url: &str, horizon: usize, action_dim: usize) -> RemoteConfig {
    RemoteConfig {
        horizon: Some(horizon),
        action_dim: Some(action_dim),
        connect_timeout_ms: 5000,
        call_timeout_ms: 5000,
        reconnect: ReconnectConfig { max_attempts: 1, backoff_ms: 0, max_backoff_ms: 0 },
        ..RemoteConfig::new(url)
    }
}

fn reach() -> TaskInfo {
    TaskInfo::new("reach", "reach the cube", "clean", 40.0)
}

fn call(model: &mut RemoteWam, prompt: &str) -> Result<ChunkOutput> {
    let obs = Observation::new(vec![0.1, 0.2], "reach", prompt);
    WorldActionModel::infer(model, &InferRequest::new(&obs, &reach(), 3))
}

fn remote_reason(err: Error) -> String {
    match err {
        Error::Remote { reason, .. } => reason,
        other => panic!("expected Error::Remote, got {other}"),
    }
}

#[test]
fn our_client_against_the_python_server() {
    let server = PyServer::start(5, 3, &["--metadata", r#"{"reset_pose": [0.0, 1.0]}"#]);
    let mut model = RemoteWam::connect(&config(&server.url, 5, 3)).expect("connects to the python server");
    let meta = tempo_adapters::remote::codec::get(model.metadata(), "reset_pose").cloned();
    assert!(meta.is_some_and(|v| v.is_array()), "the metadata frame is kept: {:?}", model.metadata());
    for n in 0..2 {
        let out = call(&mut model, "reach the cube").expect("served");
        assert_eq!(out.actions.as_slice(), scripted(&[0.1, 0.2], 5, 3).as_slice());
        let t = out.timing.expect("timed");
        assert!(t.server_infer_ms.is_some() && t.policy_infer_ms.is_some(), "{t:?}");
        assert_eq!(t.server_prev_total_ms.is_some(), n > 0, "{t:?}");
    }
    let reason = remote_reason(call(&mut model, "fail").expect_err("the policy raises"));
    assert!(reason.contains("RuntimeError: scripted failure: prompt == 'fail'"), "{reason}");
    assert!(
        reason.contains("close 1011: Internal server error. Traceback included in previous frame."),
        "{reason}"
    );
    // A server that checks the key.
    let keyed = PyServer::start(2, 2, &["--api-key", "sekrit"]);
    let refused = RemoteWam::connect_with_api_key(&config(&keyed.url, 2, 2), None).err().expect("no key");
    assert!(remote_reason(refused).contains("HTTP 401"));
    let mut ok =
        RemoteWam::connect_with_api_key(&config(&keyed.url, 2, 2), Some("sekrit".into())).expect("key");
    assert_eq!(
        call(&mut ok, "x").expect("served").actions.as_slice(),
        scripted(&[0.1, 0.2], 2, 2).as_slice()
    );
}

/// The peer's policy, as our model (float32 arithmetic, so compared through f32 below).
struct Scripted(ModelSpec);

impl WorldActionModel for Scripted {
    fn spec(&self) -> &ModelSpec {
        &self.0
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let (h, d) = (self.0.horizon, self.0.action_dim);
        if let Some(img) = &req.obs.image {
            assert_eq!(
                (img.height, img.width, img.channels),
                (8, 8, 3),
                "the [3, 8, 8] frame arrives as 8x8 RGB"
            );
        }
        Ok(ChunkOutput::new(ActionChunk::new(scripted(&req.obs.state, h, d), h, d)?))
    }
}

fn our_server(key: Option<&str>) -> ServerHandle {
    let factory = Arc::new(|| Ok(Box::new(Scripted(ModelSpec::new("scripted", 2, 4, 3))) as BoxModel));
    PolicyServer::bind("127.0.0.1:0", factory, ServerConfig::new(vec![reach()]))
        .expect("bind")
        .with_api_key(key.map(Into::into))
        .with_log(|_| {})
        .spawn()
        .expect("spawn")
}

/// Runs the Python client; its exit status and JSON lines.
fn py_client(url: &str, args: &[&str]) -> (i32, Vec<Json>) {
    let out = peer()
        .args(["client", "--url", url, "--state", "0.1,0.2", "--timeout", "5"])
        .args(args)
        .stderr(Stdio::inherit())
        .output()
        .expect("run python/openpi_peer.py client");
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not a JSON line ({e}): {l}")))
        .collect();
    (out.status.code().unwrap_or(-1), lines)
}

#[test]
fn the_python_client_against_our_server() {
    let server = our_server(None);
    let (code, lines) = py_client(&server.url(), &["--prompt", "reach the cube", "--calls", "2"]);
    assert_eq!(code, 0, "{lines:?}");
    let meta = &lines[0]["metadata"];
    assert_eq!((meta["horizon"].as_u64(), meta["action_dim"].as_u64()), (Some(4), Some(2)), "{meta}");
    assert_eq!(meta["execution_horizon"].as_u64(), Some(3));
    let want = scripted(&[0.1, 0.2], 4, 2);
    for (n, line) in lines[1..].iter().enumerate() {
        let got: Vec<f32> = line["actions"]
            .as_array()
            .expect("[[...]]")
            .iter()
            .flat_map(|row| {
                row.as_array().expect("a row").iter().map(|v| v.as_f64().expect("a float") as f32)
            })
            .collect();
        assert_eq!(got, want);
        let keys: Vec<&str> =
            line["keys"].as_array().expect("keys").iter().filter_map(Json::as_str).collect();
        assert_eq!(keys, ["actions", "policy_timing", "server_timing"]);
        assert!(line["server_timing"]["infer_ms"].is_f64());
        assert_eq!(line["server_timing"]["prev_total_ms"].is_f64(), n > 0, "{line}");
    }
    assert_eq!(lines.len(), 3);
    // A [3, H, W] uint8 frame under `image`.
    let (code, lines) = py_client(
        &server.url(),
        &["--prompt", "reach the cube", "--image-key", "image", "--image-shape", "3,8,8"],
    );
    assert_eq!(code, 0, "{lines:?}");
    // The error path: an unknown prompt is a text frame (exit 3).
    let (code, lines) = py_client(&server.url(), &["--prompt", "dance"]);
    assert_eq!(code, 3, "{lines:?}");
    let error = lines.last().and_then(|l| l["error"].as_str()).expect("an error line");
    assert!(error.contains("unknown prompt `dance`") && error.contains("reach the cube"), "{error}");
    // An HTTP client of Python's standard library: /healthz is 200 OK, another plain GET 426.
    let probe = "import sys, urllib.request, urllib.error\n\
        r = urllib.request.urlopen(sys.argv[1] + '/healthz', timeout=5)\n\
        print(r.status, r.headers['Content-Type'], repr(r.read()))\n\
        try:\n    urllib.request.urlopen(sys.argv[1] + '/', timeout=5)\n\
        except urllib.error.HTTPError as e:\n    print(e.code)\n";
    let out = Command::new(python())
        .args(["-c", probe, &format!("http://{}", server.addr())])
        .output()
        .expect("run python");
    assert_eq!(String::from_utf8_lossy(&out.stdout), "200 text/plain b'OK\\n'\n426\n", "{out:?}");
    server.stop().expect("stops");

    let keyed = our_server(Some("sekrit"));
    let (code, lines) = py_client(&keyed.url(), &["--prompt", "reach the cube"]);
    assert_eq!((code, lines[0]["status"].as_u64()), (4, Some(401)), "{lines:?}");
    let (code, lines) = py_client(&keyed.url(), &["--prompt", "reach the cube", "--api-key", "sekrit"]);
    assert_eq!(code, 0, "{lines:?}");
    keyed.stop().expect("stops");
}
