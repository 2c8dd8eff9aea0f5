//! Control-variate reuse (`--reuse control`): the cache as a control variate for one
//! path-traced direction per camera sample, instead of a stand-in for traced cells.
//!
//! At a first diffuse hit x (albedo ρ, shading normal n), g(ω) is piecewise constant over the
//! hemisphere's super-cells (equal solid angle Ω = 2π/N, N = super-cells; ESTIMATOR.md
//! "Cells"): in a super-cell, the mean radiance of the cached points (other samples' first
//! path hits, with their path-traced radiance) whose direction from x falls in it; in a
//! super-cell no point reaches, the cosine-weighted mean of the filled ones. Its cosine
//! integral is exact as a cell sum, since ∫_cell cos θ dω = Ω z̄_c with z̄_c the cell's mean
//! cosine (cells are uniform in z):
//!
//!   H(x) = (ρ/π) ∫ g cos θ dω = (2ρ/N) Σ_c g_c z̄_c
//!
//! and each sample traces one cosine-sampled direction ω (pdf cos θ / π) with a path-traced
//! L(ω), as `--method path` does at its first bounce:
//!
//!   indirect(x) ≈ H(x) + ρ (L(ω) − g(ω))
//!
//! Unbiased: g is built from points inserted before this sample, so it is independent of ω
//! and of L(ω)'s path, and E[ρ (L(ω) − g(ω)) | g] = (ρ/π) ∫ (L − g) cos θ dω = true − H(x).
//! What the cache holds (points x cannot see, leaks, silhouettes) moves variance, never the
//! mean. Errors of different pixels are uncorrelated: a pixel's error has zero mean given
//! everything shaded before it, so for earlier pixel i and later j, E[e_i e_j] =
//! E[e_i · E[e_j | past]] = 0 — white noise, which a denoiser removes (docs/HEMICACHE.md).
//!
//! Mirrors are followed from the camera as in the paper's rule; direct light is the same
//! stratified estimate ([`crate::direct`]); emitters that next-event estimation samples are
//! left out of L(ω)'s first hit (`--light-removal exact`; `clip` is refused). The cache is a
//! FIFO of the tile's most recent points (`--cache-capacity`, default [`DEFAULT_CAPACITY`]),
//! walked in the tile's order, so a tile depends only on (scene, settings, tile).

use super::cache::Cache;
use super::camera_path::{CameraPath, bounce, to_first_diffuse};
use super::hemisphere::{CellGrid, azimuth_fast};
use super::projection::PARALLAX_LIMIT;
use super::{AUX_FIRST, CHANNELS, walk};
use crate::camera::Camera;
use crate::denoise::aux::{Aux, AuxSum};
use crate::film::Film;
use crate::integrator::path::PathTracer;
use crate::integrator::{Interaction, TileOutput, direct_at};
use crate::rect::Rect;
use crate::sampling::{Frame, Sampler, Stream};
use crate::scene::{MaterialKind, Scene};
use crate::settings::{RenderSettings, ReuseGuard};
use crate::stats::RenderStats;
use glam::{DVec3, Vec3A};
use std::f32::consts::FRAC_1_PI;
use std::time::Instant;

/// Cache points kept per tile when `--cache-capacity` is not given (defined with the settings).
pub use crate::settings::limits::CONTROL_CACHE_CAPACITY as DEFAULT_CAPACITY;

/// Samples of one pixel reuse its first sample's g when they hit a surface with the same
/// shading normal (so the same frame and cells: H stays the exact integral of the g they
/// evaluate) within this fraction of their distance from the camera.
const SHARE_DISTANCE: f32 = 0.01;

/// The grid g is constant over: the hemicache's super-cells.
pub fn grid(settings: &RenderSettings) -> CellGrid {
    let s = settings.supercell.max(1);
    CellGrid { nz: settings.cells_z / s, nphi: settings.cells_phi / s, s: 1 }
}

/// g over the cells of one hemisphere and its integral.
struct Projected {
    /// Where and with which shading normal it was built.
    p: Vec3A,
    ns: Vec3A,
    /// H(x) / ρ = (2/N) Σ_c g_c z̄_c.
    h: Vec3A,
    /// Fraction of the cells a cached point reached.
    filled: f32,
}

