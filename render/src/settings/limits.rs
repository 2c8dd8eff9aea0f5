//! Hard limits that keep a single request from exhausting a machine (the coordinator may set
//! tighter ones with its flags). Every check of a setting's range uses these.

/// Cache points a tile keeps under `--reuse control` when `--cache-capacity` is not given
/// (docs/HEMICACHE.md, "Control-variate reuse": the sweep that chose it).
pub const CONTROL_CACHE_CAPACITY: u32 = 128;
pub const MAX_DIMENSION: u32 = 16_384;
pub const MAX_SPP: u32 = 65_536;
pub const MAX_DEPTH: u32 = 1024;
pub const MAX_CELLS_Z: u32 = 1024;
pub const MAX_CELLS_PHI: u32 = 4096;
pub const MAX_CELLS: u32 = 1 << 20;
pub const MAX_CACHE_CAPACITY: u32 = 1 << 22;
pub const MAX_SHADOW_RAYS: u32 = 4096;
pub const MAX_CELL_PATHS: u32 = 1024;
pub const MAX_INTERLEAVE: u32 = 16;
pub const MAX_REFINE_EVERY: u32 = 1 << 20;
pub const MAX_PASSES: u32 = 65_536;
/// A probe per pixel of the largest frame is the most there can be.
pub const MAX_BIAS_PROBES: u32 = MAX_DIMENSION * MAX_DIMENSION;
/// A tile's edge in pixels: `hemifarm render --tile`, a job's `tile_size`. The hemicache's
/// image depends on it (its cache lives for one tile), so the default is one number.
pub const MIN_TILE_SIZE: u32 = 1;
pub const MAX_TILE_SIZE: u32 = 4096;
pub const DEFAULT_TILE_SIZE: u32 = 32;
/// The highest frame number accepted (about 11.5 hours at 24 fps).
pub const MAX_FRAME: u32 = 1_000_000;
/// The most frames one tile's caches are carried across (`temporal_chunk`): a farm worker that
/// holds no state renders up to this many frames of a tile for one.
pub const MAX_TEMPORAL_CHUNK: u32 = 32;
/// The highest frame rate accepted (anything above is a typo, not a film).
pub const MAX_FPS: f32 = 1000.0;

/// The one check of a frame rate, wherever it comes from (the settings, a scene's
/// `extras.fps`, the rate a frame is built at).
pub fn check_fps(fps: f32) -> Result<f32, String> {
    if fps.is_finite() && fps > 0.0 && fps <= MAX_FPS { Ok(fps) } else { Err(format!("fps {fps} must be within (0, {MAX_FPS}]")) }
}
