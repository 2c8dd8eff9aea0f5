//! The tile: the unit of work everywhere (local CLI, in-process workers, remote workers).
//!
//! [`render_tile`] is the one renderer entry point. Its output depends only on (scene,
//! settings, tile rectangle) — DESIGN.md rule 1 — so a distributed render equals a local one bit
//! for bit and a retried tile is idempotent.

use crate::film::Film;
use crate::integrator::hemicache;
use crate::integrator::path::{FirstSegment, PathTracer};
use crate::sampling::{Sampler, Stream};
use crate::scene::Scene;
use crate::settings::{Method, RenderSettings};
use crate::stats::RenderStats;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// A pixel rectangle in frame coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Rect {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

impl Rect {
    pub fn area(&self) -> usize {
        self.w as usize * self.h as usize
    }

    pub fn intersect(&self, o: &Rect) -> Rect {
        let x0 = self.x.max(o.x);
        let y0 = self.y.max(o.y);
        let x1 = (self.x + self.w).min(o.x + o.w);
        let y1 = (self.y + self.h).min(o.y + o.h);
        Rect { x: x0, y: y0, w: x1.saturating_sub(x0), h: y1.saturating_sub(y0) }
    }
}

/// Splits a frame into `tile`-sized rectangles, row by row (edge tiles are smaller).
pub fn plan_tiles(width: u32, height: u32, tile: u32) -> Vec<Rect> {
    let tile = tile.max(1);
    let mut out = Vec::new();
    for y in (0..height).step_by(tile as usize) {
        for x in (0..width).step_by(tile as usize) {
            out.push(Rect { x, y, w: tile.min(width - x), h: tile.min(height - y) });
        }
    }
    out
}

/// Channels every method writes; methods may add more.
pub const RGB: [&str; 3] = ["R", "G", "B"];

/// A rendered tile: its pixels and what it took.
#[derive(Clone, Debug)]
pub struct TileOutput {
    pub film: Film,
    pub stats: RenderStats,
}

/// Renders `rect` of the frame `settings` describes.
pub fn render_tile(scene: &Scene, settings: &RenderSettings, rect: Rect) -> TileOutput {
    match settings.method {
        Method::Path => render_path_tile(scene, settings, rect),
        Method::Hemicache => hemicache::render_tile(scene, settings, rect),
    }
}

/// Channel names of a method's film, in EXR order.
pub fn channel_names(method: Method) -> Vec<&'static str> {
    let mut v = RGB.to_vec();
    match method {
        Method::Path => v.push("samples"),
        Method::Hemicache => v.extend(hemicache::EXTRA_CHANNELS),
    }
    v
}

fn render_path_tile(scene: &Scene, settings: &RenderSettings, rect: Rect) -> TileOutput {
    let start = Instant::now();
    let (width, height) = settings.resolve_size(scene);
    let spp = settings.spp();
    let tracer = PathTracer { scene, max_depth: settings.max_depth };
    let mut film = Film::new(rect, &channel_names(Method::Path));
    let mut stats = RenderStats::default();
    for y in rect.y..rect.y + rect.h {
        for x in rect.x..rect.x + rect.w {
            let mut sum = glam::DVec3::ZERO;
            for s in 0..spp {
                let mut sampler = Sampler::new(settings.seed, x, y, s, Stream::Pixel);
                let j = sampler.next_2d();
                let (o, d) = scene.camera.ray(width, height, x as f32 + j.x, y as f32 + j.y);
                let l = tracer.trace(o, d, FirstSegment::Camera, &mut sampler, &mut stats.rays).radiance;
                // A non-finite sample (it should not happen) must not poison the pixel.
                if l.is_finite() {
                    sum += glam::DVec3::new(l.x as f64, l.y as f64, l.z as f64);
                }
            }
            let mean = sum / spp as f64;
            film.set(0, x, y, mean.x as f32);
            film.set(1, x, y, mean.y as f32);
            film.set(2, x, y, mean.z as f32);
            film.set(3, x, y, spp as f32);
        }
    }
    stats.pixels = rect.area() as u64;
    stats.samples = stats.pixels * spp as u64;
    stats.tracing_seconds = start.elapsed().as_secs_f64();
    TileOutput { film, stats }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_the_frame_once() {
        let tiles = plan_tiles(70, 33, 16);
        assert_eq!(tiles.len(), 5 * 3);
        let mut seen = vec![0u8; 70 * 33];
        for t in &tiles {
            for y in t.y..t.y + t.h {
                for x in t.x..t.x + t.w {
                    seen[(y * 70 + x) as usize] += 1;
                }
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
    }
}
