//! Configuration of a remote model ([`RemoteConfig`]) and of the policy server ([`ServerConfig`]):
//! plain serde structs, strict about unknown keys, validated with messages that say what to do.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use tempo_core::{Error, Result, TaskInfo};

/// The request keys an observation is sent under (openpi's usual names by default).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObservationKeys {
    /// The low-dimensional state, float32 `[S]`.
    pub state: String,
    /// The instruction string.
    pub prompt: String,
    /// The camera frame (at the top level, or inside `images` when that is set).
    pub image: String,
    /// A nested map of camera frames (`{"images": {"image": ...}}`); `None` sends the frame at the
    /// top level. A server reads the frame under `image` at the top level first, then this map's
    /// `image` entry, then its first entry.
    pub images: Option<String>,
}

impl Default for ObservationKeys {
    fn default() -> Self {
        ObservationKeys {
            state: "state".into(),
            prompt: "prompt".into(),
            image: "image".into(),
            images: None,
        }
    }
}

impl ObservationKeys {
    fn validate(&self, prefix: &str) -> Result<()> {
        let mut seen = Vec::new();
        for (name, key) in [("state", &self.state), ("prompt", &self.prompt), ("image", &self.image)]
            .into_iter()
            .chain(self.images.as_ref().map(|k| ("images", k)))
        {
            if key.is_empty() {
                return Err(Error::config(format!("{prefix}.keys.{name}"), "is empty: name the request key"));
            }
            if key.starts_with("tempo/") {
                return Err(Error::config(
                    format!("{prefix}.keys.{name}"),
                    format!("= `{key}`: keys under `tempo/` are the protocol's own; pick another name"),
                ));
            }
            if seen.contains(&key) {
                return Err(Error::config(
                    format!("{prefix}.keys.{name}"),
                    format!("= `{key}` is used for two things: give each key its own name"),
                ));
            }
            seen.push(key);
        }
        Ok(())
    }
}

/// How a camera frame is laid out in the request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageLayout {
    /// `[H, W, 3]` (openpi's LIBERO and DROID examples).
    #[default]
    Hwc,
    /// `[3, H, W]`.
    Chw,
}

/// The element type a camera frame is sent as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageDtype {
    /// uint8 `|u1`, 0..=255 (what openpi policies expect).
    #[default]
    Uint8,
    /// float32 `<f4`, the bytes divided by 255.
    Float32,
}

/// Bounded reconnection: `max_attempts` tries to open the connection, `backoff_ms` apart, doubling up
/// to `max_backoff_ms`. Only a refused or reset connection is retried; a timeout or a refused API
/// key is not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReconnectConfig {
    /// Tries in all, 1..=100.
    pub max_attempts: u32,
    /// Wait before the second try, in ms (at most 60000).
    pub backoff_ms: u64,
    /// Longest wait between tries, in ms (at least `backoff_ms`, at most 60000).
    pub max_backoff_ms: u64,
}

impl Default for ReconnectConfig {
    fn default() -> Self {
        ReconnectConfig { max_attempts: 3, backoff_ms: 500, max_backoff_ms: 4000 }
    }
}

impl ReconnectConfig {
    /// The wait after failed try `attempt` (1-based).
    pub fn backoff(&self, attempt: u32) -> Duration {
        let factor = 1u64 << attempt.saturating_sub(1).min(16);
        Duration::from_millis(self.backoff_ms.saturating_mul(factor).min(self.max_backoff_ms))
    }
}

/// A model served over the openpi websocket protocol (`RemoteWam`).
///
/// ```toml
/// url = "ws://gpu-box:8000"
/// horizon = 50          # when the server's metadata does not say
/// action_dim = 7
/// api_key_env = "OPENPI_API_KEY"
/// [keys]
/// state = "observation/state"
/// image = "observation/image"
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RemoteConfig {
    /// `ws://host:port[/path]` or `wss://...`.
    pub url: String,
    /// The request keys of the observation.
    pub keys: ObservationKeys,
    /// Layout of the camera frame.
    pub image_layout: ImageLayout,
    /// Element type of the camera frame.
    pub image_dtype: ImageDtype,
    /// The response key of the action chunk.
    pub action_key: String,
    /// Actions per chunk, when the server's metadata has no `horizon`; checked against every response.
    pub horizon: Option<usize>,
    /// Values per action, when the metadata has no `action_dim`; checked against every response.
    pub action_dim: Option<usize>,
    /// The model's default execution horizon, when the metadata has no `execution_horizon` (default:
    /// the whole chunk).
    pub execution_horizon: Option<usize>,
    /// Ask for the model's observation features on every call (`tempo/features`), for a monitor
    /// that shares them; only a server of ours answers it.
    pub features: bool,
    /// Name of the environment variable that holds the API key, sent as `Authorization: Api-Key
    /// <key>`; the key itself never goes into a config file.
    pub api_key_env: Option<String>,
    /// Limit, in ms, on opening the connection and, again, on the server's metadata frame.
    pub connect_timeout_ms: u64,
    /// Limit, in ms, on one call, from sending the request to the full response (reconnecting
    /// before a call, after a failed one, is bounded by `connect_timeout_ms` and `reconnect`).
    pub call_timeout_ms: u64,
    /// Reconnection when the server refuses the connection.
    pub reconnect: ReconnectConfig,
}

