//! `tempo serve`: a model folder of the zoo (or any folder with a model card) served over the openpi
//! websocket protocol on any runtime compiled in, so an unmodified openpi client, or `tempo eval
//! --backbone ws://...`, calls it.
//!
//! Every connection gets its own instance of the model (loaded when it connects, off the event
//! loop); a request's `prompt` selects the task among the instructions the card knows, and an
//! unknown one is an error frame that lists them.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tempo_adapters::remote::{ModelFactory, PolicyServer, ServeSummary, ServerConfig};
use tempo_backends::{ModelCard, Runtime, RuntimeOptions};
use tempo_core::{
    BoxModel, ChunkOutput, Error, InferRequest, ModelSpec, Result, ResultExt, TaskInfo, WorldActionModel,
};

/// What to serve, and how.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The model folder (its `card.json`).
    pub model: PathBuf,
    /// The runtime its graphs run on.
    pub runtime: Runtime,
    /// Intra-op threads of each connection's model instance.
    pub intra_threads: usize,
    /// `host:port` to listen on (port 0 picks a free one).
    pub addr: String,
    /// Request keys, API key, connection limit (its `tasks` are filled from the card).
    pub server: ServerConfig,
    /// The least time every call takes (ms): a slower model's latency simulated by waiting after
    /// the inference, for `tempo bench overlap --backbone ws://...`. 0: none.
    pub delay_ms: f64,
}

/// A model whose every call takes at least `delay`.
struct Delayed {
    inner: BoxModel,
    delay: Duration,
}

impl WorldActionModel for Delayed {
    fn spec(&self) -> &ModelSpec {
        self.inner.spec()
    }
    fn infer(&mut self, req: &InferRequest<'_>) -> Result<ChunkOutput> {
        let start = Instant::now();
        let out = self.inner.infer(req);
        if let Some(left) = self.delay.checked_sub(start.elapsed()) {
            std::thread::sleep(left);
        }
        out
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
}

/// The tasks a card's instructions select: TempoBench's task of each instruction (its id and
/// `T_bar`), or the instruction itself as the task id where TempoBench has none.
fn tasks_of(card: &ModelCard) -> Vec<TaskInfo> {
    card.instructions
        .iter()
        .map(|instruction| {
            #[cfg(feature = "mujoco")]
            if let Some(def) = tempo_adapters::suite::all().iter().find(|t| t.instruction == instruction) {
                return TaskInfo::new(def.id, def.instruction, "served", def.t_bar);
            }
            TaskInfo::new(instruction.clone(), instruction.clone(), "served", 1.0)
        })
        .collect()
}

/// A bound server for `opts` (the model loads once here, to check it, and again per connection).
pub fn bind(opts: &ServeOptions) -> Result<(PolicyServer, ModelCard)> {
    opts.runtime.ensure_compiled_in()?;
    let card = ModelCard::load(&opts.model)
        .context_with(|| format!("tempo serve: no model in {}", opts.model.display()))?;
    let rt = RuntimeOptions { threads: opts.intra_threads };
    tempo_adapters::zoo::open(card.clone(), opts.runtime, rt)
        .context_with(|| format!("cannot load the model in {} on {}", opts.model.display(), opts.runtime))?;
    let mut cfg = opts.server.clone();
    cfg.tasks = tasks_of(&card);
    if !(opts.delay_ms.is_finite() && opts.delay_ms >= 0.0) {
        return Err(Error::config(
            "delay_ms",
            format!("= {}: must be a number of ms, 0 or more", opts.delay_ms),
        ));
    }
    let (for_factory, runtime) = (card.clone(), opts.runtime);
    let delay = Duration::from_secs_f64(opts.delay_ms / 1e3);
    let factory: ModelFactory = Arc::new(move || {
        let inner = tempo_adapters::zoo::open(for_factory.clone(), runtime, rt)?;
        Ok(if delay.is_zero() { inner } else { Box::new(Delayed { inner, delay }) as BoxModel })
    });
    let server = PolicyServer::bind(opts.addr.as_str(), factory, cfg)
        .context_with(|| format!("tempo serve: cannot listen on {}", opts.addr))?;
    Ok((server, card))
}

/// Serves until SIGINT or SIGTERM; prints `listening on ws://ADDR` (flushed, for scripts that wait
/// for it) once the socket is bound.
pub fn run(opts: &ServeOptions) -> Result<ServeSummary> {
    let (server, card) = bind(opts)?;
    let addr = server.local_addr()?;
    println!(
        "tempo serve: listening on ws://{addr} ({} on {}, horizon {}, action dim {}, {} tasks); Ctrl-C stops it",
        card.name,
        opts.runtime,
        card.horizon,
        card.action_dim,
        card.instructions.len()
    );
    std::io::Write::flush(&mut std::io::stdout())
        .map_err(|e| Error::io("cannot write", Path::new("<stdout>"), e))?;
    server.run(tempo_adapters::remote::shutdown_signal())
}
