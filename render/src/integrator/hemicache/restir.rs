//! Spatial resampling reuse (`--reuse restir`): every camera sample traces its own first diffuse
//! hit x, the direct light there and one cosine-sampled indirect path x → y with its radiance
//! L(y), exactly as `--reuse control` and the path tracer's first bounce do; then it resamples
//! one winner among its own y and the y's of a few random neighbouring pixels of the tile,
//! reconnected to x ([`super::reconnection`]), and shadow-tests only that winner.
//!
//! The estimator is the multi-sample MIS sum of GRIS (Lin et al. 2022, "Generalized Resampled
//! Importance Sampling"), one domain per pixel sample: the canonical c (x itself) and M
//! neighbours i (chosen by a test on the vertices alone, [`reconnection::similar`]),
//!
//!   I(x) = Σ_j m_j(y_j) f(y_j) / p_j(y_j),     f(y) = (ρ/π) L(y) c_x(y) G(x, y) V(x, y),
//!
//! with p_j the area density of domain j's bounce (visibility included: it is the first hit),
//! and the defensive pairwise MIS weights of Bitterli's thesis (2022, §9.1.3; ReSTIR PT uses
//! them), which need each neighbour's density only at the canonical sample and the canonical's
//! only at each neighbour's, never neighbour against neighbour:
//!
//!   m_c(y) = (1 + Σ_i p_c/(p_c + p_i)) / (M + 1),     m_i(y) = p_i/(p_c + p_i) / (M + 1).
//!
//! They sum to one wherever p_c > 0, and c covers f, so I(x) is unbiased. Rather than tracing
//! a shadow ray per term, one term Y is drawn with probability w̃_Y / Σ w̃ (resampled importance
//! sampling, Talbot 2005) and I(x) ≈ m_Y f(Y) / p_Y(Y) · Σ w̃ / w̃_Y: unbiased for the sum for
//! any positive w̃. w̃ uses the weights with visibility left out (m̃, from unshadowed
//! densities) and the target p̂ = luminance(ρ L c_x G / π). Then only the winner needs rays:
//! a neighbour's y_i needs V(x, y_i) (f's visibility; p_c's is the same ray, so m_i = m̃_i when
//! it is visible); x's own y_c is visible by construction, and m_c needs V(q_i, y_c) for the
//! neighbours whose unshadowed p_i(y_c) > 0. Expected rays per sample: 1 + P(c wins)(M − 1).
//!
//! Samples whose bounce escaped or hit a mirror are not reconnectable (their radiance depends
//! on the direction), so no neighbour ever produces one: for them m_c = 1 and their term is
//! ρ L as in the path tracer. Neighbours are M = [`NEIGHBOURS`] random offsets within
//! [`RADIUS`] pixels, drawn per pixel and pass from the pixel's own stream, inside the tile:
//! the estimate depends only on (scene, settings, tile, pass), and two pixels share a reused
//! sample only by chance, so what reuse leaves is noise, not blotches. Direct light is the
//! same stratified estimate as the other reuse rules ([`crate::direct`]).

use super::camera_path::{CameraPath, bounce, to_first_diffuse};
use super::reconnection::{self, Vertex, area_pdf, valid};
use super::{AUX_FIRST, CHANNELS};
use crate::denoise::aux::{Aux, AuxSum};
use crate::film::Film;
use crate::integrator::path::PathTracer;
use crate::integrator::{TileOutput, direct_at};
use crate::rect::Rect;
use crate::sampling::{Frame, Sampler, Stream};
use crate::scene::{MaterialKind, Scene, luminance};
use crate::settings::RenderSettings;
use crate::stats::RenderStats;
use glam::{DVec3, Vec3A};
use std::f32::consts::{FRAC_1_PI, TAU};
use std::time::Instant;

/// Neighbour candidates drawn per camera sample (ReSTIR GI uses a handful).
pub const NEIGHBOURS: usize = 4;
/// Radius in pixels of the disc they are drawn from.
pub const RADIUS: f32 = 8.0;
/// The salt of the neighbour-selection stream (a fork of the hemisphere stream).
const SALT: u64 = 0x5e57_1a9c_0ffe_e001;