impl Default for RemoteConfig {
    fn default() -> Self {
        RemoteConfig {
            url: "ws://127.0.0.1:8000".into(),
            keys: ObservationKeys::default(),
            image_layout: ImageLayout::default(),
            image_dtype: ImageDtype::default(),
            action_key: "actions".into(),
            horizon: None,
            action_dim: None,
            execution_horizon: None,
            features: false,
            api_key_env: None,
            connect_timeout_ms: 10_000,
            call_timeout_ms: 30_000,
            reconnect: ReconnectConfig::default(),
        }
    }
}

/// The longest timeout a config may set: one hour.
const MAX_TIMEOUT_MS: u64 = 3_600_000;

fn check_timeout(field: &str, ms: u64) -> Result<()> {
    if ms == 0 || ms > MAX_TIMEOUT_MS {
        return Err(Error::config(field, format!("= {ms}: must be in 1..={MAX_TIMEOUT_MS} ms")));
    }
    Ok(())
}

fn check_env_name(field: &str, name: Option<&String>) -> Result<()> {
    match name {
        Some(n) if n.is_empty() || n.contains('=') || n.contains(char::is_whitespace) => Err(Error::config(
            field,
            format!(
                "= `{n}` is not an environment variable name: name the variable that holds the key, not the key"
            ),
        )),
        _ => Ok(()),
    }
}

impl RemoteConfig {
    /// A config for `url` with every other field at its default.
    pub fn new(url: impl Into<String>) -> Self {
        RemoteConfig { url: url.into(), ..RemoteConfig::default() }
    }

    /// The connect timeout.
    pub fn connect_timeout(&self) -> Duration {
        Duration::from_millis(self.connect_timeout_ms)
    }

    /// The call timeout.
    pub fn call_timeout(&self) -> Duration {
        Duration::from_millis(self.call_timeout_ms)
    }

    /// Checks every field; the error names the field and what to set.
    pub fn validate(&self) -> Result<()> {
        let rest = self.url.strip_prefix("ws://").or_else(|| self.url.strip_prefix("wss://"));
        match rest {
            None => {
                return Err(Error::config(
                    "remote.url",
                    format!("= `{}`: must start with ws:// or wss:// (e.g. ws://127.0.0.1:8000)", self.url),
                ));
            }
            Some(r) if r.is_empty() || r.starts_with('/') || r.starts_with(':') => {
                return Err(Error::config("remote.url", format!("= `{}` names no host", self.url)));
            }
            Some(_) => {}
        }
        self.keys.validate("remote")?;
        if self.action_key.is_empty() {
            return Err(Error::config("remote.action_key", "is empty: name the response key of the actions"));
        }
        for (field, v) in [("remote.horizon", self.horizon), ("remote.action_dim", self.action_dim)] {
            if v == Some(0) {
                return Err(Error::config(
                    field,
                    "= 0: must be >= 1, or left out to take it from the server",
                ));
            }
        }
        if let Some(k) = self.execution_horizon {
            let h = self.horizon.unwrap_or(usize::MAX);
            if k == 0 || k > h {
                return Err(Error::config(
                    "remote.execution_horizon",
                    format!(
                        "= {k}: must be in 1..=horizon ({})",
                        self.horizon.map_or("any".into(), |h| h.to_string())
                    ),
                ));
            }
        }
        check_env_name("remote.api_key_env", self.api_key_env.as_ref())?;
        check_timeout("remote.connect_timeout_ms", self.connect_timeout_ms)?;
        check_timeout("remote.call_timeout_ms", self.call_timeout_ms)?;
        let r = &self.reconnect;
        if !(1..=100).contains(&r.max_attempts) {
            return Err(Error::config(
                "remote.reconnect.max_attempts",
                format!("= {}: must be in 1..=100", r.max_attempts),
            ));
        }
        if r.backoff_ms > 60_000 || r.max_backoff_ms > 60_000 || r.max_backoff_ms < r.backoff_ms {
            return Err(Error::config(
                "remote.reconnect",
                format!(
                    "backoff_ms = {} and max_backoff_ms = {}: need backoff_ms <= max_backoff_ms <= 60000",
                    r.backoff_ms, r.max_backoff_ms
                ),
            ));
        }
        Ok(())
    }
}

