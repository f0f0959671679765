//! The HTTP side of the policy server: reading a request head, `/healthz`, the plain-GET and API-key
//! refusals, and the websocket upgrade itself.

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;

/// The longest request head the server reads.
const MAX_HEAD: usize = 16 * 1024;

/// What a request head asks for.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Route {
    /// `GET /healthz` without an upgrade.
    Health,
    /// A websocket upgrade with its `Sec-WebSocket-Key`, authorised.
    Upgrade { key: String },
    /// Anything else: the status line and body to answer with, and why (for the log).
    Refuse { status: &'static str, body: String, why: String },
}

/// Reads the request head; returns it and any bytes read past it. `None` when the client closed
/// before finishing it or sent more than 16 KiB.
pub(crate) async fn read_head(stream: &mut TcpStream) -> std::io::Result<Option<(Vec<u8>, Vec<u8>)>> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Ok(None);
        }
        let from = buf.len().saturating_sub(3);
        buf.extend_from_slice(&chunk[..n]);
        if let Some(i) = buf[from..].windows(4).position(|w| w == b"\r\n\r\n") {
            let end = from + i + 4;
            let rest = buf.split_off(end);
            return Ok(Some((buf, rest)));
        }
        if buf.len() > MAX_HEAD {
            return Ok(None);
        }
    }
}

/// Routes a request head; `api_key` is the key clients must send, if any.
pub(crate) fn route(head: &[u8], api_key: Option<&str>) -> Route {
    let refuse =
        |status, body: &str, why: &str| Route::Refuse { status, body: format!("{body}\n"), why: why.into() };
    let mut headers = [httparse::EMPTY_HEADER; 64];
    let mut req = httparse::Request::new(&mut headers);
    if !matches!(req.parse(head), Ok(httparse::Status::Complete(_))) {
        return refuse("400 Bad Request", "malformed HTTP request", "malformed HTTP request");
    }
    let header = |name: &str| {
        req.headers
            .iter()
            .find(|h| h.name.eq_ignore_ascii_case(name))
            .and_then(|h| std::str::from_utf8(h.value).ok())
            .map(str::trim)
    };
    if req.method != Some("GET") {
        return refuse("405 Method Not Allowed", "only GET: open a websocket, or GET /healthz", "not a GET");
    }
    let has_token = |name: &str, token: &str| {
        header(name).is_some_and(|v| v.split(',').any(|t| t.trim().eq_ignore_ascii_case(token)))
    };
    if !has_token("upgrade", "websocket") || !has_token("connection", "upgrade") {
        let path = req.path.unwrap_or("").split('?').next().unwrap_or("");
        return if path == "/healthz" {
            Route::Health
        } else {
            refuse(
                "426 Upgrade Required",
                "this is a websocket policy server: open a websocket",
                "plain GET (426)",
            )
        };
    }
    if let Some(want) = api_key {
        let sent = header("authorization").and_then(|v| v.strip_prefix("Api-Key ")).map(str::trim);
        if sent != Some(want) {
            return refuse(
                "401 Unauthorized",
                "missing or wrong API key: send the header `Authorization: Api-Key <key>`",
                "refused: missing or wrong API key (401)",
            );
        }
    }
    match (header("sec-websocket-key"), header("sec-websocket-version")) {
        (Some(key), Some("13")) => Route::Upgrade { key: key.to_owned() },
        _ => refuse(
            "400 Bad Request",
            "a websocket upgrade needs Sec-WebSocket-Key and Sec-WebSocket-Version: 13",
            "bad websocket upgrade (400)",
        ),
    }
}

/// Answers a plain HTTP request and ends it.
pub(crate) async fn reply(stream: &mut TcpStream, status: &str, body: &str) -> std::io::Result<()> {
    let upgrade = if status.starts_with("426") { "Upgrade: websocket\r\n" } else { "" };
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {}\r\n{upgrade}Connection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes()).await?;
    stream.write_all(body.as_bytes()).await?;
    stream.flush().await?;
    stream.shutdown().await
}

/// Accepts the websocket upgrade for `key`.
pub(crate) async fn accept(stream: &mut TcpStream, key: &str) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {}\r\n\r\n",
        derive_accept_key(key.as_bytes())
    );
    stream.write_all(head.as_bytes()).await?;
    stream.flush().await
}

#[cfg(test)]
mod tests {
    use super::*;

    const UPGRADE: &str = "GET / HTTP/1.1\r\nHost: h\r\nUpgrade: websocket\r\nConnection: keep-alive, Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n";

    fn head(extra: &str) -> Vec<u8> {
        format!("{UPGRADE}{extra}\r\n").into_bytes()
    }

    #[test]
    fn routes_health_plain_gets_keys_and_upgrades() {
        assert_eq!(route(b"GET /healthz HTTP/1.1\r\nHost: h\r\n\r\n", Some("k")), Route::Health);
        let plain = route(b"GET /x HTTP/1.1\r\n\r\n", None);
        assert!(matches!(plain, Route::Refuse { status: "426 Upgrade Required", .. }), "{plain:?}");
        assert!(matches!(
            route(b"POST / HTTP/1.1\r\n\r\n", None),
            Route::Refuse { status: "405 Method Not Allowed", .. }
        ));
        let key = "dGhlIHNhbXBsZSBub25jZQ==".to_owned();
        assert_eq!(route(&head(""), None), Route::Upgrade { key: key.clone() });
        assert!(matches!(route(&head(""), Some("k")), Route::Refuse { status: "401 Unauthorized", .. }));
        assert!(matches!(route(&head("Authorization: Api-Key j\r\n"), Some("k")), Route::Refuse { .. }));
        assert_eq!(route(&head("Authorization: Api-Key k\r\n"), Some("k")), Route::Upgrade { key });
        // RFC 6455's example.
        assert_eq!(derive_accept_key(b"dGhlIHNhbXBsZSBub25jZQ=="), "s3pPLMBiTxaQ9kYGzzhZRbK+xOo=");
    }
}
