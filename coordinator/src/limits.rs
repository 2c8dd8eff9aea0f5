//! Every limit a request is checked against, in one place: the renderer's own (resolution,
//! samples, depth, cache sizes; re-exported from `hemifarm_render::settings::limits`) and the
//! farm's (priority, tile size, upload size, frame size, triangles). The HTTP API, the CLI's
//! flag defaults and the farm's [`crate::farm::Limits`] all read them from here.

pub use hemifarm_render::settings::limits::*;

/// A job's priority: higher first, FIFO within a priority.
pub const MIN_PRIORITY: i64 = -1000;
pub const MAX_PRIORITY: i64 = 1000;
/// A job's tile edge, pixels (default [`DEFAULT_TILE_SIZE`]).
pub const MIN_TILE_SIZE: u32 = 1;
pub const MAX_TILE_SIZE: u32 = 4096;
pub const DEFAULT_TILE_SIZE: u32 = 32;
/// The default of `hemifarm serve --max-upload-mb`: the largest scene upload, MiB.
pub const DEFAULT_MAX_UPLOAD_MB: usize = 256;
/// The default of `--max-pixels`: the largest frame, pixels.
pub const DEFAULT_MAX_PIXELS: u64 = 8192 * 8192;
/// The default of `--max-spp` (the renderer's own ceiling).
pub const DEFAULT_MAX_SPP: u32 = MAX_SPP;
/// The most triangles a submitted scene may have.
pub const DEFAULT_MAX_TRIANGLES: usize = 20_000_000;

/// Whether `p` is a valid priority.
pub fn priority_ok(p: i64) -> bool {
    (MIN_PRIORITY..=MAX_PRIORITY).contains(&p)
}

/// Whether `t` is a valid tile size.
pub fn tile_size_ok(t: u64) -> bool {
    (MIN_TILE_SIZE as u64..=MAX_TILE_SIZE as u64).contains(&t)
}