/// One camera sample before reuse.
#[derive(Clone, Copy, Debug)]
struct Record {
    /// Everything but the indirect term: emission along the camera path and direct light.
    base: Vec3A,
    /// Camera-path throughput to x: the indirect term enters as base + weight · I.
    weight: Vec3A,
    aux: Aux,
    bounce: Option<Bounce>,
}

/// The first diffuse hit x and its one indirect sample.
#[derive(Clone, Copy, Debug)]
struct Bounce {
    x: Vertex,
    albedo: Vec3A,
    /// Path-traced radiance arriving at x from the bounce (NEE-sampled emitters at y left out).
    l: Vec3A,
    /// The bounce's hit y and its arrival-side normal, when y is diffuse (reconnectable).
    y: Option<(Vec3A, Vec3A)>,
}

/// Counters of the reuse phase (reported in the tile's stats).
#[derive(Default)]
struct Counts {
    domains: u64,
    offered: u64,
}

/// Renders `rect`: every sample's own path first, then each sample's resampled indirect term.
pub fn render_tile(scene: &Scene, settings: &RenderSettings, rect: Rect) -> TileOutput {
    let start = Instant::now();
    let (width, height) = settings.resolve_size(scene);
    let camera = scene.view(settings);
    let spp = settings.spp() as usize;
    let tracer = PathTracer { scene, max_depth: settings.hemi_depth() };
    let mut stats = RenderStats::default();
    let t = Instant::now();
    let mut records = Vec::with_capacity(rect.area() * spp);
    for y in rect.y..rect.y + rect.h {
        for x in rect.x..rect.x + rect.w {
            for s in 0..spp as u32 {
                let (o, d, _) = camera.pixel_ray(settings.seed, width, height, x, y, s);
                records.push(trace_sample(&tracer, settings, o, d, (x, y, s), &mut stats));
            }
        }
    }
    stats.tracing_seconds += t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut film = Film::new(rect, &CHANNELS);
    let mut counts = Counts::default();
    for y in rect.y..rect.y + rect.h {
        for x in rect.x..rect.x + rect.w {
            let (mut sum, mut filled) = (DVec3::ZERO, 0.0f64);
            let mut aux = AuxSum::default();
            for s in 0..spp as u32 {
                let i = ((y - rect.y) * rect.w + (x - rect.x)) as usize * spp + s as usize;
                let r = &records[i];
                let mut l = r.base;
                if let Some(b) = &r.bounce {
                    let (indirect, m) = resample(scene, settings, rect, &records, spp, (x, y, s), b, &mut stats, &mut counts);
                    l += r.weight * indirect;
                    filled += m as f64 / NEIGHBOURS as f64;
                }
                if l.is_finite() {
                    sum += l.as_dvec3();
                }
                aux.add(r.aux);
            }
            let inv = 1.0 / spp as f64;
            for (c, v) in (sum * inv).to_array().into_iter().enumerate() {
                film.set(c, x, y, v as f32);
            }
            film.set(3, x, y, (filled * inv) as f32);
            film.set(4, x, y, 1.0);
            aux.write(&mut film, AUX_FIRST, x, y, spp as u32);
        }
    }
    // The reuse phase's seconds are reported as the "projection" (its shadow rays are in
    // rays.shadow with the direct light's).
    stats.projection_seconds += t.elapsed().as_secs_f64();
    stats.supercells_total += counts.domains;
    stats.supercells_from_cache += counts.offered;
    stats.points_projected += counts.offered;
    stats.pixels = rect.area() as u64;
    stats.samples = stats.pixels * spp as u64;
    stats.other_seconds = (start.elapsed().as_secs_f64() - stats.projection_seconds - stats.tracing_seconds).max(0.0);
    TileOutput { film, stats }
}

