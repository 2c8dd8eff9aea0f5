//! A whole frame on this machine: tiles rendered in parallel on a rayon pool, stitched into one
//! film. Used by `hemifarm render` and as the benchmark's baseline.

use crate::film::Film;
use crate::scene::Scene;
use crate::settings::RenderSettings;
use crate::stats::RenderStats;
use crate::integrator::TileOutput;
use crate::rect::{Rect, plan_tiles};
use crate::tile::{channel_names, render_tile};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct FrameOptions {
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// Tile edge in pixels.
    pub tile_size: u32,
    /// Render tiles in reverse order (tests use it to prove order does not matter).
    pub reverse_order: bool,
}

impl Default for FrameOptions {
    fn default() -> Self {
        Self { threads: 0, tile_size: 32, reverse_order: false }
    }
}

pub struct Frame {
    pub film: Film,
    pub stats: RenderStats,
    pub seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("invalid settings: {0}")]
    Settings(String),
    #[error("cannot start the render threads: {0}")]
    Pool(String),
}

/// Renders the frame; `progress(done, total)` is called after each tile.
pub fn render_frame(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Frame, RenderError> {
    settings.validate().map_err(RenderError::Settings)?;
    let (width, height) = settings.resolve_size(scene);
    let start = Instant::now();
    let mut tiles = plan_tiles(width, height, opts.tile_size);
    if opts.reverse_order {
        tiles.reverse();
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.threads).build().map_err(|e| RenderError::Pool(e.to_string()))?;
    let done = AtomicUsize::new(0);
    let total = tiles.len();
    let outputs: Vec<TileOutput> = pool.install(|| {
        tiles
            .par_iter()
            .map(|&rect| {
                let out = render_tile(scene, settings, rect);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                out
            })
            .collect()
    });
    let mut film = Film::new(Rect { x: 0, y: 0, w: width, h: height }, &channel_names(settings.method));
    let mut stats = RenderStats::default();
    for out in &outputs {
        film.blit(&out.film);
        stats.add(&out.stats);
    }
    Ok(Frame { film, stats, seconds: start.elapsed().as_secs_f64() })
}
