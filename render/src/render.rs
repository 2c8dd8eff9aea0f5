//! A whole frame on this machine: tiles rendered in parallel on a rayon pool, stitched into one
//! film, for one pass or progressively over many ([`crate::passes`]). Used by `hemifarm render`
//! and as the benchmark's baseline.

use crate::film::Film;
use crate::integrator::TileOutput;
use crate::integrator::hemicache::temporal::{self, FrameCarry, Motion};
use crate::passes::{BIAS_CHANNELS, PassAccumulator, PassRule, plan_pass_tiles, render_tile_pass};
use crate::rect::Rect;
use crate::scene::{FrameTime, Scene, SceneError};
use crate::settings::RenderSettings;
use crate::stats::RenderStats;
use crate::tile::channel_names;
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
        Self { threads: 0, tile_size: crate::settings::limits::DEFAULT_TILE_SIZE, reverse_order: false }
    }
}

pub struct Frame {
    pub film: Film,
    pub stats: RenderStats,
    pub seconds: f64,
    /// Passes rendered (the most any pixel got, with adaptive passes).
    pub passes: u32,
    /// Estimated relMSE of the mean over the passes (None for a single pass), bias included.
    pub estimated_relmse: Option<f64>,
    /// Its bias term (None without bias probes: a single pass, the path tracer).
    pub estimated_bias: Option<f64>,
    /// What the caller should tell the user about how the frame was rendered: today a
    /// `time_limit` below the frame's minimum ([`PassRule::below_minimum`]).
    pub warning: Option<String>,
}

