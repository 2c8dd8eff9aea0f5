//! The hemisphere-cache integrator: the paper "a better calculation of the ambient term".
//!
//! At each first-generation diffuse hit x the indirect ("ambient") term is the cosine-weighted
//! average over a hemisphere of equal-solid-angle cells (docs/ESTIMATOR.md):
//!
//!   L(x→eye) = Le(x) + (ρ/π)·E_direct(x) + 2ρ · mean_S mean_{c∈S} (L_c z_c)
//!
//! where E_direct is estimated with stratified shadow rays ([`crate::direct`]), S runs over
//! super-cells and c over their filled cells. Cells are filled from the tile's intersection
//! [`cache::Cache`] by [`projection`]; a super-cell left wholly empty gets one jittered ray,
//! path traced for `hemi_depth` segments, whose hit joins the cache.
//!
//! # Layout
//! - [`hemisphere`]: cells, super-cells, directions, azimuth functions.
//! - `fill`: one hemisphere at x filled from the cache, its empty super-cells traced, the
//!   visibility guards' clusters and occlusion tests.
//! - [`cache`]: the intersection cache (per tile).
//! - [`projection`]: cache points → cells, with the reuse guards.
//! - [`walk`]: the pixel order within a tile.
//! - [`refine`]: reuse-driven refinement of cached points, resolved at the tile's end.
//! - [`control`]: `--reuse control`, the cache as a control variate (unbiased).
//! - [`restir`]: `--reuse restir`, spatial resampling of neighbouring pixels' bounces as a
//!   reconnection shift ([`reconnection`]) with pairwise MIS (unbiased, one shadow ray per winner).
//! - [`temporal`]: the caches carried across the frames of a chunk (`temporal_chunk`).
//!
//! Where this departs from the paper, and why, is in `docs/HEMICACHE.md`.

pub mod cache;
mod camera_path;
pub mod control;
mod fill;
pub mod hemisphere;
pub mod projection;
pub mod reconnection;
pub mod refine;
pub mod restir;
pub mod temporal;
pub mod walk;

use super::Interaction;
use super::TileOutput;
use super::direct_at;
use super::path::{FirstSegment, PathTracer, Traced};
use crate::bvh::offset_origin;
use crate::camera::Camera;
use crate::denoise::aux::{Aux, AuxSum};
use crate::film::Film;
use crate::rect::Rect;
use crate::sampling::{Frame, Sampler, Stream};
use crate::scene::{MaterialKind, Scene};
use crate::settings::{LightRemoval, RenderSettings, Reuse, ReuseGuard};
use crate::stats::RenderStats;
use cache::Cache;
use camera_path::{CameraPath, to_first_diffuse};
use glam::{DVec3, Vec3A};
use hemisphere::CellGrid;
use projection::CellBuffer;
use std::f32::consts::FRAC_1_PI;
use std::time::Instant;

/// The hemicache's film: radiance, the fraction of super-cells the cache filled, and the cells traced
/// per pixel (averaged over the pixel's samples), then the denoiser's features
/// ([`crate::denoise::aux::AUX_CHANNELS`], from channel [`AUX_FIRST`] on), then the bias
/// probes ([`crate::passes::BIAS_CHANNELS`], from [`BIAS_FIRST`] on: zero but at probe pixels).
pub const CHANNELS: [&str; 15] = [
    "R",
    "G",
    "B",
    "cache_hit",
    "cells_traced",
    "albedo.R",
    "albedo.G",
    "albedo.B",
    "normal.X",
    "normal.Y",
    "normal.Z",
    "bias.R",
    "bias.G",
    "bias.B",
    "bias_probe",
];
/// Index of the first auxiliary (denoiser feature) channel.
pub const AUX_FIRST: usize = 5;
/// Index of the first bias-probe channel.
pub const BIAS_FIRST: usize = 11;

