//! One websocket connection to a policy server, driven by the client's worker runtime: opening it
//! (bounded retries, the API key, the metadata frame) and one lock-step exchange.

use std::io::ErrorKind;
use std::sync::Arc;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use rmpv::Value;
use tempo_core::{Error, Result};
use tokio::net::TcpStream;
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::protocol::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::{self, Message};
use tokio_tungstenite::{Connector, MaybeTlsStream, WebSocketStream};

use super::config::{ReconnectConfig, RemoteConfig};
use super::response::ServerMetadata;

/// What the worker needs to open connections: resolved once, from the config.
pub(crate) struct Settings {
    /// The URL, which also names the server in errors.
    pub url: String,
    /// `Authorization: Api-Key <key>`, when configured.
    pub api_key: Option<String>,
    /// The variable the key came from, for messages.
    pub api_key_env: Option<String>,
    pub connect_timeout: Duration,
    pub call_timeout: Duration,
    pub reconnect: ReconnectConfig,
    tls: Connector,
}

impl Settings {
    /// Resolves `cfg` (validated) with `api_key`.
    pub fn new(cfg: &RemoteConfig, api_key: Option<String>) -> Result<Self> {
        let tls = if cfg.url.starts_with("wss://") {
            // ring rather than aws-lc-rs keeps the build free of CMake; 0.23.48 deprecates it only for
            // lacking post-quantum key exchange, which openpi servers do not need.
            #[allow(deprecated)]
            let provider = Arc::new(rustls::crypto::ring::default_provider());
            let roots = rustls::RootCertStore { roots: webpki_roots::TLS_SERVER_ROOTS.to_vec() };
            let tls = rustls::ClientConfig::builder_with_provider(provider)
                .with_safe_default_protocol_versions()
                .map_err(|e| Error::remote_caused_by(&cfg.url, "cannot set up TLS for wss://", e))?
                .with_root_certificates(roots)
                .with_no_client_auth();
            Connector::Rustls(Arc::new(tls))
        } else {
            Connector::Plain
        };
        Ok(Settings {
            url: cfg.url.clone(),
            api_key,
            api_key_env: cfg.api_key_env.clone(),
            connect_timeout: cfg.connect_timeout(),
            call_timeout: cfg.call_timeout(),
            reconnect: cfg.reconnect,
            tls,
        })
    }

    fn fault(&self, reason: impl Into<String>) -> Error {
        Error::remote(&self.url, reason)
    }

    fn fault_by(&self, reason: impl Into<String>, source: tungstenite::Error) -> Error {
        Error::remote_caused_by(&self.url, reason, source)
    }
}

/// No message-size limits (frames of several MB are normal) and no compression, as openpi.
fn ws_config() -> WebSocketConfig {
    WebSocketConfig::default().max_message_size(None).max_frame_size(None)
}

/// An open connection whose metadata frame has been read.
pub(crate) struct Link {
    ws: WebSocketStream<MaybeTlsStream<TcpStream>>,
    /// The metadata the server sent.
    pub metadata: ServerMetadata,
    /// The metadata frame as sent.
    pub raw_metadata: Value,
}

/// One failed try, and whether another may help.
struct Failed {
    error: Error,
    retry: bool,
}

fn is_refusal(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(io) if matches!(io.kind(), ErrorKind::ConnectionRefused | ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted))
}

impl Link {
    /// Opens a connection, retrying a refused one as `s.reconnect` says.
    pub async fn open(s: &Settings) -> Result<Link> {
        let tries = s.reconnect.max_attempts.max(1);
        let mut attempt = 1;
        loop {
            match Self::try_open(s).await {
                Ok(link) => return Ok(link),
                Err(f) if f.retry && attempt < tries => {
                    tokio::time::sleep(s.reconnect.backoff(attempt)).await;
                    attempt += 1;
                }
                Err(f) if f.retry => {
                    let Error::Remote { reason, source, .. } = f.error else { return Err(f.error) };
                    let reason = format!("{reason} ({tries} tries, reconnect.max_attempts)");
                    return Err(Error::Remote { server: s.url.clone(), reason, source });
                }
                Err(f) => return Err(f.error),
            }
        }
    }

