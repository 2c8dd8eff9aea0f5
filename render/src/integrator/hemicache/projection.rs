//! Re-projection of the cache onto a new hemisphere (paper §2; ESTIMATOR.md "What a cache point holds and when it may be reused"):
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
    /// Which cache entry filled the cell (for the occlusion guard and deferred resolution).
    pub source: Vec<u32>,
    /// z_c of the kept point (the cosine its value is weighted by).
    pub zc: Vec<f32>,
    /// The cell's closest point failed a reuse guard: it still hides farther points (which it
    /// would occlude), and the cell counts as empty.
    blocked: Vec<bool>,
    /// Filled cells, so resetting costs what was used, not the whole grid.
    pub touched: Vec<u32>,
    /// Per cache point scratch of the vectorised pass: squared distance (∞ if rejected), z, φ.
    key: Vec<f32>,
    z: Vec<f32>,
    phi: Vec<f32>,
}

impl CellBuffer {
    pub fn new(cells: usize, cache_capacity: usize) -> CellBuffer {
        CellBuffer {
            best_r2: vec![f32::INFINITY; cells],
            value: vec![Vec3A::ZERO; cells],
            source: vec![0; cells],
            zc: vec![0.0; cells],
            blocked: vec![false; cells],
            touched: Vec::with_capacity(cells),
            key: vec![0.0; cache_capacity],
            z: vec![0.0; cache_capacity],
            phi: vec![0.0; cache_capacity],
        }
    }

    pub fn reset(&mut self) {
        for &c in &self.touched {
            self.best_r2[c as usize] = f32::INFINITY;
        }
        self.touched.clear();
    }

    #[inline(always)]
    pub fn fill(&mut self, c: usize, r2: f32, value: Vec3A, z: f32, source: u32) {
        self.fill_or_block(c, r2, value, z, source, false);
    }

    #[inline(always)]
    fn fill_or_block(&mut self, c: usize, r2: f32, value: Vec3A, z: f32, source: u32, blocked: bool) {
        if self.best_r2[c] == f32::INFINITY {
            self.touched.push(c as u32);
        }
        self.best_r2[c] = r2;
        self.value[c] = value;
        self.source[c] = source;
        self.zc[c] = z;
        self.blocked[c] = blocked;
    }

    /// Drops the cells whose closest point was a blocker.
    fn drop_blocked(&mut self) {
        let (best, blocked) = (&mut self.best_r2, &self.blocked);
        self.touched.retain(|&c| {
            let keep = !blocked[c as usize];
            if !keep {
                best[c as usize] = f32::INFINITY;
            }
            keep
        });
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
    cluster: u32,
    projection: Projection,
    buf: &mut CellBuffer,
) -> u64 {
    match projection {
        Projection::Atan2 => project_scalar(cache, x, f, grid, guard, cluster, buf),
        Projection::Fast => project_fast(cache, x, f, grid, guard, cluster, buf),
    }
}

/// The vectorised projection, compiled a second time for AVX2 + FMA (8 lanes instead of SSE's 4)
/// and chosen at run time, so one binary runs everywhere and uses the wider units where present.
fn project_fast(cache: &Cache, x: Vec3A, f: &Frame, grid: &CellGrid, guard: ReuseGuard, cluster: u32, buf: &mut CellBuffer) -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above), the only requirement
            // of calling a `#[target_feature(enable = "avx2,fma")]` function.
            #[allow(unsafe_code)]
            return unsafe { project_vectorised_avx2(cache, x, f, grid, guard, cluster, buf) };
        }
    }
    project_vectorised(cache, x, f, grid, guard, cluster, buf)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn project_vectorised_avx2(
    cache: &Cache,
    x: Vec3A,
    f: &Frame,
    grid: &CellGrid,
    guard: ReuseGuard,
    cluster: u32,
    buf: &mut CellBuffer,
) -> u64 {
    project_vectorised(cache, x, f, grid, guard, cluster, buf)
}

