//! Direct light: sampling points on emitters and punctual lights from a shading point.
//!
//! ESTIMATOR.md "Direct light": for an emissive triangle set of area A and radiance Le, with N
//! stratified points y_k,  L_direct(x) = (ρ/π)(A/N) Σ_k Le V(x, y_k) cos θ_x cos θ_y / |x − y_k|²
//! (front face only); a point or spot light of radiant intensity I adds (ρ/π) I V cos θ_x / r².

use crate::bvh::{Bvh, offset_origin};
use crate::sampling::{Sampler, stratum_2d, uniform_triangle};
use crate::scene::{Light, Scene};
use crate::stats::RayCounts;
use glam::{Vec2, Vec3A};

/// One sampled connection from a shading point to a light.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction from the shading point toward the light.
    pub wi: Vec3A,
    pub dist: f32,
    /// Incident radiance (area light) or intensity / r² (punctual) before visibility.
    pub li: Vec3A,
    /// Solid-angle density of this direction for area lights; 1 for punctual (delta) lights.
    pub pdf: f32,
    pub delta: bool,
    /// The sampled point on the light (the shadow ray's far end; it stops just short of it).
    pub target: Vec3A,
}

/// Samples a point on light `light` as seen from `p`, from `u` ∈ [0,1)².
#[inline]
pub fn sample_light(scene: &Scene, light: &Light, p: Vec3A, u: Vec2) -> Option<LightSample> {
    match light {
        Light::Area { triangles, cdf, area, radiance } => {
            // Choose a triangle by area with u.x, then reuse the remainder of u.x inside it so
            // stratification of u carries over onto the emitter.
            let target = u.x * area;
            let i = cdf.partition_point(|&c| c <= target).min(cdf.len() - 1);
            let lo = if i == 0 { 0.0 } else { cdf[i - 1] };
            let ux = ((target - lo) / (cdf[i] - lo)).clamp(0.0, 0.999_999_94);
            let prim = triangles[i] as usize;
            let tri = &scene.bvh.tris[prim];
            let (b1, b2) = uniform_triangle(Vec2::new(ux, u.y));
            let (v0, v1, v2) = (tri.v0, tri.v0 - tri.e1, tri.v0 + tri.e2);
            let y = v0 * (1.0 - b1 - b2) + v1 * b1 + v2 * b2;
            let n_y = scene.triangles[prim].normal;
            let d = y - p;
            let dist2 = d.length_squared();
            if dist2 <= 0.0 {
                return None;
            }
            let dist = dist2.sqrt();
            let wi = d / dist;
            let cos_y = -wi.dot(n_y);
            if cos_y <= 0.0 {
                return None; // emitters shine from their front face only
            }
            Some(LightSample { wi, dist, li: *radiance, pdf: dist2 / (cos_y * area), delta: false, target: y })
        }
        Light::Point { position, intensity } => {
            let d = *position - p;
            let dist2 = d.length_squared();
            let dist = dist2.sqrt();
            (dist > 0.0).then(|| LightSample { wi: d / dist, dist, li: *intensity / dist2, pdf: 1.0, delta: true, target: *position })
        }
        Light::Spot { position, direction, cos_outer, intensity } => {
            let d = *position - p;
            let dist2 = d.length_squared();
            let dist = dist2.sqrt();
            if dist <= 0.0 {
                return None;
            }
            let wi = d / dist;
            (-wi.dot(*direction) >= *cos_outer).then(|| LightSample {
                wi,
                dist,
                li: *intensity / dist2,
                pdf: 1.0,
                delta: true,
                target: *position,
            })
        }
    }
}

/// Solid-angle density with which [`sample_light`] (after power-proportional light choice)
/// generates the direction from `p` to point `y` on area-light triangle `prim`.
#[inline]
pub fn area_light_pdf(scene: &Scene, prim: u32, p: Vec3A, y: Vec3A) -> f32 {
    let info = &scene.triangles[prim as usize];
    let Light::Area { area, .. } = &scene.lights[info.light as usize] else {
        return 0.0;
    };
    let d = y - p;
    let dist2 = d.length_squared();
    let cos_y = (-d.dot(info.normal) / dist2.sqrt()).abs();
    if cos_y <= 0.0 {
        return 0.0;
    }
    scene.light_pmf(info.light as usize) * dist2 / (cos_y * area)
}

/// Is the shadow segment from `p` (normal `n`) to the light sample unblocked?
#[inline]
pub fn visible(bvh: &Bvh, p: Vec3A, n: Vec3A, s: &LightSample, rays: &mut RayCounts) -> bool {
    rays.shadow += 1;
    let o = offset_origin(p, n, s.wi);
    let d = s.target - o;
    let dist = d.length();
    // Stop just short of the light's surface so the emitter itself never counts as a blocker.
    !bvh.occluded(o, d / dist, dist * (1.0 - 1e-4) - 1e-5)
}

/// The stratified explicit estimate of direct light at a diffuse point: the sum over lights of
/// ∫ Le V cos θ_x dω (irradiance-like; multiply by ρ/π for radiance), with `per_light` shadow
/// rays per area light on a jittered grid over its area and one per punctual light. `cos_x`
/// gives the cosine at the point for a direction to the light (the shading normal's, or zero
/// below the geometric surface); `n`, the geometric normal, offsets the shadow rays.
pub fn direct_stratified(
    scene: &Scene,
    p: Vec3A,
    n: Vec3A,
    cos_x: impl Fn(Vec3A) -> f32,
    per_light: u32,
    sampler: &mut Sampler,
    rays: &mut RayCounts,
) -> Vec3A {
    let mut sum = Vec3A::ZERO;
    for light in &scene.lights {
        let n_samples = if light.is_delta() { 1 } else { per_light.max(1) };
        let mut acc = Vec3A::ZERO;
        for k in 0..n_samples {
            let u = stratum_2d(k, n_samples, sampler.next_2d());
            let Some(s) = sample_light(scene, light, p, u) else {
                continue;
            };
            let cos_x = cos_x(s.wi);
            if cos_x <= 0.0 || !visible(&scene.bvh, p, n, &s, rays) {
                continue;
            }
            acc += s.li * (cos_x / s.pdf);
        }
        sum += acc / n_samples as f32;
    }
    sum
}