struct Tile<'a> {
    scene: &'a Scene,
    settings: &'a RenderSettings,
    grid: CellGrid,
    cache: Cache,
    tracer: PathTracer<'a>,
    /// Per cell: Σ radiance and count of the points projected into it, then g_c.
    sum: Vec<Vec3A>,
    count: Vec<u32>,
    g: Vec<Vec3A>,
    projected: Option<Projected>,
    /// The tile's running Σ (L(ω) − h)(g(ω) − h) and Σ (g(ω) − h)² over its samples so far
    /// (h = H/ρ, summed over R, G, B): the control's scale α is their ratio.
    cov: f64,
    var: f64,
    far: f32,
    stats: RenderStats,
}

/// Renders `rect` with the control-variate estimator (the hemicache's film layout; the bias
/// channels stay zero: there is no bias to probe).
pub fn render_tile(scene: &Scene, settings: &RenderSettings, rect: Rect) -> TileOutput {
    let start = Instant::now();
    let (width, height) = settings.resolve_size(scene);
    let camera = scene.view(settings);
    let grid = grid(settings);
    let cells = grid.cells();
    let mut t = Tile {
        scene,
        settings,
        grid,
        cache: Cache::new(settings.cache_capacity() as usize),
        tracer: PathTracer { scene, max_depth: settings.hemi_depth() },
        sum: vec![Vec3A::ZERO; cells],
        count: vec![0; cells],
        g: vec![Vec3A::ZERO; cells],
        projected: None,
        cov: 0.0,
        var: 0.0,
        far: 1e4 * scene.bvh.cwbvh.total_aabb.diagonal().length().max(1.0),
        stats: RenderStats::default(),
    };
    let spp = settings.spp();
    let mut film = Film::new(rect, &CHANNELS);
    for (x, y) in walk::order(rect, settings.walk) {
        t.projected = None;
        let (mut sum, mut filled) = (DVec3::ZERO, 0.0f64);
        let mut aux = AuxSum::default();
        for s in 0..spp {
            let (l, a, f) = t.sample(&camera, (x, y, s), width, height);
            if l.is_finite() {
                sum += l.as_dvec3();
            }
            aux.add(a);
            filled += f as f64;
        }
        let inv = 1.0 / spp as f64;
        for (c, v) in (sum * inv).to_array().into_iter().enumerate() {
            film.set(c, x, y, v as f32);
        }
        film.set(3, x, y, (filled * inv) as f32);
        film.set(4, x, y, 1.0);
        aux.write(&mut film, AUX_FIRST, x, y, spp);
    }
    let mut stats = t.stats;
    stats.pixels = rect.area() as u64;
    stats.samples = stats.pixels * spp as u64;
    stats.other_seconds = (start.elapsed().as_secs_f64() - stats.projection_seconds - stats.tracing_seconds).max(0.0);
    TileOutput { film, stats }
}

