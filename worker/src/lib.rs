//! A hemifarm render node, as a library; `src/main.rs` is the `hemifarm-worker` binary and the
//! coordinator's embedded default runs the same [`service`] in-process.
//!
//! # Layout
//! - [`service`]: dial the coordinator, hold the `Work` stream, scene cache by content hash,
//!   render assigned tiles with [`hemifarm_render::render_tile`], resend unacknowledged results.
//! - [`link`]: what the session runs over: gRPC, or [`inproc`], the in-process channel of the
//!   embedded default (the same messages, never encoded).
//! - [`shared_scenes`]: scenes the coordinator of the same process loaded, taken instead of
//!   fetched and loaded again (the embedded default).
//! - [`scene_fetch`]: a scene's bytes from the coordinator, streamed in chunks, sha256-checked.
//! - [`connect`]: the coordinator's endpoint, with TLS (private CA, client certificate) for
//!   an `https://` URL.
//! - [`health`]: the `/healthz` and `/readyz` endpoint for orchestrators (`--health-listen`).
//! - [`tile_carry`]: hemicache tile states kept for the next frame of a `temporal_chunk`.
//! - [`logging`]: `--log-format text|json`, shared with `hemifarm serve`.
//! - [`tags`]: the form of a worker's `--tag`s (and of a job's `requires`).
//!
//! Not here: the renderer (crate `hemifarm-render`), scheduling and storage (the coordinator).

pub mod connect;
pub mod health;
pub mod inproc;
pub mod link;
pub mod logging;
pub mod scene_fetch;
pub mod service;
pub mod shared_scenes;
pub mod tags;
pub mod tile_carry;
