//! What a render did: rays by kind, cache behaviour and where time went. Summed over tiles.

use serde::{Deserialize, Serialize};

/// Rays cast, by purpose.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RayCounts {
    /// Primary rays from the camera (including their continuations off mirrors).
    pub camera: u64,
    /// First-generation rays through hemisphere cells (hemicache only).
    pub hemisphere: u64,
    /// Continuation rays of paths (bounces after the first segment).
    pub path: u64,
    /// Occlusion rays toward light samples.
    pub shadow: u64,
}

impl RayCounts {
    /// Saturating, like every sum here: statistics arrive from workers, and a sum that
    /// wrapped would read as a small plausible number.
    pub fn total(&self) -> u64 {
        self.camera.saturating_add(self.hemisphere).saturating_add(self.path).saturating_add(self.shadow)
    }

    pub fn add(&mut self, o: &RayCounts) {
        self.camera = self.camera.saturating_add(o.camera);
        self.hemisphere = self.hemisphere.saturating_add(o.hemisphere);
        self.path = self.path.saturating_add(o.path);
        self.shadow = self.shadow.saturating_add(o.shadow);
    }
}

/// Counters and timings of one tile or a whole frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RenderStats {
    pub rays: RayCounts,
    pub pixels: u64,
    pub samples: u64,
    /// Hemispheres evaluated (first diffuse hits; hemicache only).
    pub hemispheres: u64,
    /// Cache-free hemispheres of bias probes (not in `hemispheres` or the cell counts; their
    /// rays are in `rays`).
    #[serde(default)]
    pub probe_hemispheres: u64,
    /// Cells per hemisphere × hemispheres.
    pub cells_total: u64,
    /// Cells that got a freshly traced ray.
    pub cells_traced: u64,
    /// Super-cells × hemispheres, and how many of them the cache filled.
    pub supercells_total: u64,
    pub supercells_from_cache: u64,
    /// Cache points projected onto hemispheres.
    pub points_projected: u64,
    /// Seconds spent projecting cache points, tracing rays for cells and direct light, and the rest.
    pub projection_seconds: f64,
    pub tracing_seconds: f64,
    pub other_seconds: f64,
}

impl RenderStats {
    pub fn add(&mut self, o: &RenderStats) {
        self.rays.add(&o.rays);
        self.pixels = self.pixels.saturating_add(o.pixels);
        self.samples = self.samples.saturating_add(o.samples);
        self.hemispheres = self.hemispheres.saturating_add(o.hemispheres);
        self.probe_hemispheres = self.probe_hemispheres.saturating_add(o.probe_hemispheres);
        self.cells_total = self.cells_total.saturating_add(o.cells_total);
        self.cells_traced = self.cells_traced.saturating_add(o.cells_traced);
        self.supercells_total = self.supercells_total.saturating_add(o.supercells_total);
        self.supercells_from_cache = self.supercells_from_cache.saturating_add(o.supercells_from_cache);
        self.points_projected = self.points_projected.saturating_add(o.points_projected);
        self.projection_seconds += o.projection_seconds;
        self.tracing_seconds += o.tracing_seconds;
        self.other_seconds += o.other_seconds;
    }

    /// Cells traced per hemisphere / cells per hemisphere (the paper reports about 1%).
    pub fn cells_traced_fraction(&self) -> f64 {
        ratio(self.cells_traced, self.cells_total)
    }

    /// Super-cells filled from the cache / super-cells evaluated.
    pub fn cache_hit_ratio(&self) -> f64 {
        ratio(self.supercells_from_cache, self.supercells_total)
    }

    pub fn points_projected_per_pixel(&self) -> f64 {
        ratio(self.points_projected, self.pixels)
    }

    /// The JSON written by `--stats` and carried in job status.
    pub fn to_json(&self, seconds: f64, width: u32, height: u32, spp: u32, method: &str) -> serde_json::Value {
        let thread_seconds = self.projection_seconds + self.tracing_seconds + self.other_seconds;
        serde_json::json!({
            "method": method,
            "seconds": seconds,
            "width": width,
            "height": height,
            "spp": spp,
            "rays": {
                "camera": self.rays.camera,
                "hemisphere": self.rays.hemisphere,
                "path": self.rays.path,
                "shadow": self.rays.shadow,
                "total": self.rays.total(),
            },
            "rays_per_pixel": ratio(self.rays.total(), self.pixels),
            "rays_per_second": if seconds > 0.0 { self.rays.total() as f64 / seconds } else { 0.0 },
            "pixels": self.pixels,
            "samples": self.samples,
            "hemispheres": self.hemispheres,
            "bias_probe_hemispheres": self.probe_hemispheres,
            "cells_traced_fraction": self.cells_traced_fraction(),
            "cells_traced_per_pixel": ratio(self.cells_traced, self.pixels),
            "cache_hit_ratio": self.cache_hit_ratio(),
            "points_projected_per_pixel": self.points_projected_per_pixel(),
            "time": {
                "projection_seconds": self.projection_seconds,
                "tracing_seconds": self.tracing_seconds,
                "other_seconds": self.other_seconds,
                "projection_share": if thread_seconds > 0.0 { self.projection_seconds / thread_seconds } else { 0.0 },
            },
        })
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}