    async fn try_open(s: &Settings) -> Result<Link, Failed> {
        let fail = |error| Failed { error, retry: false };
        let mut request =
            s.url.as_str().into_client_request().map_err(|e| fail(s.fault_by("is not a valid URL", e)))?;
        if let Some(key) = &s.api_key {
            let value = HeaderValue::from_str(&format!("Api-Key {key}")).map_err(|_| {
                fail(s.fault(
                    "the API key holds characters an HTTP header cannot carry: check the variable's value",
                ))
            })?;
            request.headers_mut().insert("Authorization", value);
        }
        let connect = tokio_tungstenite::connect_async_tls_with_config(
            request,
            Some(ws_config()),
            true,
            Some(s.tls.clone()),
        );
        let ms = s.connect_timeout.as_millis();
        let (mut ws, _) = match timeout(s.connect_timeout, connect).await {
            Err(_) => {
                return Err(fail(s.fault(format!(
                    "no websocket handshake within connect_timeout_ms = {ms}: check the address and the network, or raise connect_timeout_ms"
                ))));
            }
            Ok(Err(e)) if is_refusal(&e) => {
                let reason = "connection refused: is the policy server running and listening there? start it, or fix `url`";
                return Err(Failed { error: s.fault_by(reason, e), retry: true });
            }
            Ok(Err(tungstenite::Error::Http(resp))) => {
                let status = resp.status();
                let reason = if status.as_u16() == 401 {
                    match &s.api_key_env {
                        Some(var) => format!(
                            "the server refused the API key (HTTP 401): set the environment variable `{var}` to the server's key"
                        ),
                        None => "the server wants an API key (HTTP 401): set `api_key_env` to the variable that holds it".into(),
                    }
                } else {
                    format!(
                        "the server answered the upgrade with HTTP {status}: is this a websocket policy server? check `url`"
                    )
                };
                return Err(fail(s.fault(reason)));
            }
            Ok(Err(e)) => return Err(fail(s.fault_by("cannot open the websocket; check `url`", e))),
            Ok(Ok(pair)) => pair,
        };
        let frame = match timeout(s.connect_timeout, next_payload(&mut ws)).await {
            Err(_) => {
                return Err(fail(s.fault(format!(
                    "the server accepted the connection but sent no metadata frame within connect_timeout_ms = {ms}: an openpi policy server sends one right after the upgrade; is this one?"
                ))));
            }
            Ok(Err(broken)) => {
                // A server at its connection limit refuses with close 1013 ("try again later"): a
                // slot may free within the reconnect policy's tries (a client that just dropped
                // its connection, say).
                let retry = broken.is_busy();
                return Err(Failed { error: broken.into_error(s, "before sending its metadata"), retry });
            }
            Ok(Ok(frame)) => frame,
        };
        let (metadata, raw_metadata) = ServerMetadata::decode(&frame).map_err(|e| fail(s.fault(e)))?;
        Ok(Link { ws, metadata, raw_metadata })
    }

    /// Sends one request and reads its response (the caller bounds the time).
    pub async fn exchange(&mut self, s: &Settings, request: Vec<u8>) -> Result<Vec<u8>> {
        self.ws.send(Message::Binary(request.into())).await.map_err(|e| {
            s.fault_by("cannot send the request: the connection is gone (did the server die?); restart it, the episode cannot continue", e)
        })?;
        next_payload(&mut self.ws).await.map_err(|b| b.into_error(s, MID_CALL))
    }

    /// Reads while no call is out, answering pings; resolves, saying why, when the connection is no
    /// longer usable (closed, broken, or a frame nobody asked for).
    pub async fn idle(&mut self) -> String {
        loop {
            match self.ws.next().await {
                Some(Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_))) => {}
                Some(Ok(Message::Close(f))) => return describe(f).unwrap_or_else(|| "closed".into()),
                Some(Ok(_)) => return "it sent a frame between calls".into(),
                Some(Err(e)) => return format!("broken: {e}"),
                None => return "closed".into(),
            }
        }
    }

    /// Closes with 1000, waiting at most a second for the server's answer.
    pub async fn close(mut self) {
        let frame = CloseFrame { code: CloseCode::Normal, reason: "".into() };
        let _ = timeout(Duration::from_secs(1), async {
            if self.ws.close(Some(frame)).await.is_ok() {
                while let Some(Ok(_)) = self.ws.next().await {}
            }
        })
        .await;
    }
}