/// The camera path through mirrors to the first diffuse hit x, direct light there and one
/// cosine-sampled bounce (the streams and draws of `--reuse control`).
fn trace_sample(
    tracer: &PathTracer,
    settings: &RenderSettings,
    o: Vec3A,
    d: Vec3A,
    key: (u32, u32, u32),
    stats: &mut RenderStats,
) -> Record {
    let scene = tracer.scene;
    let (si, beta, l, depth, aux) = match to_first_diffuse(scene, o, d, settings.max_depth, &mut stats.rays) {
        CameraPath::Ended(base, aux) => return Record { base, weight: Vec3A::ZERO, aux, bounce: None },
        CameraPath::Diffuse { si, beta, l, travelled, aux } => (si, beta, l, travelled, aux),
    };
    let mut ds = Sampler::new(settings.seed, key.0, key.1, key.2, Stream::Direct);
    let direct = direct_at(scene, &si, settings.shadow_rays_per_sample(), &mut ds, &mut stats.rays);
    let (_, _, lw, first_hit) = bounce(tracer, &si, &Frame::new(si.ns), settings.seed, key, &mut stats.rays);
    let y = match first_hit {
        Some(h) if h.material(scene).kind == MaterialKind::Diffuse => Some((h.p, h.n)),
        _ => None,
    };
    stats.hemispheres += 1;
    let x = Vertex { p: si.p, n: si.n, ns: si.ns, depth };
    Record { base: l + beta * si.albedo * direct * FRAC_1_PI, weight: beta, aux, bounce: Some(Bounce { x, albedo: si.albedo, l: lw, y }) }
}

/// The resampled indirect term ρ/π ∫ L c G V dA at sample `key`'s x (module doc), and the
/// number of neighbour domains it had.
#[allow(clippy::too_many_arguments)]
fn resample(
    scene: &Scene,
    settings: &RenderSettings,
    rect: Rect,
    records: &[Record],
    spp: usize,
    key: (u32, u32, u32),
    b: &Bounce,
    stats: &mut RenderStats,
    counts: &mut Counts,
) -> (Vec3A, usize) {
    let x = &b.x;
    // The neighbour domains: random offsets in a disc, inside the tile, similar vertices.
    let mut rs = Sampler::new(settings.seed, key.0, key.1, key.2, Stream::Hemisphere).fork(SALT);
    let mut domains: [&Bounce; NEIGHBOURS] = [b; NEIGHBOURS];
    let mut m = 0;
    for _ in 0..NEIGHBOURS {
        let u = rs.next_2d();
        let (r, a) = (RADIUS * u.x.sqrt(), TAU * u.y);
        let (qx, qy) = (key.0 as i64 + (r * a.cos()).round() as i64, key.1 as i64 + (r * a.sin()).round() as i64);
        let inside = qx >= rect.x as i64 && qy >= rect.y as i64 && qx < (rect.x + rect.w) as i64 && qy < (rect.y + rect.h) as i64;
        if !inside || (qx, qy) == (key.0 as i64, key.1 as i64) {
            continue;
        }
        let j = ((qy as u32 - rect.y) * rect.w + (qx as u32 - rect.x)) as usize * spp + key.2 as usize;
        // The same neighbour drawn twice is one domain (a record's bounce is where it lies).
        let Some(q) = records[j].bounce.as_ref() else { continue };
        if !domains[..m].iter().any(|&d| std::ptr::eq(d, q)) && reconnection::similar(x, &q.x) {
            domains[m] = q;
            m += 1;
        }
    }
    counts.domains += NEIGHBOURS as u64;
    counts.offered += m as u64;
    let norm = 1.0 / (m as f32 + 1.0);
    let own = b.albedo * b.l;
    // A bounce that cannot be reconnected is x's alone (m_c = 1): its term as the path tracer's.
    let Some((yc, nc)) = b.y else {
        return (own + resample_neighbours(scene, b, &domains[..m], norm, None, &mut rs, stats), m);
    };
    // The canonical sample's unshadowed densities from each neighbour, and m̃_c.
    let pc = area_pdf(x, yc, nc);
    let mut pi = [0.0f32; NEIGHBOURS];
    for (k, q) in domains[..m].iter().enumerate() {
        pi[k] = if valid(x.p, q.x.p, yc) { area_pdf(&q.x, yc, nc) } else { 0.0 };
    }
    let mc_tilde = mis_canonical(pc, &pi[..m], norm);
    let canonical = Canonical { wc: mc_tilde * luminance(own), mc_tilde, pc, pi, yc, nc };
    (resample_neighbours(scene, b, &domains[..m], norm, Some(&canonical), &mut rs, stats), m)
}

