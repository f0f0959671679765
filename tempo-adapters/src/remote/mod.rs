//! Remote WAMs over the openpi websocket protocol (feature `remote`): the [`RemoteWam`] client and a
//! policy server library ([`serve`], [`PolicyServer`]).
//!
//! The wire format is openpi's, to the byte: a metadata frame first, then strict lock-step binary
//! frames of msgpack maps whose arrays are msgpack-numpy maps with bin keys ([`codec`]); errors are
//! a text frame (the traceback) and close 1011. An unmodified openpi server serves a [`RemoteWam`],
//! and an unmodified openpi client calls our server.
//!
//! ## Quick start
//! ```no_run
//! use std::sync::Arc;
//! use tempo_adapters::remote::{PolicyServer, RemoteConfig, RemoteWam, ServerConfig};
//! use tempo_core::{BoxModel, ModelSpec, TaskInfo, WorldActionModel};
//! # struct Toy(ModelSpec);
//! # impl WorldActionModel for Toy {
//! #     fn spec(&self) -> &ModelSpec { &self.0 }
//! #     fn infer(&mut self, _: &tempo_core::InferRequest<'_>) -> tempo_core::Result<tempo_core::ChunkOutput> {
//! #         Ok(tempo_core::ChunkOutput::new(tempo_core::ActionChunk::new(vec![0.0; 16], 8, 2)?))
//! #     }
//! # }
//! // Serve a model: one per connection, from a factory; prompts select tasks.
//! let tasks = vec![TaskInfo::new("reach", "reach the cube", "clean", 40.0)];
//! let factory = Arc::new(|| Ok(Box::new(Toy(ModelSpec::new("toy", 2, 8, 6))) as BoxModel));
//! let server = PolicyServer::bind("127.0.0.1:8000", factory, ServerConfig::new(tasks))?.spawn()?;
//! // Call it (or any openpi server: then give `horizon` and `action_dim` in the config).
//! let model = RemoteWam::connect(&RemoteConfig::new(server.url()))?;
//! assert_eq!(model.spec().horizon, 8);
//! # Ok::<(), tempo_core::Error>(())
//! ```
//!
//! ## Request keys
//! The observation goes under configurable keys ([`ObservationKeys`]): `state` (float32 `[S]`),
//! `prompt` (the instruction) and, when the observation has a frame, `image` (uint8 `[H, W, 3]` or
//! `[3, H, W]`), optionally inside a nested `images` map. Our own keys, which openpi servers ignore,
//! make every scheme and an exact replay work remotely:
//!
//! | key | type | when sent | what our server does with it |
//! |---|---|---|---|
//! | `tempo/seed` | u64 | every call | seeds the model's noise with the executor's call seed, so a remote run equals a local one |
//! | `tempo/step` | int | every call | `Observation::step` |
//! | `tempo/num_samples` | int | above 1 (AAC) | returns the extra samples as `samples` f32 `[N-1, H, D]` |
//! | `tempo/attention` | bool | when true (Auto-Horizon) | returns `attention` f32 `[H, H]` |
//! | `tempo/features` | bool | when `features = true` (a monitor sharing the model's features) | returns `features` f32 `[F]` |
//! | `tempo/reset` | bool | on the first call after `reset()` (a new episode) | calls the model's `reset` first |
//! | `tempo/prefix` | f32 `[d, D]` | when the request commits actions (`InferRequest::prefix`, the overlapped mode's inpainting) and the metadata says `inpainting` | passes them to the model, whose chunk starts with them |
//!
//! ## Response keys
//! `actions` f32 `[H, D]` (any float dtype is read), the optional keys above, `server_timing`
//! `{infer_ms, prev_total_ms}` and `policy_timing` `{infer_ms}`, which land in
//! [`tempo_core::CallTiming`] on the chunk's record. Unknown keys are ignored.
//!
//! ## Metadata
//! Our server sends `name`, `horizon`, `action_dim`, `execution_horizon`, `max_samples`,
//! `attention`, `feature_dim` and, for a model that honours committed actions, `inpainting: true`,
//! so our client needs no sizes in its config; an openpi server's
//! empty map works too when [`RemoteConfig`] gives `horizon` and `action_dim`.

mod client;
pub mod codec;
mod config;
mod connection;
mod http;
mod request;
mod response;
mod server;
mod session;
mod worker;

pub use client::RemoteWam;
pub use config::{ImageDtype, ImageLayout, ObservationKeys, ReconnectConfig, RemoteConfig, ServerConfig};
pub use request::{
    DecodedRequest, KEY_ATTENTION, KEY_FEATURES, KEY_NUM_SAMPLES, KEY_RESET, KEY_SEED, KEY_STEP,
    RequestEncoder, decode_request,
};
pub use response::{ResponseError, ServerMetadata, ServerTiming, decode_response, encode_response};
pub use server::{
    ConnectionLog, ModelFactory, PolicyServer, ServeSummary, ServerHandle, serve, shutdown_signal,
};