/// Whether pixel (x, y) of a `pixels`-pixel frame is one of about `probes` bias probes: one
/// pixel at a hashed position in every k×k block of the frame (k² ≈ pixels / probes), so the
/// probes are a stratified sample of the frame (the bias sits along edges; stratified, the
/// probes meet each edge in proportion to its length, not by luck), the same pixels in every
/// pass and tile grid.
pub fn is_bias_probe(x: u32, y: u32, pixels: u64, probes: u32) -> bool {
    if probes == 0 {
        return false;
    }
    let k = ((pixels as f64 / probes as f64).sqrt().round() as u32).max(1);
    let (bx, by) = (x / k, y / k);
    let h = crate::sampling::mix64(((bx as u64) << 32 | by as u64) ^ 0x9e6c_63d0_676a_9a99);
    let at = (h % (k as u64 * k as u64)) as u32;
    (x % k, y % k) == (at % k, at / k)
}

/// Per-tile state: the cache and the hemisphere scratch buffers (pbrt's ImageTileIntegrator
/// level — the cache belongs to the tile, never to a thread or a global).
struct TileState<'a> {
    scene: &'a Scene,
    settings: &'a RenderSettings,
    grid: CellGrid,
    cache: Cache,
    buf: CellBuffer,
    /// Per super-cell: Σ (L_c z_c) and the number of filled cells.
    sc_sum: Vec<Vec3A>,
    sc_count: Vec<u32>,
    /// The super-cell of every cell (a table: integer division per filled cell per pixel was
    /// 16% of the render time).
    cell_supercell: Vec<u32>,
    tracer: PathTracer<'a>,
    stats: RenderStats,
    /// Distance at which escaped cell rays are cached (far beyond the scene).
    far: f32,
    /// Visibility clusters (the visibility guard): the latest hemisphere centre and normal of
    /// each recent cluster, most recent first, and the next fresh id.
    clusters: Vec<(Vec3A, Vec3A, u32)>,
    next_cluster: u32,
    /// Hemispheres already evaluated for the current pixel: (point, normal, material, indirect,
    /// index of its deferred terms in `hemis`).
    pixel_hemispheres: Vec<(Vec3A, Vec3A, u32, Vec3A, usize)>,
    /// Deferred resolution (`refine_every` > 0): the tile's points, every hemisphere's terms
    /// (point id, coefficient) and which pixel each hemisphere enters with what weight.
    deferred: bool,
    /// The tile's top-left pixel and width (pixel indices of deferred terms).
    film_origin: (u32, u32),
    film_width: u32,
    points: refine::Points,
    /// Stratified interleaving: the current sub-lattice's index q and the strata per side (K;
    /// 1 when off).
    stratum: u32,
    strata: u32,
    /// A hash of the tile's corner: the stratum rotation differs between tiles, so the tiles'
    /// errors are not correlated through one shared rotation per seed.
    tile_salt: u64,
    pool: Vec<(u32, f32)>,
    hemis: Vec<refine::HemiTerms>,
    /// Bias probes: the frame's pixel count and the probes wanted in it (0: none; only
    /// progressive renders probe), and whether the sample being shaded is a probe's, which
    /// ignores the cache and leaves it, the clusters and the deferred terms untouched.
    frame_pixels: u64,
    bias_probes: u32,
    probing: bool,
    /// The probe sample's part of the super-cells: (parts, which).
    probe_part: (u32, u32),
}

/// Two camera samples of one pixel share a hemisphere when their hits are on the same
/// material, face the same way and lie within this fraction of their distance from the camera
/// (a few pixel footprints): the indirect term is smooth at that scale.
const SHARE_DISTANCE: f32 = 0.01;

/// Recent visibility clusters a new hemisphere may join (one shadow ray each, at most).
const RECENT_CLUSTERS: usize = 4;

/// A super-cell's salt for the stratum rotation (distinct from the samplers' salts).
fn mix_supercell(sc: usize) -> u64 {
    (sc as u64).wrapping_mul(0xd1b5_4a32_d192_ed03) ^ 0x5851_f42d_4c95_7f2d
}

