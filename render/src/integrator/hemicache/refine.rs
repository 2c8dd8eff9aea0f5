//! Reuse-driven refinement with deferred resolution (`--refine-every R`, docs/HEMICACHE.md
//! "Reuse-driven refinement").
//!
//! A cached point's value is one path (or `cell_paths`) from its hit; every pixel that reuses
//! it inherits that path's noise, so the point's share of the tile-scale error grows with the
//! square of its reuse count u. With a budget of extra paths, Σ u²σ²/n is least for n ∝ u:
//! the point gets one more continuation path every R uses. Pixels do not read the value when
//! they use it; they record (point, weight) terms, and the tile resolves every pixel at its end
//! with each point's final mean, so early and late users alike get the refined value.
//!
//! Unbiased: how many paths a point gets depends on where points lie (reuse counts), never on
//! the paths' values, and every path is an unbiased estimate of the point's outgoing radiance.
//! Deterministic: refinement happens in the tile's fixed walk order, from the sampler stream of
//! the cell ray that created the point (path n uses `cs.fork(n)`, continuing `cell_paths`).

use crate::bvh::Hit;
use crate::integrator::path::{FirstSegment, PathTracer};
use crate::sampling::Sampler;
use crate::stats::RayCounts;
use glam::{DVec3, Vec3A};

/// One cached point of the tile: the cell ray that found it and the sum of its paths.
struct Record {
    origin: Vec3A,
    dir: Vec3A,
    /// The cell ray's hit; None for escaped rays, whose value (the background) is exact.
    hit: Option<Hit>,
    sampler: Sampler,
    sum: Vec3A,
    paths: u32,
    uses: u32,
}

/// Every point created in one tile (all its sub-lattice caches), by id.
pub struct Points {
    every: u32,
    clip: bool,
    records: Vec<Record>,
}

/// The deferred part of one hemisphere: its terms `pool[start..end]` (point id, coefficient)
/// and the weight (throughput × albedo / spp, summed over the samples sharing it) it enters
/// its pixel with.
pub struct HemiTerms {
    pub pixel: u32,
    pub weight: Vec3A,
    pub start: u32,
    pub end: u32,
}

impl Points {
    pub fn new(every: u32, clip: bool) -> Points {
        Points { every, clip, records: Vec::new() }
    }

    /// A new point from a cell ray traced with `paths` continuation paths whose radiances sum
    /// to `sum`; returns its id.
    pub fn add(&mut self, origin: Vec3A, dir: Vec3A, hit: Option<Hit>, sampler: Sampler, sum: Vec3A, paths: u32) -> u32 {
        self.records.push(Record { origin, dir, hit, sampler, sum, paths, uses: 0 });
        (self.records.len() - 1) as u32
    }

    /// Point `id` fills a cell: count the use and, every `every` uses, trace one more path.
    pub fn use_point(&mut self, id: u32, tracer: &PathTracer, first: FirstSegment, rays: &mut RayCounts) {
        let r = &mut self.records[id as usize];
        r.uses += 1;
        if self.every == 0 || r.uses % self.every != 0 {
            return;
        }
        let Some(hit) = r.hit else { return };
        let mut ps = r.sampler.fork(r.paths as u64);
        let t = tracer.trace_with(r.origin, r.dir, Some(Some(hit)), first, &mut ps, rays);
        if t.radiance.is_finite() {
            r.sum += t.radiance;
        }
        r.paths += 1;
    }

    /// The final value of every point: the mean of its paths (clipped to 1 in the paper's
    /// mode, as an immediately used value would be), 0 where it is not finite.
    pub fn values(&self) -> Vec<Vec3A> {
        self.records
            .iter()
            .map(|r| {
                let v = r.sum / r.paths.max(1) as f32;
                let v = if self.clip { v.min(Vec3A::ONE) } else { v };
                if v.is_finite() { v } else { Vec3A::ZERO }
            })
            .collect()
    }
}

/// Adds every hemisphere's deferred terms, with the points' final values, to its pixel's sum.
pub fn resolve(values: &[Vec3A], pool: &[(u32, f32)], hemis: &[HemiTerms], pixels: &mut [DVec3]) {
    for h in hemis {
        let mut s = Vec3A::ZERO;
        for &(id, coef) in &pool[h.start as usize..h.end as usize] {
            s += values[id as usize] * coef;
        }
        let v = h.weight * s;
        pixels[h.pixel as usize] += DVec3::new(v.x as f64, v.y as f64, v.z as f64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolution_weights_each_point_by_its_final_mean() {
        let mut p = Points::new(0, false);
        let s = Sampler::new(0, 0, 0, 0, crate::sampling::Stream::Hemisphere);
        let a = p.add(Vec3A::ZERO, Vec3A::Z, None, s.clone(), Vec3A::splat(3.0), 3);
        let b = p.add(Vec3A::ZERO, Vec3A::Z, None, s, Vec3A::new(2.0, f32::NAN, 0.0), 1);
        let values = p.values();
        assert_eq!(values[a as usize], Vec3A::ONE);
        assert_eq!(values[b as usize], Vec3A::ZERO, "a non-finite mean counts as 0");
        let pool = [(a, 0.5), (a, 0.25), (b, 1.0)];
        let hemis = [
            HemiTerms { pixel: 1, weight: Vec3A::splat(2.0), start: 0, end: 2 },
            HemiTerms { pixel: 1, weight: Vec3A::ONE, start: 2, end: 3 },
        ];
        let mut px = vec![DVec3::ZERO; 2];
        resolve(&values, &pool, &hemis, &mut px);
        assert_eq!(px, vec![DVec3::ZERO, DVec3::splat(1.5)]);
        let mut clip = Points::new(0, true);
        let c = clip.add(Vec3A::ZERO, Vec3A::Z, None, Sampler::new(1, 0, 0, 0, crate::sampling::Stream::Hemisphere), Vec3A::splat(4.0), 2);
        assert_eq!(clip.values()[c as usize], Vec3A::ONE);
    }
}