impl Frame {
    /// A frame of one pass, rendered in `seconds`: no passes' estimate, no warning.
    pub fn one_pass(film: Film, stats: RenderStats, seconds: f64) -> Frame {
        Frame { film, stats, seconds, passes: 1, estimated_relmse: None, estimated_bias: None, warning: None }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("invalid settings: {0}")]
    Settings(String),
    #[error("cannot start the render threads: {0}")]
    Pool(String),
    #[error("cannot pose frame {0} of the chunk: {1}")]
    Pose(u32, String),
    #[error(transparent)]
    Exr(#[from] crate::film::FilmError),
}

/// Renders the frame; `progress(done, total)` is called after each tile (counted within the
/// pass under way).
///
/// One pass (the default) is the frame as it always was. With `settings.passes` > 1,
/// `target_error` or `time_limit`, passes are rendered one after another ([`crate::passes`])
/// and the film is their mean with `variance` and `passes` channels; which passes, and which
/// tiles of each, is [`PassRule`]'s decision (the farm applies the same rule). The time limit
/// counts from the start of this call and is the only input that is not deterministic.
pub fn render_frame(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Frame, RenderError> {
    settings.validate().map_err(RenderError::Settings)?;
    if temporal::carries(settings) {
        // A carried frame is its chunk's earlier frames rendered first (posed from this one).
        return frame_carried(scene, settings, opts, &mut FrameCarry::default(), &|at| repose(scene, at), progress);
    }
    let start = Instant::now();
    let rule = PassRule::new(settings);
    if !rule.progressive() {
        let (film, stats) = render_pass_tiles(scene, settings, opts, 0, progress)?;
        // One pass has no bias term (and takes no probes): its film is what it always was.
        let film = film.without(&BIAS_CHANNELS);
        return Ok(Frame::one_pass(film, stats, start.elapsed().as_secs_f64()));
    }
    let (width, height) = settings.resolve_size(scene);
    let mut acc = PassAccumulator::new(Rect { x: 0, y: 0, w: width, h: height }, &channel_names(settings.method));
    let mut stats = RenderStats::default();
    let mut pass = 0;
    let mut warning = None;
    while let Some(selected) = rule.next_pass(&acc, width, height, opts.tile_size, pass, start.elapsed().as_secs_f64()) {
        let mut tiles: Vec<Rect> = selected.into_iter().map(|(_, r)| r).collect();
        if opts.reverse_order {
            tiles.reverse();
        }
        // The tiles of one pass are disjoint, so the order they are added in does not matter;
        // a time-limited frame's passes differ in samples and weigh by them.
        let weight = rule.pass_weight(pass);
        for out in &render_tiles(scene, settings, opts, pass, &tiles, progress)? {
            acc.add_weighted(&out.film, weight);
            stats.add(&out.stats);
        }
        if pass == 0 {
            warning = rule.below_minimum(start.elapsed().as_secs_f64(), width as u64 * height as u64);
        }
        pass += 1;
    }
    Ok(Frame {
        film: acc.film(),
        stats,
        seconds: start.elapsed().as_secs_f64(),
        passes: pass,
        estimated_relmse: acc.estimated_relmse(),
        estimated_bias: acc.estimated_bias(),
        warning,
    })
}

/// Every tile of pass `pass`'s grid, in the order given by `opts`.
fn pass_tiles(width: u32, height: u32, opts: &FrameOptions, pass: u32) -> Vec<Rect> {
    let mut tiles = plan_pass_tiles(width, height, opts.tile_size, pass);
    if opts.reverse_order {
        tiles.reverse();
    }
    tiles
}

fn render_tiles(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    pass: u32,
    tiles: &[Rect],
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<TileOutput>, RenderError> {
    in_pool(opts, tiles.to_vec(), progress, |rect| render_tile_pass(scene, settings, rect, pass))
}

/// `render(item)` for every item on the frame's thread pool, in the items' order.
fn in_pool<T: Send, R: Send>(
    opts: &FrameOptions,
    items: Vec<T>,
    progress: &(dyn Fn(usize, usize) + Sync),
    render: impl Fn(T) -> R + Sync,
) -> Result<Vec<R>, RenderError> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.threads).build().map_err(|e| RenderError::Pool(e.to_string()))?;
    let done = AtomicUsize::new(0);
    let total = items.len();
    Ok(pool.install(|| {
        items
            .into_par_iter()
            .map(|item| {
                let out = render(item);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                out
            })
            .collect()
    }))
}

/// `scene` posed at frame `frame` of `at`'s timing.
pub fn repose(scene: &Scene, at: FrameTime) -> Result<Scene, SceneError> {
    scene.repose(at).unwrap_or_else(|| Err(SceneError::Frame(format!("the scene cannot pose frame {:?}", at.frame))))
}

/// One frame of a `temporal_chunk` chunk (one pass, the hemicache): each tile starts from
/// `carry`'s state of it after the frame before ([`temporal`]) and leaves its own there. When
/// `carry` does not end at the frame before (the first frame rendered, a list that skips
/// frames), the chunk's earlier frames are rendered first, each scene from `pose(frame time)`,
/// their images dropped: so the frame is the same whichever frames were rendered before it,
/// bit for bit what a farm worker renders for each tile ([`temporal::render_tile_chunk`]).
pub fn render_frame_carried(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    carry: &mut FrameCarry,
    pose: &dyn Fn(FrameTime) -> Result<Scene, SceneError>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Frame, RenderError> {
    settings.validate().map_err(RenderError::Settings)?;
    frame_carried(scene, settings, opts, carry, pose, progress)
}

/// [`render_frame_carried`] with `settings` validated already.
fn frame_carried(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    carry: &mut FrameCarry,
    pose: &dyn Fn(FrameTime) -> Result<Scene, SceneError>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Frame, RenderError> {
    let start = Instant::now();
    let earlier = temporal::earlier_frames(settings);
    if earlier.is_empty() || carry.frame() != Some(earlier.end - 1) {
        *carry = FrameCarry::default();
        for g in earlier {
            let at = RenderSettings { frame: Some(g), ..settings.clone() };
            let posed = pose(FrameTime::from_settings(&at)).map_err(|e| RenderError::Pose(g, e.to_string()))?;
            carry_frame(&posed, &at, opts, carry, &|_, _| {})?;
        }
    }
    let outputs = carry_frame(scene, settings, opts, carry, progress)?;
    let (film, stats) = stitch(scene, settings, &outputs);
    let film = film.without(&BIAS_CHANNELS);
    Ok(Frame::one_pass(film, stats, start.elapsed().as_secs_f64()))
}

/// Every tile of `scene`'s frame rendered after `carry`'s state, which becomes this frame's.
fn carry_frame(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    carry: &mut FrameCarry,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<TileOutput>, RenderError> {
    let (width, height) = settings.resolve_size(scene);
    let now = Motion::of(scene);
    let then = carry.motion.take();
    let mut before = std::mem::take(&mut carry.tiles);
    let items: Vec<_> = pass_tiles(width, height, opts, 0).into_iter().map(|r| (r, before.remove(&r))).collect();
    let done = in_pool(opts, items, progress, |(rect, prev)| {
        let (out, next) = temporal::render_tile_after(scene, &now, settings, rect, 0, prev.zip(then.as_ref()));
        (rect, out, next)
    })?;
    carry.motion = Some(now);
    Ok(done
        .into_iter()
        .map(|(rect, out, next)| {
            carry.tiles.insert(rect, next);
            out
        })
        .collect())
}

/// One pass of the frame, stitched (no mean, no variance): what the farm stitches per pass.
pub fn render_pass(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    pass: u32,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Frame, RenderError> {
    settings.validate().map_err(RenderError::Settings)?;
    let start = Instant::now();
    let (film, stats) = render_pass_tiles(scene, settings, opts, pass, progress)?;
    Ok(Frame::one_pass(film, stats, start.elapsed().as_secs_f64()))
}

fn render_pass_tiles(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    pass: u32,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Film, RenderStats), RenderError> {
    let (width, height) = settings.resolve_size(scene);
    let tiles = pass_tiles(width, height, opts, pass);
    let outputs = render_tiles(scene, settings, opts, pass, &tiles, progress)?;
    Ok(stitch(scene, settings, &outputs))
}

/// The full frame's film with every tile of `outputs` in place, and their stats summed.
fn stitch(scene: &Scene, settings: &RenderSettings, outputs: &[TileOutput]) -> (Film, RenderStats) {
    let (width, height) = settings.resolve_size(scene);
    let mut film = Film::new(Rect { x: 0, y: 0, w: width, h: height }, &channel_names(settings.method));
    let mut stats = RenderStats::default();
    for out in outputs {
        film.blit(&out.film);
        stats.add(&out.stats);
    }
    (film, stats)
}
