//! The hemifarm coordinator, as a library; `src/main.rs` is the thin `hemifarm` binary.
//!
//! # Layout
//! - [`access`]: who may use the API: named tokens with roles (stored hashed), the farm token.
//! - [`cli`]: one file per subcommand (`render`, `compare`, `serve`, `submit`, `status`,
//!   `certs`, `token`, and `control`'s `pause`/`resume`/`requeue`/`drain`/`undrain`) and the
//!   HTTP [`cli::client`] they use.
//! - [`http`]: the axum router, the jobs API, ops routes (metrics, events, priority), the
//!   dashboard's embedded assets, the OpenAPI document, the one `ApiError` mapping.
//! - [`grpc`]: the worker-facing `Coordinator` service (sessions, scene download).
//! - [`scheduler`]: who renders which tile: dispatch by priority, leases, fencing, failure policy.
//! - [`lease`]: lease timing.
//! - [`limits`]: every limit a request is checked against.
//! - [`store`]: SQLite (jobs, tiles, attempts) and the data dir's files; durable before acked.
//! - [`stitch`]: finished tiles → the frame's film, EXR and preview.
//! - [`waves`]: the next pass of a `target_error`/`time_limit` job's frames, by the renderer's rule.
//! - [`denoise`]: a `denoise` job's stitched frame through OIDN; the submission check.
//! - [`job`]: a job's run-time state and its status view.
//! - [`metrics`]: the farm's Prometheus counters.
//! - [`tls`]: rustls configs for both ports and the TLS accept step (plain text refused).
//! - [`farm`]: all of it opened from a data dir, the value every handler shares.
//! - [`bench`]: `hemifarm bench` (speed against accuracy, peers, sweeps) and `bench-farm`.
//!
//! Not here: the renderer (crate `hemifarm-render`) and the worker session (`hemifarm-worker`),
//! which the embedded default runs in-process.

pub mod access;
pub mod bench;
pub mod cli;
pub mod denoise;
pub mod farm;
pub mod grpc;
pub mod http;
pub mod job;
pub mod lease;
pub mod limits;
pub mod metrics;
pub mod scheduler;
pub mod stitch;
pub mod store;
pub mod tls;
pub mod waves;
