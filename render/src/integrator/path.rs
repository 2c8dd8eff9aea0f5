//! Path tracing with next-event estimation on every light, MIS (power heuristic) against BSDF
//! sampling for emitter hits, cosine-weighted diffuse sampling, perfect mirrors and Russian
//! roulette. `max_depth` counts path segments as Mitsuba does: 1 sees emitters only, 2 adds
//! direct light, 64 (the default) matches the reference.

use super::TileOutput;
use super::{Interaction, power_heuristic, reflect};
use crate::bvh::offset_origin;
use crate::denoise::aux::{Aux, AuxSum};
use crate::direct::{area_light_pdf, sample_light, visible};
use crate::film::Film;
use crate::rect::Rect;
use crate::sampling::{Frame, Sampler, cosine_hemisphere};
use crate::scene::{MaterialKind, NO_LIGHT, Scene};
use crate::settings::RenderSettings;
use crate::stats::{RayCounts, RenderStats};
use glam::Vec3A;
use std::f32::consts::FRAC_1_PI;
use std::time::Instant;

/// Russian roulette starts after this many segments (Mitsuba's rr_depth = 5).
pub const RR_DEPTH: u32 = 5;

/// The path tracer's film: radiance, the sample count of each pixel and the denoiser's
/// features ([`crate::denoise::aux::AUX_CHANNELS`], from channel [`AUX_FIRST`] on).
pub const CHANNELS: [&str; 10] = ["R", "G", "B", "samples", "albedo.R", "albedo.G", "albedo.B", "normal.X", "normal.Y", "normal.Z"];
/// Index of the first auxiliary (denoiser feature) channel.
pub const AUX_FIRST: usize = 4;

#[derive(Clone, Copy, Debug)]
pub struct PathTracer<'a> {
    pub scene: &'a Scene,
    pub max_depth: u32,
}

/// What the first segment of a traced path is, for ray accounting and emission handling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FirstSegment {
    /// A camera ray: emission at its hit counts fully.
    Camera,
    /// A hemisphere cell ray (hemicache): the hit point's own emission is left out, because
    /// the explicit direct-light estimate at the hemisphere's centre already counts it.
    CellExcludingEmission,
    /// A hemisphere cell ray that keeps emission (the paper's clip-to-1 mode clips it later).
    CellIncludingEmission,
}

/// The result of tracing one path: its radiance and, when the first segment hit something,
/// that hit (the hemicache caches it).
#[derive(Clone, Copy, Debug)]
pub struct Traced {
    pub radiance: Vec3A,
    pub first_hit: Option<Interaction>,
}

impl<'a> PathTracer<'a> {
    /// Radiance arriving at `origin` from direction `dir`, estimated by one path of at most
    /// `self.max_depth` segments.
    pub fn trace(&self, origin: Vec3A, dir: Vec3A, first: FirstSegment, sampler: &mut Sampler, rays: &mut RayCounts) -> Traced {
        self.trace_with(origin, dir, None, first, sampler, rays)
    }

    /// [`PathTracer::trace`] with the first segment's hit already known (`Some(None)`: it
    /// escaped), so several paths can continue from one cell ray's hit point without casting
    /// that ray again.
    pub fn trace_with(
        &self,
        origin: Vec3A,
        dir: Vec3A,
        known_first: Option<Option<crate::bvh::Hit>>,
        first: FirstSegment,
        sampler: &mut Sampler,
        rays: &mut RayCounts,
    ) -> Traced {
        self.trace_full(origin, dir, known_first, first, sampler, rays, None)
    }

    /// A camera path, with the denoiser's features of its first non-mirror hit.
    pub fn trace_camera(&self, origin: Vec3A, dir: Vec3A, sampler: &mut Sampler, rays: &mut RayCounts) -> (Traced, Aux) {
        let mut aux = Aux::default();
        let t = self.trace_full(origin, dir, None, FirstSegment::Camera, sampler, rays, Some(&mut aux));
        (t, aux)
    }

