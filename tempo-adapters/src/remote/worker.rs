//! The client's worker thread: a current-thread tokio runtime that owns the connection, serves one
//! call at a time, answers pings while idle and reconnects after a failure.

use std::time::{Duration, Instant};

use rmpv::Value;
use tempo_core::{Error, Result};
use tokio::sync::{mpsc, oneshot};

use super::connection::{Link, Settings};
use super::response::ServerMetadata;

/// A response frame and how long it took to come.
pub(crate) type Exchanged = Result<(Vec<u8>, Duration)>;

/// One request for the worker.
pub(crate) struct Job {
    pub(crate) request: Vec<u8>,
    pub(crate) reply: oneshot::Sender<Exchanged>,
}

/// The worker: connects, reports the metadata, then serves jobs one at a time until the queue closes.
pub(crate) fn run_worker(
    s: Settings,
    mut jobs: mpsc::UnboundedReceiver<Job>,
    ready: std::sync::mpsc::Sender<Result<(ServerMetadata, Value)>>,
) {
    let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            let _ = ready.send(Err(Error::io("cannot start the tokio runtime of remote model", &s.url, e)));
            return;
        }
    };
    rt.block_on(async move {
        let first = match Link::open(&s).await {
            Ok(link) => link,
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        let meta = first.metadata.clone();
        let _ = ready.send(Ok((meta.clone(), first.raw_metadata.clone())));
        let mut link = Some(first);
        // Why the server dropped the idle connection, for the next call's error.
        let mut lost: Option<String> = None;
        loop {
            // While idle, keep reading: pings are answered (openpi's server drops a client that
            // leaves its pings unanswered for 20 s) and a server that goes away is noticed.
            let job = match &mut link {
                Some(l) => tokio::select! {
                    job = jobs.recv() => Ok(job),
                    why = l.idle() => Err(why),
                },
                None => Ok(jobs.recv().await),
            };
            let job = match job {
                Ok(job) => job,
                Err(why) => {
                    link = None;
                    lost = Some(why);
                    continue;
                }
            };
            let Some(Job { request, mut reply }) = job else { break };
            tokio::select! {
                result = call(&s, &mut link, &meta, request) => {
                    let why = lost.take();
                    let _ = reply.send(result.map_err(|e| explain(e, why)));
                }
                // The caller gave up on the call: the connection is out of step, drop it.
                () = reply.closed() => link = None,
            }
        }
        if let Some(l) = link {
            l.close().await;
        }
    });
}

/// Adds to a call's error that the server had closed the idle connection before it.
fn explain(e: Error, lost: Option<String>) -> Error {
    match (e, lost) {
        (Error::Remote { server, reason, source }, Some(why)) => {
            let reason = format!("{reason}; before this call the server had closed the connection ({why})");
            Error::Remote { server, reason, source }
        }
        (e, _) => e,
    }
}

/// One call, reconnecting first when the last one dropped the connection.
async fn call(s: &Settings, link: &mut Option<Link>, meta: &ServerMetadata, request: Vec<u8>) -> Exchanged {
    let l = match link {
        Some(l) => l,
        None => {
            let l = Link::open(s).await?;
            if (l.metadata.horizon, l.metadata.action_dim) != (meta.horizon, meta.action_dim) {
                return Err(Error::remote(
                    &s.url,
                    "the server came back serving another model (its horizon or action_dim changed): reconnect the model",
                ));
            }
            link.insert(l)
        }
    };
    let t0 = Instant::now();
    match tokio::time::timeout(s.call_timeout, l.exchange(s, request)).await {
        Ok(Ok(response)) => Ok((response, t0.elapsed())),
        Ok(Err(e)) => {
            *link = None;
            Err(e)
        }
        Err(_) => {
            *link = None;
            Err(Error::remote(
                &s.url,
                format!(
                    "the call took longer than call_timeout_ms = {}: the server is stuck or overloaded; check it or raise call_timeout_ms (the connection was dropped; the next call reconnects)",
                    s.call_timeout.as_millis()
                ),
            ))
        }
    }
}