/// The policy server ([`serve`](super::serve)): the request keys it reads, the tasks its prompts
/// select, its API key and its limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServerConfig {
    /// The request keys of the observation.
    pub keys: ObservationKeys,
    /// The tasks a request's prompt may name, by instruction; an unknown prompt is an error frame
    /// that lists these. Empty: any prompt is taken as its own task (task id = the prompt).
    pub tasks: Vec<TaskInfo>,
    /// Name of the environment variable holding the API key that clients must send; `None` admits
    /// every client.
    pub api_key_env: Option<String>,
    /// Connections served at once, 1..=1024; a further one gets an error frame and close 1013.
    pub max_connections: usize,
    /// Limit, in ms, on a client's HTTP request head.
    pub handshake_timeout_ms: u64,
    /// How long, in ms, a shutdown waits for calls in flight before it drops them.
    pub shutdown_grace_ms: u64,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            keys: ObservationKeys::default(),
            tasks: Vec::new(),
            api_key_env: None,
            max_connections: 8,
            handshake_timeout_ms: 10_000,
            shutdown_grace_ms: 5_000,
        }
    }
}

impl ServerConfig {
    /// A config serving `tasks`, every other field at its default.
    pub fn new(tasks: Vec<TaskInfo>) -> Self {
        ServerConfig { tasks, ..ServerConfig::default() }
    }

    /// Checks every field; the error names the field and what to set.
    pub fn validate(&self) -> Result<()> {
        self.keys.validate("server")?;
        for (i, t) in self.tasks.iter().enumerate() {
            t.validate()?;
            if self.tasks[..i].iter().any(|o| o.instruction == t.instruction) {
                return Err(Error::config(
                    "server.tasks",
                    format!(
                        "name the instruction `{}` twice: the prompt must select one task",
                        t.instruction
                    ),
                ));
            }
        }
        check_env_name("server.api_key_env", self.api_key_env.as_ref())?;
        if !(1..=1024).contains(&self.max_connections) {
            return Err(Error::config(
                "server.max_connections",
                format!("= {}: must be in 1..=1024", self.max_connections),
            ));
        }
        check_timeout("server.handshake_timeout_ms", self.handshake_timeout_ms)?;
        check_timeout("server.shutdown_grace_ms", self.shutdown_grace_ms)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let c = RemoteConfig::default();
        c.validate().unwrap();
        let back: RemoteConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        ServerConfig::default().validate().unwrap();
        let parsed: RemoteConfig = toml::from_str(
            "url = \"wss://h:1/p\"\nhorizon = 4\n[keys]\nstate = \"observation/state\"\n[reconnect]\nmax_attempts = 1",
        )
        .unwrap();
        parsed.validate().unwrap();
        assert_eq!(
            (parsed.keys.state.as_str(), parsed.keys.prompt.as_str()),
            ("observation/state", "prompt")
        );
    }

    #[test]
    fn unknown_keys_are_refused() {
        assert!(toml::from_str::<RemoteConfig>("urll = \"ws://h\"").is_err());
        assert!(toml::from_str::<ServerConfig>("[keys]\nstat = \"s\"").is_err());
    }

    #[test]
    fn validation_names_the_field_and_the_fix() {
        let cases: [(RemoteConfig, &str); 7] = [
            (RemoteConfig::new("http://h:1"), "must start with ws:// or wss://"),
            (RemoteConfig::new("ws://"), "names no host"),
            (RemoteConfig { horizon: Some(0), ..RemoteConfig::default() }, "remote.horizon"),
            (
                RemoteConfig { horizon: Some(4), execution_horizon: Some(5), ..RemoteConfig::default() },
                "1..=horizon (4)",
            ),
            (RemoteConfig { call_timeout_ms: 0, ..RemoteConfig::default() }, "remote.call_timeout_ms"),
            (RemoteConfig { api_key_env: Some("sk 123".into()), ..RemoteConfig::default() }, "not the key"),
            (
                RemoteConfig {
                    reconnect: ReconnectConfig { max_attempts: 0, ..ReconnectConfig::default() },
                    ..RemoteConfig::default()
                },
                "max_attempts",
            ),
        ];
        for (c, says) in cases {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        let keys = ObservationKeys { image: "state".into(), ..ObservationKeys::default() };
        let e = RemoteConfig { keys, ..RemoteConfig::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("used for two things"), "{e}");
        let t = TaskInfo::new("a", "do it", "clean", 10.0);
        let e = ServerConfig::new(vec![t.clone(), t]).validate().unwrap_err().to_string();
        assert!(e.contains("twice"), "{e}");
    }

    #[test]
    fn backoff_doubles_up_to_its_cap() {
        let r = ReconnectConfig { max_attempts: 5, backoff_ms: 100, max_backoff_ms: 350 };
        let waits: Vec<u128> = (1..=4).map(|a| r.backoff(a).as_millis()).collect();
        assert_eq!(waits, vec![100, 200, 350, 350]);
    }
}
