//! The hemifarm coordinator, as a library; `src/main.rs` is the thin `hemifarm` binary.
//!
//! # Layout
//! - [`access`]: who may use the API: named tokens with roles (stored hashed), the farm token.
//! - [`cli`]: one file per subcommand (`render`, `compare`, `serve`, `submit`, `status`,
//!   `certs`, `token`, and `control`'s `pause`/`resume`/`requeue`/`drain`/`undrain`), the HTTP
//!   [`cli::client`] they use, and [`cli::external`], which runs `bench`/`bench-farm` as the
//!   `hemifarm-bench` binary (crate `hemifarm-bench`).
//! - [`http`]: the axum router, the jobs API, ops routes (metrics, events, priority), the
//!   dashboard's embedded assets, the OpenAPI document, the one `ApiError` mapping.
//! - [`grpc`]: the worker-facing `Coordinator` service (sessions, scene download).
//! - [`work_session`]: one worker's `Work` session, over gRPC or in-process: admission, the
//!   hello, every message to the scheduler.
//! - [`inproc`]: the embedded worker slots' calls over the in-process channel (no gRPC).
//! - [`inflight`]: the farm-wide budget of worker message bytes in flight (backpressure).
//! - [`upload`]: a tile result's pixels arriving in chunks, reserved, checked and reassembled.
//! - [`scheduler`]: who renders which tile: dispatch by priority, leases, fencing, failure policy.
//! - [`lease`]: lease timing.
//! - [`credentials`]: the API token and the worker credentials, apart; who a worker is.
//! - [`logsafe`]: untrusted strings escaped and cut in logs; repeated lines throttled.
//! - [`limits`]: every limit a request is checked against.
//! - [`store`]: SQLite (jobs, tiles, attempts) and the data dir's files; durable before acked.
//! - [`stitch`]: finished tiles → the frame's film, EXR and preview.
//! - [`waves`]: the next pass of a `target_error`/`time_limit` job's frames, by the renderer's rule.
//! - [`denoise`]: a `denoise` job's stitched frame through OIDN; the submission check.
//! - [`job`]: a job's run-time state and its status view.
//! - [`metrics`]: the farm's Prometheus counters.
//! - [`retention`]: finished jobs deleted by age (`DELETE /v1/jobs?before=`, `serve --keep-days`).
//! - [`tls`]: rustls configs for both ports and the TLS accept step (plain text refused).
//! - [`webhooks`]: a signed POST on every job state change (`notify_url`, `serve --webhook`).
//! - [`farm`]: all of it opened from a data dir, the value every handler shares.
//!
//! Not here: the renderer (crate `hemifarm-render`), the worker session (`hemifarm-worker`),
//! which the embedded default runs in-process, and the benchmarks (`hemifarm-bench`).

pub mod access;
pub mod cli;
pub mod credentials;
pub mod denoise;
pub mod farm;
pub mod grpc;
pub mod http;
pub mod inflight;
pub mod inproc;
pub mod job;
pub mod lease;
pub mod limits;
pub mod logsafe;
pub mod metrics;
pub mod retention;
pub mod scheduler;
pub mod stitch;
pub mod store;
pub mod tls;
pub mod upload;
pub mod waves;
pub mod webhooks;
pub mod work_session;
