//! A one-pass frame rendered straight into its EXR: tiles are taken in row-major order by the
//! render threads and each row of tiles goes to [`write_exr_bands`] as soon as it is complete,
//! so `hemifarm render` never holds the whole film (an 8192×8192 path-traced frame is 2.7 GB
//! of f32 channels). The pixels and the file are those of [`crate::render_frame`] followed by
//! [`Film::write_exr`]: the same `render_tile_pass` per tile, the same bytes
//! (`render/tests/determinism.rs`).

use crate::exr_stream::{BandError, write_exr_bands};
use crate::film::Film;
use crate::image_metrics::box_downsample;
use crate::integrator::TileOutput;
use crate::passes::{BIAS_CHANNELS, PassRule, plan_pass_tiles, render_tile_pass};
use crate::rect::Rect;
use crate::render::{FrameOptions, RenderError};
use crate::scene::Scene;
use crate::settings::RenderSettings;
use crate::stats::RenderStats;
use crate::tile::channel_names;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, mpsc};
use std::time::Instant;

/// What a frame rendered to a file took (its pixels are in the file).
pub struct Written {
    pub width: u32,
    pub height: u32,
    pub stats: RenderStats,
    pub seconds: f64,
    /// R, G, B box-downsampled by the factor asked for, when one was.
    pub preview: Option<Film>,
}

/// Whether [`render_frame_to_exr`] can render this frame: one pass, no denoising (OIDN needs
/// the whole frame), tiles in plan order, no hemicache carried from frame to frame.
pub fn streamable(settings: &RenderSettings, opts: &FrameOptions) -> bool {
    !PassRule::new(settings).progressive()
        && !settings.denoise
        && !opts.reverse_order
        && !crate::integrator::hemicache::temporal::carries(settings)
}

/// Renders the one-pass frame into the EXR at `path` row of tiles by row of tiles, with
/// `preview_factor` also its box-downsampled R, G, B. `progress(done, total)` as for
/// [`crate::render_frame`]. Refuses a frame that is not [`streamable`].
pub fn render_frame_to_exr(
    scene: &Scene,
    settings: &RenderSettings,
    opts: &FrameOptions,
    path: &Path,
    preview_factor: Option<u32>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Written, RenderError> {
    settings.validate().map_err(RenderError::Settings)?;
    if !streamable(settings, opts) {
        return Err(RenderError::Settings("only a one-pass frame without denoise is rendered straight to its file".into()));
    }
    let start = Instant::now();
    let (width, height) = settings.resolve_size(scene);
    let tiles = plan_pass_tiles(width, height, opts.tile_size, 0);
    let rows: Vec<u32> = tiles.iter().map(|t| t.y).collect();
    let threads = if opts.threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { opts.threads };
    // A band is the fewest rows of tiles whose height the preview's factor divides (edge
    // rows beyond a multiple of it are dropped by `box_downsample`, so no band may cut one).
    let k = preview_factor.unwrap_or(1).max(1);
    let rows_per_band = (k / gcd(opts.tile_size.max(1), k)) as usize;
    // Tiles may run ahead of the writer by two bands and one tile a thread: bounded memory,
    // and no thread waits at a band's end.
    let per_row = rows.iter().take_while(|&&y| y == rows[0]).count().max(1);
    let window = 2 * per_row * rows_per_band + threads;
    let gate = Gate { written: Mutex::new(0), moved: Condvar::new(), stop: AtomicBool::new(false) };
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let names: Vec<&str> = channel_names(settings.method).into_iter().filter(|n| !BIAS_CHANNELS.contains(n)).collect();
    let frame = Rect { x: 0, y: 0, w: width, h: height };
    let (tx, rx) = mpsc::channel::<(usize, TileOutput)>();
    let mut stats = RenderStats::default();
    let mut preview = preview_factor.map(|k| Film::new(Rect { x: 0, y: 0, w: width / k.max(1), h: height / k.max(1) }, &["R", "G", "B"]));
    let written = std::thread::scope(|s| {
        for _ in 0..threads {
            let tx = tx.clone();
            let (tiles, gate, next, done) = (&tiles, &gate, &next, &done);
            s.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= tiles.len() || !gate.wait_below(i, window) {
                        return;
                    }
                    let out = render_tile_pass(scene, settings, tiles[i], 0);
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, tiles.len());
                    if tx.send((i, out)).is_err() {
                        return;
                    }
                }
            });
        }
        drop(tx);
        // The writer: the calling thread. Rows come in order; tiles of later rows wait here.
        let _release = Release(&gate);
        let mut early: BTreeMap<usize, TileOutput> = BTreeMap::new();
        let mut first = 0; // the first tile of the row asked for next
        let mut band_of = |y: u32| -> Result<Film, RenderError> {
            let (mut end, mut taken) = (first, 0);
            while end < tiles.len() && (taken < rows_per_band || rows[end] == rows[end - 1]) {
                if end == first || rows[end] != rows[end - 1] {
                    taken += 1;
                }
                end += 1;
            }
            let h = tiles[end - 1].y + tiles[end - 1].h - y;
            let mut band = Film::new(Rect { x: 0, y, w: width, h }, &names);
            for i in first..end {
                let out = match early.remove(&i) {
                    Some(out) => out,
                    None => loop {
                        let (j, out) = rx.recv().map_err(|_| RenderError::Pool("a render thread stopped".into()))?;
                        if j == i {
                            break out;
                        }
                        early.insert(j, out);
                    },
                };
                band.blit(&out.film);
                stats.add(&out.stats);
            }
            first = end;
            gate.advance(end);
            if let (Some(p), Some(k)) = (&mut preview, preview_factor) {
                let mut part = box_downsample(&band, k);
                part.rect.y = y / k;
                p.blit(&part);
            }
            Ok(band)
        };
        write_exr_bands(path, frame, &names, &mut band_of)
    });
    written.map_err(|e| match e {
        BandError::Source(e) => e,
        BandError::Exr(e) => RenderError::Exr(e),
    })?;
    Ok(Written { width, height, stats, seconds: start.elapsed().as_secs_f64(), preview })
}