/// The canonical sample's pairwise MIS weight m_c (module doc) from x's density `pc` at y_c and
/// the neighbours' densities `pi` there; `norm` is 1 / (M + 1).
fn mis_canonical(pc: f32, pi: &[f32], norm: f32) -> f32 {
    (1.0 + pi.iter().map(|&p| if pc + p > 0.0 { pc / (pc + p) } else { 1.0 }).sum::<f32>()) * norm
}

/// The unshadowed canonical candidate.
struct Canonical {
    /// Its resampling weight w̃_c = m̃_c p̂(y_c) / p_c(y_c).
    wc: f32,
    /// m̃_c: the MIS weight with visibility left out.
    mc_tilde: f32,
    /// x's density at y_c, and each neighbour's (unshadowed).
    pc: f32,
    pi: [f32; NEIGHBOURS],
    /// y_c and its normal.
    yc: Vec3A,
    nc: Vec3A,
}

/// Draws one of the canonical candidate (when there is one) and the neighbours' reconnected
/// ones, shadow-tests it and returns ρ/π ∫ L c G V dA's resampled estimate (module doc).
fn resample_neighbours(
    scene: &Scene,
    b: &Bounce,
    domains: &[&Bounce],
    norm: f32,
    canonical: Option<&Canonical>,
    rs: &mut Sampler,
    stats: &mut RenderStats,
) -> Vec3A {
    let x = &b.x;
    let mut w = [0.0f32; NEIGHBOURS];
    let mut total = canonical.map_or(0.0, |c| c.wc);
    for (k, q) in domains.iter().enumerate() {
        let Some((y, ny)) = q.y else { continue };
        if !valid(x.p, q.x.p, y) {
            continue;
        }
        let (pc, pq) = (area_pdf(x, y, ny), area_pdf(&q.x, y, ny));
        if pc <= 0.0 || pq <= 0.0 {
            continue;
        }
        // w̃_i = m̃_i p̂(y_i) / p_i(y_i) with p̂ = lum(ρ L) · p_c (p_c = c_x G / π).
        w[k] = luminance(b.albedo * q.l) * pc / (pc + pq) * norm;
        total += w[k];
    }
    if total <= 0.0 || !total.is_finite() {
        return Vec3A::ZERO;
    }
    let mut u = rs.next_f32() * total;
    for (k, q) in domains.iter().enumerate() {
        if w[k] <= 0.0 {
            continue;
        }
        if u < w[k] {
            let (y, ny) = q.y.expect("weighted candidates are reconnectable");
            if !reconnection::unoccluded(&scene.bvh, x, y, ny, &mut stats.rays) {
                return Vec3A::ZERO;
            }
            let f = b.albedo * q.l;
            return f * (total / luminance(f).max(f32::MIN_POSITIVE));
        }
        u -= w[k];
    }
    // The canonical sample won: m_c with the neighbours' visibility of y_c.
    let Some(c) = canonical else { return Vec3A::ZERO };
    let mut pi = c.pi;
    for (k, q) in domains.iter().enumerate() {
        if pi[k] > 0.0 && !reconnection::unoccluded(&scene.bvh, &q.x, c.yc, c.nc, &mut stats.rays) {
            pi[k] = 0.0;
        }
    }
    let mc = mis_canonical(c.pc, &pi[..domains.len()], norm);
    let f = b.albedo * b.l;
    if luminance(f) <= 0.0 {
        return Vec3A::ZERO;
    }
    f * (mc / c.mc_tilde * total / luminance(f))
}
