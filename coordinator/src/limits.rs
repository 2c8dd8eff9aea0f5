//! Every limit a request is checked against, in one place: the renderer's own (resolution,
//! samples, depth, cache sizes, tile size, frames; re-exported from
//! `hemifarm_render::settings::limits`, and the scene's triangle cap) and the farm's
//! (priority, upload size, frame size). The HTTP API, the CLI's flag defaults and the farm's
//! [`crate::farm::Limits`] all read them from here.

pub use hemifarm_render::settings::limits::*;
use std::ops::RangeInclusive;

/// A job's priority: higher first; within a priority owners share the farm (`scheduler::fairshare`).
pub const MIN_PRIORITY: i64 = -1000;
pub const MAX_PRIORITY: i64 = 1000;
/// A submission's `priority` and the body of `POST /v1/jobs/{id}/priority`.
pub const PRIORITY_RANGE: RangeInclusive<i64> = MIN_PRIORITY..=MAX_PRIORITY;
/// A job's `tile_size` and `hemifarm render --tile` (default [`DEFAULT_TILE_SIZE`]).
pub const TILE_SIZE_RANGE: RangeInclusive<u32> = MIN_TILE_SIZE..=MAX_TILE_SIZE;
/// The default of `hemifarm serve --max-upload-mb`: the largest scene upload, MiB.
pub const DEFAULT_MAX_UPLOAD_MB: usize = 256;
/// The default of `--max-pixels`: the largest frame, pixels.
pub const DEFAULT_MAX_PIXELS: u64 = 8192 * 8192;
/// The default of `--max-spp` (the renderer's own ceiling).
pub const DEFAULT_MAX_SPP: u32 = MAX_SPP;
/// The most triangles a submitted scene may have: the renderer's scene default.
pub const DEFAULT_MAX_TRIANGLES: usize = hemifarm_render::scene::DEFAULT_MAX_TRIANGLES as usize;
/// The defaults of `hemifarm serve --body-timeout` (seconds), `--uploads-per-client`,
/// `--upload-rate` (a minute) and `--upload-burst`: `http::limits::HttpLimits::default`.
pub const DEFAULT_BODY_TIMEOUT_SECS: f64 = 30.0;
pub const DEFAULT_UPLOADS_PER_CLIENT: u32 = 16;
pub const DEFAULT_UPLOAD_RATE: u32 = 600;
pub const DEFAULT_UPLOAD_BURST: u32 = 100;