    /// The path tracer; `aux`, when given, receives the features of the first hit that is not
    /// a mirror (and stays zero if the path escapes or ends before one).
    #[allow(clippy::too_many_arguments)]
    fn trace_full(
        &self,
        origin: Vec3A,
        dir: Vec3A,
        known_first: Option<Option<crate::bvh::Hit>>,
        first: FirstSegment,
        sampler: &mut Sampler,
        rays: &mut RayCounts,
        mut aux: Option<&mut Aux>,
    ) -> Traced {
        let scene = self.scene;
        let mut l = Vec3A::ZERO;
        let mut beta = Vec3A::ONE;
        let (mut o, mut d) = (origin, dir);
        // Density of the BSDF sample that produced the current ray; None after a delta
        // (camera, mirror) event, where emission is taken without MIS.
        let mut bsdf_pdf: Option<f32> = None;
        let mut prev_p = origin;
        let mut first_hit = None;
        for depth in 0..self.max_depth {
            let hit = match (depth, known_first) {
                (0, Some(h)) => h,
                _ => {
                    match (depth, first) {
                        (0, FirstSegment::Camera) => rays.camera += 1,
                        (0, _) => rays.hemisphere += 1,
                        _ => rays.path += 1,
                    }
                    scene.bvh.intersect(o, d, f32::INFINITY)
                }
            };
            let Some(hit) = hit else {
                l += beta * scene.background;
                break;
            };
            let si = Interaction::new(scene, o, d, &hit);
            if depth == 0 {
                first_hit = Some(si);
            }
            let mat = si.material(scene);
            // Denoiser features: through mirrors (beta is their reflectance so far) to the
            // first other hit.
            if let Some(a) = aux.take() {
                if mat.kind == MaterialKind::Mirror {
                    aux = Some(a);
                } else {
                    *a = Aux::at(beta, si.albedo, si.ns);
                }
            }
            let le = si.emitted(scene);
            // Only emitters that next-event estimation samples are left out of a cell (a
            // textured emitter is not one of them, so its light stays in the cell).
            let is_light = scene.triangles[si.prim as usize].light != NO_LIGHT;
            if le.max_element() > 0.0 && !(depth == 0 && first == FirstSegment::CellExcludingEmission && is_light) {
                let w = match bsdf_pdf {
                    Some(pdf) if is_light => power_heuristic(pdf, area_light_pdf(scene, si.prim, prev_p, si.p)),
                    _ => 1.0,
                };
                l += beta * le * w;
            }
            if depth + 1 >= self.max_depth {
                break;
            }
            match mat.kind {
                MaterialKind::Mirror => {
                    beta *= si.albedo;
                    d = si.to_upper(reflect(d, si.ns));
                    o = offset_origin(si.p, si.n, d);
                    bsdf_pdf = None;
                }
                MaterialKind::Diffuse => {
                    if si.albedo.max_element() <= 0.0 {
                        break;
                    }
                    // Next-event estimation: every punctual light (a few), then one emitter
                    // chosen by power and one point on it.
                    let f = si.albedo * FRAC_1_PI;
                    for &li in &scene.selection.always {
                        let u = sampler.next_2d();
                        if let Some(s) = sample_light(scene, &scene.lights[li as usize], si.p, u) {
                            let cos = si.cos_light(s.wi);
                            if cos > 0.0 && visible(&scene.bvh, si.p, si.n, &s, rays) {
                                l += beta * f * s.li * cos;
                            }
                        }
                    }
                    if let Some((li, pmf)) = scene.pick_light(sampler.next_f32()) {
                        let u = sampler.next_2d();
                        if let Some(s) = sample_light(scene, &scene.lights[li], si.p, u) {
                            let cos = si.cos_light(s.wi);
                            if cos > 0.0 && visible(&scene.bvh, si.p, si.n, &s, rays) {
                                let light_pdf = pmf * s.pdf;
                                let w = if s.delta { 1.0 } else { power_heuristic(light_pdf, cos * FRAC_1_PI) };
                                l += beta * f * s.li * (cos * w / light_pdf);
                            }
                        }
                    }
                    // BSDF sampling: cosine-weighted, so f·cos/pdf = albedo.
                    let local = cosine_hemisphere(sampler.next_2d());
                    let wi = si.to_upper(Frame::new(si.ns).to_world(local));
                    beta *= si.albedo;
                    bsdf_pdf = Some(local.z * FRAC_1_PI);
                    d = wi;
                    o = offset_origin(si.p, si.n, wi);
                }
            }
            prev_p = si.p;
            if depth + 1 >= RR_DEPTH {
                let q = beta.max_element().min(0.95);
                if sampler.next_f32() >= q {
                    break;
                }
                beta /= q;
            }
        }
        Traced { radiance: l, first_hit }
    }
}

/// Renders `rect` by path tracing `spp` samples per pixel.
pub fn render_tile(scene: &Scene, settings: &RenderSettings, rect: Rect) -> TileOutput {
    let start = Instant::now();
    let (width, height) = settings.resolve_size(scene);
    let spp = settings.spp();
    let tracer = PathTracer { scene, max_depth: settings.max_depth };
    let camera = scene.view(settings);
    let mut film = Film::new(rect, &CHANNELS);
    let mut stats = RenderStats::default();
    for y in rect.y..rect.y + rect.h {
        for x in rect.x..rect.x + rect.w {
            let mut sum = glam::DVec3::ZERO;
            let mut aux = AuxSum::default();
            for s in 0..spp {
                let (o, d, mut sampler) = camera.pixel_ray(settings.seed, width, height, x, y, s);
                let (t, a) = tracer.trace_camera(o, d, &mut sampler, &mut stats.rays);
                aux.add(a);
                let l = t.radiance;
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
            aux.write(&mut film, AUX_FIRST, x, y, spp);
        }
    }
    stats.pixels = rect.area() as u64;
    stats.samples = stats.pixels * spp as u64;
    stats.tracing_seconds = start.elapsed().as_secs_f64();
    TileOutput { film, stats }
}