/// Two passes: a branch-free pass over all points (tests, distance, z and φ, written so the
/// compiler vectorises it), then a scalar pass that bins the survivors.
#[inline(always)]
fn project_vectorised(cache: &Cache, x: Vec3A, f: &Frame, grid: &CellGrid, guard: ReuseGuard, cluster: u32, buf: &mut CellBuffer) -> u64 {
    let n = cache.len();
    let (t, b, nn) = (f.t, f.b, f.n);
    let lim2 = if guard == ReuseGuard::Plane { PARALLAX_LIMIT * PARALLAX_LIMIT } else { f32::INFINITY };
    let (key, zs, phis) = (&mut buf.key[..n], &mut buf.z[..n], &mut buf.phi[..n]);
    let (px, py, pz) = (&cache.px[..n], &cache.py[..n], &cache.pz[..n]);
    let (qx, qy, qz) = (&cache.nx[..n], &cache.ny[..n], &cache.nz[..n]);
    let (ox, oy, oz) = (&cache.ox[..n], &cache.oy[..n], &cache.oz[..n]);
    let clusters = &cache.cluster[..n];
    let any_cluster = guard != ReuseGuard::Visibility;
    for i in 0..n {
        let dx = px[i] - x.x;
        let dy = py[i] - x.y;
        let dz = pz[i] - x.z;
        let lz = dx * nn.x + dy * nn.y + dz * nn.z;
        let facing = dx * qx[i] + dy * qy[i] + dz * qz[i];
        let r2 = dx * dx + dy * dy + dz * dz;
        let (ex, ey, ez) = (ox[i] - x.x, oy[i] - x.y, oz[i] - x.z);
        let parallax = ex * ex + ey * ey + ez * ez;
        // Above the horizon and facing us: the point takes part in the closest-per-cell choice.
        // If it also passes the guards it is usable (key r²), else it only blocks (key −r²):
        // a near point that fails the parallax test must not let a farther point it hides —
        // such as an escaped ray's far point — fill the cell.
        let valid = (lz > 0.0) & (facing < 0.0);
        let usable = (parallax <= lim2 * r2) & (any_cluster | (clusters[i] == cluster));
        key[i] = if !valid {
            f32::INFINITY
        } else if usable {
            r2
        } else {
            -r2
        };
        zs[i] = lz / r2.sqrt();
        let lx = dx * t.x + dy * t.y + dz * t.z;
        let ly = dx * b.x + dy * b.y + dz * b.z;
        phis[i] = azimuth_fast(ly, lx);
    }
    for i in 0..n {
        let key = buf.key[i];
        if key == f32::INFINITY {
            continue;
        }
        let r2 = key.abs();
        let (k, j) = grid.cell_of(buf.z[i], buf.phi[i]);
        let c = grid.cell_index(k, j);
        if r2 < buf.best_r2[c] {
            let v = cache.radiance[i] * buf.z[i];
            buf.fill_or_block(c, r2, v, buf.z[i], i as u32, key < 0.0);
        }
    }
    buf.drop_blocked();
    n as u64
}

/// The paper's loop, point by point with the exact arctangent (two square roots and an
/// arctangent per point, as the paper describes its implementation).
fn project_scalar(cache: &Cache, x: Vec3A, f: &Frame, grid: &CellGrid, guard: ReuseGuard, cluster: u32, buf: &mut CellBuffer) -> u64 {
    let n = cache.len();
    let (t, b, nn) = (f.t, f.b, f.n);
    let parallax2 = PARALLAX_LIMIT * PARALLAX_LIMIT;
    for i in 0..n {
        let d = cache.point(i) - x;
        let r = d.length();
        let w = d / r;
        let z = w.dot(nn);
        if z <= 0.0 {
            continue; // below the horizon
        }
        if w.dot(Vec3A::new(cache.nx[i], cache.ny[i], cache.nz[i])) >= 0.0 {
            continue; // we would see the point's back
        }
        let mut usable = !(guard == ReuseGuard::Visibility && cache.cluster[i] != cluster);
        if guard == ReuseGuard::Plane {
            let o = Vec3A::new(cache.ox[i], cache.oy[i], cache.oz[i]) - x;
            usable &= o.length_squared() <= parallax2 * r * r;
        }
        let (k, j) = grid.cell_of(z, azimuth_exact(w.dot(b), w.dot(t)));
        let c = grid.cell_index(k, j);
        let r2 = r * r;
        if r2 < buf.best_r2[c] {
            buf.fill_or_block(c, r2, cache.radiance[i] * z, z, i as u32, !usable);
        }
    }
    buf.drop_blocked();
    n as u64
}