/// What one camera sample produced.
struct SampleResult {
    radiance: Vec3A,
    cells_traced: u32,
    /// Fraction of the hemisphere's super-cells filled from the cache (0 without a hemisphere).
    hit_fraction: f32,
    /// The denoiser's features of the first diffuse hit (zero if the sample never reaches one).
    aux: Aux,
    /// Deferred resolution: the hemisphere's entry in `hemis` and the weight (throughput ×
    /// albedo) its terms enter this sample with.
    deferred: Option<(usize, Vec3A)>,
}

pub fn render_tile(scene: &Scene, settings: &RenderSettings, rect: Rect) -> TileOutput {
    match settings.reuse {
        Reuse::Control => return control::render_tile(scene, settings, rect),
        Reuse::Restir => return restir::render_tile(scene, settings, rect),
        Reuse::Paper => {}
    }
    render_tile_carrying(scene, settings, rect, temporal::Carried::default(), false).0
}

/// The tile, each stratum's walk starting from `carried`'s state of it (else an empty cache),
/// and, when the caller will `keep` them ([`temporal`]'s next frame), the strata's states at
/// the end; otherwise nothing is kept and the tile is what it always was.
fn render_tile_carrying(
    scene: &Scene,
    settings: &RenderSettings,
    rect: Rect,
    mut carried: temporal::Carried,
    keep: bool,
) -> (TileOutput, temporal::Carried) {
    let start = Instant::now();
    let (width, height) = settings.resolve_size(scene);
    let camera = scene.view(settings);
    let grid = CellGrid { nz: settings.cells_z, nphi: settings.cells_phi, s: settings.supercell };
    let mut st = TileState {
        scene,
        settings,
        grid,
        cache: Cache::new(settings.cache_capacity() as usize),
        buf: CellBuffer::new(grid.cells(), settings.cache_capacity() as usize),
        sc_sum: vec![Vec3A::ZERO; grid.supercells()],
        sc_count: vec![0; grid.supercells()],
        cell_supercell: (0..grid.cells() as u32).map(|c| grid.supercell_of(c / grid.nphi, c % grid.nphi) as u32).collect(),
        tracer: PathTracer { scene, max_depth: settings.hemi_depth() },
        stats: RenderStats::default(),
        far: 1e4 * scene.bvh.cwbvh.total_aabb.diagonal().length().max(1.0),
        clusters: Vec::with_capacity(RECENT_CLUSTERS + 1),
        next_cluster: carried.next_cluster,
        pixel_hemispheres: Vec::new(),
        deferred: settings.refine_every > 0,
        film_origin: (rect.x, rect.y),
        film_width: rect.w,
        stratum: 0,
        tile_salt: crate::sampling::mix64(((rect.x as u64) << 32) | rect.y as u64),
        strata: if settings.stratify_interleave { settings.interleave.max(1) } else { 1 },
        points: refine::Points::new(settings.refine_every, settings.light_removal == LightRemoval::Clip),
        pool: Vec::new(),
        hemis: Vec::new(),
        frame_pixels: width as u64 * height as u64,
        bias_probes: if settings.progressive() { settings.bias_probes } else { 0 },
        probing: false,
        probe_part: (1, 0),
    };
    let spp = settings.spp();
    let mut film = Film::new(rect, &CHANNELS);
    // K×K interleaved caches (Keller & Heidrich 2001): each sub-lattice of the tile (pixels
    // with the same (x mod K, y mod K) relative to the tile) is walked on its own with a fresh
    // cache, so neighbouring pixels draw on independent cached paths and the error a cached
    // path leaves is spread over a K-pixel pattern rather than a tile-sized blotch.
    let k = settings.interleave.max(1);
    let mut kept = temporal::Carried::default();
    for (ky, kx) in (0..k.min(rect.h)).flat_map(|ky| (0..k.min(rect.w)).map(move |kx| (ky, kx))) {
        st.stratum = ky * k + kx;
        if let Some(s) = carried.take(st.stratum as usize) {
            (st.cache, st.clusters) = (s.cache, s.clusters);
        } else if kx > 0 || ky > 0 || keep {
            st.cache = Cache::new(settings.cache_capacity() as usize);
            st.clusters.clear();
        }
        let sub = Rect { x: 0, y: 0, w: (rect.w - kx).div_ceil(k), h: (rect.h - ky).div_ceil(k) };
        for (i, j) in walk::order(sub, settings.walk) {
            let (x, y) = (rect.x + kx + i * k, rect.y + ky + j * k);
            st.shade_pixel(&mut film, &camera, x, y, spp, width, height);
        }
        if keep {
            let cache = std::mem::replace(&mut st.cache, Cache::new(0));
            kept.put(st.stratum as usize, temporal::Stratum { cache, clusters: std::mem::take(&mut st.clusters) });
        }
    }
    kept.next_cluster = st.next_cluster;
    if st.deferred {
        // Every pixel takes the final mean of each point it used (the RGB written so far is
        // the pixel's own part: emission, direct light, uncached cells).
        let t = Instant::now();
        let mut sums: Vec<DVec3> =
            (0..rect.area()).map(|i| DVec3::from_array([0, 1, 2].map(|c| film.channels[c].data[i] as f64))).collect();
        refine::resolve(&st.points.values(), &st.pool, &st.hemis, &mut sums);
        for (i, v) in sums.iter().enumerate() {
            for (c, x) in v.to_array().into_iter().enumerate() {
                film.channels[c].data[i] = x as f32;
            }
        }
        st.stats.tracing_seconds += t.elapsed().as_secs_f64();
    }
    // A probe pixel holds its cache-free value so far; it becomes the difference (cached −
    // cache-free), now that the cached value is final.
    if st.bias_probes > 0 {
        for i in 0..rect.area() {
            if film.channels[BIAS_FIRST + 3].data[i] > 0.0 {
                for c in 0..3 {
                    film.channels[BIAS_FIRST + c].data[i] = film.channels[c].data[i] - film.channels[BIAS_FIRST + c].data[i];
                }
            }
        }
    }
    let mut stats = st.stats;
    stats.pixels = rect.area() as u64;
    stats.samples = stats.pixels * spp as u64;
    let total = start.elapsed().as_secs_f64();
    stats.other_seconds = (total - stats.projection_seconds - stats.tracing_seconds).max(0.0);
    (TileOutput { film, stats }, kept)
}

