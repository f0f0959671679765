//! `tempo serve` and `tempo eval --backbone ws://...`: an evaluation over loopback reproduces the
//! local run's episodes (same seeds, outcomes, calls and decisions), the server checks its API key
//! and stops cleanly on SIGTERM, and bad input is refused with a message. Loopback only; every wait
//! is bounded.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::Duration;

mod common;

use common::{err, ok, tempo};

/// How long a server may take to load its model and bind.
const START: Duration = Duration::from_secs(120);

/// A `tempo serve` child process, killed on drop.
struct Server {
    child: Option<Child>,
    url: String,
    rest: mpsc::Receiver<String>,
}

impl Server {
    fn start(args: &[&str], env: &[(&str, &str)]) -> Server {
        let mut child = Command::new(env!("CARGO_BIN_EXE_tempo"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["serve", "--host", "127.0.0.1", "--port", "0"])
            .args(args)
            .envs(env.iter().copied())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("tempo serve starts");
        let stdout = BufReader::new(child.stdout.take().unwrap());
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in stdout.lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let first = rx.recv_timeout(START).expect("tempo serve prints its address");
        let url = first
            .split_whitespace()
            .find(|w| w.starts_with("ws://"))
            .unwrap_or_else(|| panic!("no address in `{first}`"))
            .to_string();
        Server { child: Some(child), url, rest: rx }
    }

    /// Sends SIGTERM and waits (bounded) for the exit; returns the status and the rest of stdout.
    fn stop(mut self) -> (ExitStatus, String) {
        let mut child = self.child.take().expect("a running server");
        let pid = child.id().to_string();
        assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(child.wait());
        });
        let status = rx.recv_timeout(Duration::from_secs(30)).expect("tempo serve exits on SIGTERM").unwrap();
        let rest: Vec<String> = self.rest.try_iter().collect();
        (status, rest.join("\n"))
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(child) = self.child.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The episodes of a run folder without what differs between a local and a remote run: the
/// backbone's name and the timings.
fn episodes(dir: &Path) -> Vec<serde_json::Value> {
    let mut eps = common::episodes(dir);
    for e in &mut eps {
        e.as_object_mut().unwrap().remove("backbone");
    }
    eps
}

#[test]
fn eval_over_tempo_serve_reproduces_the_local_run() {
    let server = Server::start(&["--model", "fastwam", "--runtime", "ort"], &[]);
    let tmp = common::scratch_dir("serve-cli", "reproduce");
    let (local, remote) = (tmp.path().join("local"), tmp.path().join("remote"));
    let grid = [
        "--runtime",
        "ort",
        "--scheme",
        "fixed:24",
        "--scheme",
        "tempowam",
        "--task",
        "reach",
        "--task",
        "push",
        "--setting",
        "clean",
        "--setting",
        "randomized",
        "--episodes",
        "2",
        "--threads",
        "1",
    ];
    let eval = |backbone: &[&str], out: &Path| {
        let mut args = vec!["eval", "--out", out.to_str().unwrap()];
        args.extend_from_slice(backbone);
        args.extend_from_slice(&grid);
        ok(&tempo(&args))
    };
    eval(&["--backbone", "fastwam"], &local);
    let monitor =
        ["--monitor", "monitors/rpm-fastwam-s2", "--calibration", "monitors/rpm-fastwam-s2/calibration.json"];
    let text = eval(&[&["--backbone", server.url.as_str()][..], &monitor[..]].concat(), &remote);
    assert!(text.contains("16 episodes run"), "{text}");

    let (a, b) = (episodes(&local), episodes(&remote));
    assert_eq!(a.len(), 16);
    assert!(a.iter().any(|e| e["scheme"] == "tempowam" && !e["decisions"].as_array().unwrap().is_empty()));
    assert_eq!(a, b, "the remote run differs from the local one");
    // The remote run recorded the server's timing of every call.
    let raw = std::fs::read_to_string(remote.join("results.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(raw.lines().next().unwrap()).unwrap();
    assert!(first["chunks"][0]["timing"]["server_infer_ms"].as_f64().is_some(), "{first}");

    let (status, rest) = server.stop();
    assert!(status.success(), "{status:?}");
    assert!(rest.contains("tempo serve: stopped after"), "{rest}");
}

#[test]
fn the_api_key_is_checked_and_bad_input_is_refused() {
    let key = [("TEMPO_SERVE_TEST_KEY", "sesame")];
    let server = Server::start(&["--model", "fastwam", "--api-key-env", "TEMPO_SERVE_TEST_KEY"], &key);
    let tmp = common::scratch_dir("serve-cli", "key");
    let out = tmp.path().join("run");
    let args = [
        "eval",
        "--out",
        out.to_str().unwrap(),
        "--backbone",
        &server.url,
        "--runtime",
        "ort",
        "--scheme",
        "fixed:24",
        "--task",
        "reach",
        "--episodes",
        "1",
    ];
    // No key: the upgrade is refused, and the eval says so before any episode runs.
    let e = err(&tempo(&args));
    assert!(e.contains("401"), "{e}");
    assert!(!out.join("results.jsonl").exists());
    drop(server);

    // A model folder that is not one, and a key variable that is not set.
    let e = err(&tempo(&["serve", "--model", "no/such/model", "--port", "0"]));
    assert!(e.contains("no/such/model"), "{e}");
    let e = err(&tempo(&["serve", "--port", "0", "--api-key-env", "TEMPO_SERVE_UNSET_VARIABLE"]));
    assert!(e.contains("TEMPO_SERVE_UNSET_VARIABLE"), "{e}");
    // A remote backbone nobody serves.
    let e = err(&tempo(&[
        "eval",
        "--out",
        out.to_str().unwrap(),
        "--backbone",
        "ws://127.0.0.1:9",
        "--runtime",
        "ort",
    ]));
    assert!(e.contains("ws://127.0.0.1:9"), "{e}");
}

#[test]
fn bench_overlap_runs_in_real_time_against_tempo_serve() {
    let server = Server::start(&["--model", "fastwam", "--runtime", "ort", "--delay-ms", "3"], &[]);
    let tmp = common::scratch_dir("serve-cli", "overlap");
    let json = tmp.path().join("overlap.json");
    // A 2 ms control period, so that the real-time episodes take a fraction of a second.
    let args = ["bench", "overlap", "--backbone", &server.url, "--task", "reach", "--setting", "clean"];
    let text = ok(&tempo(
        &[
            &args[..],
            &[
                "--episodes",
                "1",
                "--period",
                "2",
                "--scheme",
                "tempowam-overlap",
                "--scheme",
                "lerobot-async",
            ],
            &["--threads", "1", "--json", json.to_str().unwrap()],
        ]
        .concat(),
    ));
    assert!(text.contains("tempowam-overlap: in real time against ws://"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        let s = &r["sums"];
        assert_eq!(s["episodes"], 1);
        // Every call the loop made was answered and timed, but for one the episode may have ended
        // with it still out (dropped at the reset); each took at least the server's delay.
        let (answered, calls) = (s["answered"].as_u64().unwrap(), s["calls"].as_u64().unwrap());
        assert!(answered >= 1 && answered <= calls && answered + 1 >= calls, "{r}");
        assert!(r["latency_ms"].as_f64().unwrap() >= 3.0, "{r}");
    }
    // The latency of a remote backbone is measured, not given; a negative delay is refused.
    let e = err(&tempo(&[&args[..], &["--latency", "50"]].concat()));
    assert!(e.contains("give no --latency") && e.contains("--delay-ms"), "{e}");
    let e = err(&tempo(&["serve", "--model", "fastwam", "--port", "0", "--delay-ms=-1"]));
    assert!(e.contains("delay_ms") && e.contains("0 or more"), "{e}");
    let (status, _) = server.stop();
    assert!(status.success(), "{status}");
}