impl Tile<'_> {
    /// Camera sample `key.2` of pixel (key.0, key.1): its radiance, the features of its first
    /// diffuse hit and the fraction of g's cells the cache filled there.
    fn sample(&mut self, camera: &Camera, key: (u32, u32, u32), width: u32, height: u32) -> (Vec3A, Aux, f32) {
        let scene = self.scene;
        let (o, d, _) = camera.pixel_ray(self.settings.seed, width, height, key.0, key.1, key.2);
        let (si, beta, l, travelled, aux) = match to_first_diffuse(scene, o, d, self.settings.max_depth, &mut self.stats.rays) {
            CameraPath::Ended(l, aux) => return (l, aux, 0.0),
            CameraPath::Diffuse { si, beta, l, travelled, aux } => (si, beta, l, travelled, aux),
        };
        let t0 = Instant::now();
        let mut ds = Sampler::new(self.settings.seed, key.0, key.1, key.2, Stream::Direct);
        let direct = direct_at(scene, &si, self.settings.shadow_rays_per_sample(), &mut ds, &mut self.stats.rays);
        self.stats.tracing_seconds += t0.elapsed().as_secs_f64();
        let (indirect, filled) = self.indirect(&si, travelled, key);
        (l + beta * si.albedo * (direct * FRAC_1_PI + indirect), aux, filled)
    }

    /// H(x)/ρ + L(ω) − g(ω) for one cosine-sampled ω at `si` (the indirect term without ρ),
    /// and the fraction of cells the cache filled. The path's first hit then joins the cache.
    fn indirect(&mut self, si: &Interaction, travelled: f32, key: (u32, u32, u32)) -> (Vec3A, f32) {
        let frame = Frame::new(si.ns);
        let reusable = self.projected.as_ref().is_some_and(|p| p.ns == si.ns && (p.p - si.p).length() < SHARE_DISTANCE * travelled);
        if !reusable {
            let t = Instant::now();
            self.project(si, &frame);
            self.stats.projection_seconds += t.elapsed().as_secs_f64();
        }
        let t = Instant::now();
        let (local, dir, lw, first_hit) = bounce(&self.tracer, si, &frame, self.settings.seed, key, &mut self.stats.rays);
        // g at the sampled direction (its local coordinates, the frame H was summed in).
        let (k, j) = self.grid.cell_of(local.z, azimuth_fast(local.y, local.x));
        let gw = self.g[self.grid.cell_index(k, j)];
        // Lambertian hits are view-independent, so their radiance holds toward any later x; an
        // escaped path is a far point facing back (the background is the same from anywhere).
        let point = match first_hit {
            Some(h) if h.material(self.scene).kind == MaterialKind::Diffuse => Some((h.p, h.n)),
            Some(_) => None,
            None => Some((si.p + dir * self.far, -dir)),
        };
        if let Some((p, n)) = point {
            self.cache.insert(p, n, lw, si.p, 0, 0);
        }
        self.stats.tracing_seconds += t.elapsed().as_secs_f64();
        let pr = self.projected.as_ref().expect("projected above");
        // α H + ρ (L − α g) is unbiased for any α fixed before ω is drawn; α from the tile's
        // earlier samples estimates the variance-optimal Cov(L, g)/Var(g), clamped to [0, 1].
        let alpha = if self.var > 0.0 { (self.cov / self.var).clamp(0.0, 1.0) as f32 } else { 0.0 };
        let (dl, dg) = (lw - pr.h, gw - pr.h);
        self.cov += dl.dot(dg) as f64;
        self.var += dg.length_squared() as f64;
        (alpha * pr.h + lw - alpha * gw, pr.filled)
    }

    /// Builds g and H at `si` from the cache: every point above x's horizon whose surface faces
    /// x (and, unless `--reuse-guard none`, whose tracing centre passes the parallax bound)
    /// adds its radiance to the cell of its direction.
    fn project(&mut self, si: &Interaction, frame: &Frame) {
        let (c, x) = (&self.cache, si.p);
        let guard = self.settings.reuse_guard != ReuseGuard::None;
        self.sum.fill(Vec3A::ZERO);
        self.count.fill(0);
        for i in 0..c.len() {
            let d = Vec3A::new(c.px[i] - x.x, c.py[i] - x.y, c.pz[i] - x.z);
            let n = Vec3A::new(c.nx[i], c.ny[i], c.nz[i]);
            let r2 = d.length_squared();
            if r2 <= 0.0 || d.dot(n) >= 0.0 || d.dot(si.n) <= 0.0 {
                continue;
            }
            if guard {
                let o = Vec3A::new(c.ox[i], c.oy[i], c.oz[i]);
                if (o - x).length_squared() > PARALLAX_LIMIT * PARALLAX_LIMIT * r2 {
                    continue;
                }
            }
            let w = frame.to_local(d) / r2.sqrt();
            if w.z <= 0.0 {
                continue;
            }
            let (k, j) = self.grid.cell_of(w.z, azimuth_fast(w.y, w.x));
            let cell = self.grid.cell_index(k, j);
            self.sum[cell] += c.radiance[i];
            self.count[cell] += 1;
        }
        // g_c: the cell's mean; the cosine-weighted mean of the filled cells elsewhere (any
        // value keeps the estimate unbiased; this one is the cache's own guess).
        let nz = self.grid.nz as f32;
        let (mut gz, mut z_filled, mut filled) = (Vec3A::ZERO, 0.0f32, 0u32);
        for (cell, (&s, &n)) in self.sum.iter().zip(&self.count).enumerate() {
            if n > 0 {
                let zbar = ((cell as u32 / self.grid.nphi) as f32 + 0.5) / nz;
                let g = s / n as f32;
                self.g[cell] = g;
                gz += g * zbar;
                z_filled += zbar;
                filled += 1;
            }
        }
        let cells = self.grid.cells() as f32;
        let fill = if z_filled > 0.0 { gz / z_filled } else { Vec3A::ZERO };
        for (g, &n) in self.g.iter_mut().zip(&self.count) {
            if n == 0 {
                *g = fill;
            }
        }
        // Σ_c z̄_c over all cells is N/2, so the empty cells add fill · (N/2 − Σ_filled z̄_c).
        let h = (gz + fill * (0.5 * cells - z_filled)) * (2.0 / cells);
        self.stats.hemispheres += 1;
        self.stats.points_projected += c.len() as u64;
        self.stats.supercells_total += cells as u64;
        self.stats.supercells_from_cache += filled as u64;
        self.projected = Some(Projected { p: x, ns: si.ns, h, filled: filled as f32 / cells });
    }
}