impl TileState<'_> {
    /// Camera sample `s` of pixel (x, y): its jittered ray, shaded.
    fn camera_sample(&mut self, camera: &Camera, x: u32, y: u32, s: u32, width: u32, height: u32) -> SampleResult {
        let (o, d, _) = camera.pixel_ray(self.settings.seed, width, height, x, y, s);
        self.sample(o, d, (x, y, s))
    }

    /// All camera samples of pixel (x, y), averaged into the film.
    fn shade_pixel(&mut self, film: &mut Film, camera: &Camera, x: u32, y: u32, spp: u32, width: u32, height: u32) {
        let settings = self.settings;
        let mut sum = DVec3::ZERO;
        let (mut traced, mut hit) = (0u64, 0.0f64);
        let mut aux = AuxSum::default();
        self.pixel_hemispheres.clear();
        for s in 0..spp {
            let r = self.camera_sample(camera, x, y, s, width, height);
            if r.radiance.is_finite() {
                sum += r.radiance.as_dvec3();
                if let Some((h, w)) = r.deferred {
                    self.hemis[h].weight += w / spp as f32;
                }
            }
            traced += r.cells_traced as u64;
            hit += r.hit_fraction as f64;
            aux.add(r.aux);
        }
        let inv = 1.0 / spp as f64;
        if is_bias_probe(x, y, self.frame_pixels, self.bias_probes) {
            // The same camera samples and direct light, each sample with its own hemisphere
            // and no cache: an unbiased value of the pixel, so the difference from the cached
            // one is the error of reuse, hemisphere sharing's included. To cost one hemisphere
            // per pixel rather than one per sample, sample s traces only the super-cells of
            // part (s + r) mod spp of a partition into spp parts (r random per pixel and pass),
            // weighted by spp: each super-cell is in with probability 1/spp, so still unbiased.
            self.probing = true;
            let rot = (crate::sampling::mix64(settings.seed ^ ((x as u64) << 32 | y as u64) ^ 0x2545_f491_4f6c_dd1d) % spp as u64) as u32;
            let mut probe = DVec3::ZERO;
            for s in 0..spp {
                self.probe_part = (spp, (s + rot) % spp);
                let r = self.camera_sample(camera, x, y, s, width, height);
                if r.radiance.is_finite() {
                    probe += r.radiance.as_dvec3();
                }
            }
            self.probing = false;
            for (c, v) in probe.to_array().into_iter().enumerate() {
                film.set(BIAS_FIRST + c, x, y, (v * inv) as f32);
            }
            film.set(BIAS_FIRST + 3, x, y, 1.0);
        }
        film.set(0, x, y, (sum.x * inv) as f32);
        film.set(1, x, y, (sum.y * inv) as f32);
        film.set(2, x, y, (sum.z * inv) as f32);
        film.set(3, x, y, (hit * inv) as f32);
        film.set(4, x, y, (traced as f64 * inv) as f32);
        aux.write(film, AUX_FIRST, x, y, spp);
    }

    /// One camera sample: follow the camera ray through mirrors to the first diffuse hit, then
    /// emission + explicit direct light + the hemisphere's indirect term (paper §1: "a perfect
    /// mirror ... would require us to perform the ambient calculations for the second-generation
    /// rays after having reflected off the mirror").
    fn sample(&mut self, o: Vec3A, d: Vec3A, key: (u32, u32, u32)) -> SampleResult {
        let scene = self.scene;
        let (si, beta, l, travelled, aux) = match to_first_diffuse(scene, o, d, self.settings.max_depth, &mut self.stats.rays) {
            CameraPath::Ended(radiance, aux) => {
                return SampleResult { radiance, cells_traced: 0, hit_fraction: 0.0, aux, deferred: None };
            }
            CameraPath::Diffuse { si, beta, l, travelled, aux } => (si, beta, l, travelled, aux),
        };
        let t0 = Instant::now();
        let mut ds = Sampler::new(self.settings.seed, key.0, key.1, key.2, Stream::Direct);
        let direct = direct_at(scene, &si, self.settings.shadow_rays_per_sample(), &mut ds, &mut self.stats.rays);
        self.stats.tracing_seconds += t0.elapsed().as_secs_f64();
        let shared = (self.settings.share_hemispheres && !self.probing).then(|| {
            self.pixel_hemispheres
                .iter()
                .find(|(p, n, m, _, _)| *m == si.material && n.dot(si.n) > 0.999 && (*p - si.p).length() < SHARE_DISTANCE * travelled)
        });
        let (indirect, traced, hit_fraction, h) = match shared.flatten() {
            Some(&(_, _, _, indirect, h)) => (indirect, 0, 1.0, h),
            None => {
                let hs = Sampler::new(self.settings.seed, key.0, key.1, key.2, Stream::Hemisphere);
                let start = self.pool.len() as u32;
                let r = self.hemisphere(&si, hs);
                let h = self.hemis.len();
                if self.deferred && !self.probing {
                    let pixel = (key.1 - self.film_origin.1) * self.film_width + (key.0 - self.film_origin.0);
                    let end = self.pool.len() as u32;
                    self.hemis.push(refine::HemiTerms { pixel, weight: Vec3A::ZERO, start, end });
                }
                self.pixel_hemispheres.push((si.p, si.n, si.material, r.0, h));
                (r.0, r.1, r.2, h)
            }
        };
        let deferred = (self.deferred && !self.probing).then_some((h, beta * si.albedo));
        SampleResult { radiance: l + beta * si.albedo * (direct * FRAC_1_PI + indirect), cells_traced: traced, hit_fraction, aux, deferred }
    }
}
