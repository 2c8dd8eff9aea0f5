//! Re-projection of the cache onto a new hemisphere (paper §2; HEMICACHE.md "Re-projection"):
//!
//!   d = p − x', ω = d/|d|, z = ω·n'         skip if z ≤ 0 (below the horizon)
//!   skip if ω·n_p ≥ 0                       (p's back faces x')
//!   φ = atan2(ω·b', ω·t') mod 2π; cell = (⌊z Nz⌋, ⌊φ Nφ/2π⌋); keep the smallest |d| per cell
//!
//! This loop is the method's hot spot (the paper: "probably took up the majority of the
//! time"), so it is allocation-free, reads the cache as structure-of-arrays and does the cheap
//! rejections before the square root and the arctangent.

use super::cache::Cache;
use super::hemisphere::{CellGrid, azimuth_exact, azimuth_fast};
use crate::sampling::Frame;
use crate::settings::{Projection, ReuseGuard};
use glam::Vec3A;

/// The parallax guard accepts a point only if the hemisphere centre that traced it lies within
/// this fraction of the point's distance: visibility seen from there then holds from here except
/// for occluders inside a cone of about this many radians.
pub const PARALLAX_LIMIT: f32 = 0.25;

/// Per-hemisphere scratch: the closest cache point per cell.
#[derive(Debug)]
pub struct CellBuffer {
    pub best_r2: Vec<f32>,
    /// L_c · z_c of the kept point (or the traced ray).
    pub value: Vec<Vec3A>,
    /// Which cache entry filled the cell (for the occlusion guard).
    pub source: Vec<u32>,
    /// Filled cells, so resetting costs what was used, not the whole grid.
    pub touched: Vec<u32>,
}

impl CellBuffer {
    pub fn new(cells: usize) -> CellBuffer {
        CellBuffer {
            best_r2: vec![f32::INFINITY; cells],
            value: vec![Vec3A::ZERO; cells],
            source: vec![0; cells],
            touched: Vec::with_capacity(cells),
        }
    }

    pub fn reset(&mut self) {
        for &c in &self.touched {
            self.best_r2[c as usize] = f32::INFINITY;
        }
        self.touched.clear();
    }

    #[inline(always)]
    pub fn fill(&mut self, c: usize, r2: f32, value: Vec3A, source: u32) {
        if self.best_r2[c] == f32::INFINITY {
            self.touched.push(c as u32);
        }
        self.best_r2[c] = r2;
        self.value[c] = value;
        self.source[c] = source;
    }
}

/// Projects every cache point onto the hemisphere at `x` with frame `f`; returns how many
/// points were looked at.
pub fn project(
    cache: &Cache,
    x: Vec3A,
    f: &Frame,
    grid: &CellGrid,
    guard: ReuseGuard,
    projection: Projection,
    buf: &mut CellBuffer,
) -> u64 {
    match projection {
        Projection::Atan2 => project_with(cache, x, f, grid, guard, buf, azimuth_exact),
        Projection::Fast => project_with(cache, x, f, grid, guard, buf, azimuth_fast),
    }
}

#[inline(always)]
fn project_with(
    cache: &Cache,
    x: Vec3A,
    f: &Frame,
    grid: &CellGrid,
    guard: ReuseGuard,
    buf: &mut CellBuffer,
    azimuth: impl Fn(f32, f32) -> f32,
) -> u64 {
    let n = cache.len();
    let (t, b, nn) = (f.t, f.b, f.n);
    let parallax2 = PARALLAX_LIMIT * PARALLAX_LIMIT;
    for i in 0..n {
        let dx = cache.px[i] - x.x;
        let dy = cache.py[i] - x.y;
        let dz = cache.pz[i] - x.z;
        let lz = dx * nn.x + dy * nn.y + dz * nn.z;
        if lz <= 0.0 {
            continue; // below the horizon
        }
        if dx * cache.nx[i] + dy * cache.ny[i] + dz * cache.nz[i] >= 0.0 {
            continue; // we would see the point's back
        }
        let r2 = dx * dx + dy * dy + dz * dz;
        if guard != ReuseGuard::None {
            // Parallax guard (and the first stage of the occlusion guard): the point must have
            // been traced from nearby.
            let o = cache.origin[i] - x;
            if o.length_squared() > parallax2 * r2 {
                continue;
            }
        }
        let z = lz / r2.sqrt();
        let lx = dx * t.x + dy * t.y + dz * t.z;
        let ly = dx * b.x + dy * b.y + dz * b.z;
        let (k, j) = grid.cell_of(z, azimuth(ly, lx));
        let c = grid.cell_index(k, j);
        if r2 < buf.best_r2[c] {
            buf.fill(c, r2, cache.radiance[i] * z, i as u32);
        }
    }
    n as u64
}
