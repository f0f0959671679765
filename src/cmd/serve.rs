//! `tempo serve`: a model over the openpi websocket protocol.

use std::path::PathBuf;

use anyhow::Context;
use tempo_adapters::remote::{ObservationKeys, ServerConfig};
use tempowam::eval::EvalConfig;
use tempowam::serve::{self, ServeOptions};

use super::args::RuntimeName;

/// Serves a model folder over the openpi websocket protocol until SIGINT / SIGTERM, so that any
/// openpi client (or `tempo eval --backbone ws://HOST:PORT`) calls it.
#[derive(clap::Args)]
pub struct Serve {
    /// The model: `fastwam` or `motus` (the shipped zoo) or a folder with a model card.
    #[arg(long, default_value = "fastwam")]
    model: String,
    /// The runtime its graphs run on.
    #[arg(long, value_enum, default_value_t = RuntimeName::Ort)]
    runtime: RuntimeName,
    /// Address to listen on (127.0.0.1: this machine only; 0.0.0.0: every interface).
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// Port (0 picks a free one, printed on the first line).
    #[arg(long, default_value_t = 8000)]
    port: u16,
    /// Environment variable that holds the API key clients must send (`Authorization: Api-Key
    /// <key>`); without it every client is admitted.
    #[arg(long)]
    api_key_env: Option<String>,
    /// Connections served at once; a further one is refused with an error frame.
    #[arg(long, default_value_t = ServerConfig::default().max_connections)]
    max_connections: usize,
    /// Intra-op threads of each connection's model instance.
    #[arg(long, default_value_t = 1)]
    intra_threads: usize,
    /// The least time every call takes (ms): a slower model's latency simulated by waiting after
    /// the inference (for `tempo bench overlap --backbone ws://...`).
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Request key of the state (float32 [S]).
    #[arg(long, default_value_t = ObservationKeys::default().state)]
    state_key: String,
    /// Request key of the instruction.
    #[arg(long, default_value_t = ObservationKeys::default().prompt)]
    prompt_key: String,
    /// Request key of the camera frame (uint8, [H, W, 3] or [3, H, W]).
    #[arg(long, default_value_t = ObservationKeys::default().image)]
    image_key: String,
}

impl Serve {
    /// Serves until a signal stops it; prints what it served.
    pub fn run(self) -> anyhow::Result<()> {
        let model = EvalConfig::default()
            .models
            .get(&self.model)
            .cloned()
            .unwrap_or_else(|| PathBuf::from(&self.model));
        let server = ServerConfig {
            keys: ObservationKeys {
                state: self.state_key,
                prompt: self.prompt_key,
                image: self.image_key,
                images: None,
            },
            api_key_env: self.api_key_env,
            max_connections: self.max_connections,
            ..ServerConfig::default()
        };
        let opts = ServeOptions {
            model,
            runtime: self.runtime.into(),
            intra_threads: self.intra_threads,
            addr: format!("{}:{}", self.host, self.port),
            server,
            delay_ms: self.delay_ms,
        };
        let summary = serve::run(&opts).context("tempo serve failed")?;
        println!("tempo serve: stopped after {} connections, {} calls", summary.connections, summary.calls);
        Ok(())
    }
}