/// When a call's frame did not come, for messages.
const MID_CALL: &str = "mid-call";

/// Why no binary frame came.
enum Broken {
    /// The server sent a text frame (openpi's traceback), then `close`.
    ErrorFrame { text: String, close: Option<String> },
    /// A close frame, or the stream ended.
    Closed(Option<String>),
    /// The transport failed.
    Transport(tungstenite::Error),
}

impl Broken {
    /// Whether the server closed with 1013 (Try Again Later), as `tempo serve` does at its
    /// connection limit.
    fn is_busy(&self) -> bool {
        let close = match self {
            Broken::ErrorFrame { close, .. } | Broken::Closed(close) => close.as_deref(),
            Broken::Transport(_) => None,
        };
        close.is_some_and(|c| c == "close 1013" || c.starts_with("close 1013:"))
    }

    fn into_error(self, s: &Settings, when: &str) -> Error {
        match self {
            Broken::ErrorFrame { text, close } => {
                let hint = if when == MID_CALL {
                    "fix the request (keys, shapes, prompt) or the server's policy"
                } else {
                    "it refused the connection: check its log, or try again later if it is busy"
                };
                s.fault(format!(
                    "the server failed {when} and closed the connection{}; its error: {}; {hint}",
                    close.map(|c| format!(" ({c})")).unwrap_or_default(),
                    text.trim_end()
                ))
            }
            Broken::Closed(close) => s.fault(format!(
                "the server closed the connection {when}{} (it died or was stopped); restart it, the episode cannot continue",
                close.map(|c| format!(" ({c})")).unwrap_or_default()
            )),
            Broken::Transport(e) => s.fault_by(
                format!("the connection broke {when} (did the server die?); restart it, the episode cannot continue"),
                e,
            ),
        }
    }
}

fn describe(frame: Option<CloseFrame>) -> Option<String> {
    frame.map(|f| {
        let code = u16::from(f.code);
        if f.reason.is_empty() { format!("close {code}") } else { format!("close {code}: {}", f.reason) }
    })
}

/// The next binary payload, skipping pings and pongs.
async fn next_payload(ws: &mut WebSocketStream<MaybeTlsStream<TcpStream>>) -> Result<Vec<u8>, Broken> {
    loop {
        match ws.next().await {
            None => return Err(Broken::Closed(None)),
            Some(Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed)) => {
                return Err(Broken::Closed(None));
            }
            Some(Err(e)) => return Err(Broken::Transport(e)),
            Some(Ok(Message::Binary(b))) => return Ok(b.to_vec()),
            Some(Ok(Message::Text(t))) => {
                // openpi follows the traceback with close 1011; read it briefly for the message.
                let close = match timeout(Duration::from_millis(500), ws.next()).await {
                    Ok(Some(Ok(Message::Close(f)))) => describe(f),
                    _ => None,
                };
                return Err(Broken::ErrorFrame { text: t.to_string(), close });
            }
            Some(Ok(Message::Close(f))) => return Err(Broken::Closed(describe(f))),
            Some(Ok(_)) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wss_urls_get_a_rustls_connector_with_ring_and_ws_urls_a_plain_one() {
        let tls = Settings::new(&RemoteConfig::new("wss://policy.example:443"), None).unwrap();
        assert!(matches!(tls.tls, Connector::Rustls(_)));
        let plain = Settings::new(&RemoteConfig::new("ws://127.0.0.1:8000"), Some("k".into())).unwrap();
        assert!(matches!(plain.tls, Connector::Plain));
        assert_eq!(plain.api_key.as_deref(), Some("k"));
    }
}