fn gcd(a: u32, b: u32) -> u32 {
    if b == 0 { a } else { gcd(b, a % b) }
}

/// How far the render threads may run ahead of the writer.
struct Gate {
    /// Tiles handed to the file so far.
    written: Mutex<usize>,
    moved: Condvar,
    /// The writer is gone (finished or failed): nobody waits any more.
    stop: AtomicBool,
}

impl Gate {
    /// Waits until tile `i` is within `window` of the writer; false if the writer is gone.
    fn wait_below(&self, i: usize, window: usize) -> bool {
        let mut w = self.written.lock().unwrap_or_else(|e| e.into_inner());
        while i >= *w + window && !self.stop.load(Ordering::Relaxed) {
            w = self.moved.wait(w).unwrap_or_else(|e| e.into_inner());
        }
        !self.stop.load(Ordering::Relaxed)
    }
    fn advance(&self, written: usize) {
        *self.written.lock().unwrap_or_else(|e| e.into_inner()) = written;
        self.moved.notify_all();
    }
}

/// Releases every waiting render thread when the writer returns, however it returns.
struct Release<'a>(&'a Gate);

impl Drop for Release<'_> {
    fn drop(&mut self) {
        let _guard = self.0.written.lock().unwrap_or_else(|e| e.into_inner());
        self.0.stop.store(true, Ordering::Relaxed);
        self.0.moved.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image_metrics::box_downsample;
    use crate::render::render_frame;
    use crate::scene::FrameTime;
    use crate::settings::Method;

    #[test]
    fn a_frame_rendered_to_its_file_is_the_bytes_of_render_frame_then_write_exr() {
        let scene =
            Scene::from_gltf_slice_frame(include_bytes!("../../tests/scenes/room.gltf"), None, &Default::default(), FrameTime::default())
                .unwrap();
        let dir = std::env::temp_dir().join(format!("hemifarm-render-to-exr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (method, tile, threads, k) in [(Method::Path, 16, 2, 3), (Method::Hemicache, 12, 3, 1), (Method::Path, 40, 1, 4)] {
            let settings = RenderSettings { width: Some(70), height: Some(45), spp: Some(2), method, ..Default::default() };
            let opts = FrameOptions { threads, tile_size: tile, reverse_order: false };
            assert!(streamable(&settings, &opts));
            let whole = render_frame(&scene, &settings, &opts, &|_, _| {}).unwrap();
            whole.film.write_exr(&dir.join("whole.exr")).unwrap();
            let done = AtomicUsize::new(0);
            let w = render_frame_to_exr(&scene, &settings, &opts, &dir.join("bands.exr"), Some(k), &|_, _| {
                done.fetch_add(1, Ordering::Relaxed);
            })
            .unwrap();
            let ctx = format!("{method:?} tile {tile} threads {threads}");
            assert_eq!(std::fs::read(dir.join("bands.exr")).unwrap(), std::fs::read(dir.join("whole.exr")).unwrap(), "{ctx}");
            assert_eq!((w.width, w.height, w.stats.rays.total()), (70, 45, whole.stats.rays.total()), "{ctx}");
            assert_eq!(done.load(Ordering::Relaxed), plan_pass_tiles(70, 45, tile, 0).len(), "{ctx}: progress per tile");
            assert!(whole.stats.rays.total() > 0);
            // The preview is the whole film's box-downsampled R, G, B.
            let small = box_downsample(&whole.film, k);
            assert_eq!(w.preview.unwrap().channels, small.channels, "{ctx}: preview");
        }
        let progressive = RenderSettings { passes: Some(2), ..Default::default() };
        assert!(!streamable(&progressive, &FrameOptions::default()));
        assert!(render_frame_to_exr(&scene, &progressive, &FrameOptions::default(), &dir.join("p.exr"), None, &|_, _| {}).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
