//! Integrators: how the radiance of a pixel is estimated.
//!
//! - [`path`]: path tracing with next-event estimation and MIS — the paper's baseline and the
//!   project's reference at high sample counts.
//! - [`hemicache`]: the paper's hemisphere-cache estimator of the ambient term.
//!
//! Both share [`Interaction`] (what a ray hit) and [`path::PathTracer`] (hemicache cells are
//! evaluated by path tracing for a few generations).

pub mod hemicache;
pub mod path;

use crate::bvh::Hit;
use crate::film::Film;
use crate::sampling::Sampler;
use crate::scene::{Material, MaterialKind, Scene};
use crate::stats::RayCounts;
use crate::stats::RenderStats;
use glam::Vec3A;

/// A rendered tile: its pixels and what it took.
#[derive(Clone, Debug)]
pub struct TileOutput {
    pub film: Film,
    pub stats: RenderStats,
}

/// A ray's hit, resolved against the scene.
///
/// Two normals: `n`, the geometric one on the arrival side, decides the side, offsets new rays
/// and is what the hemicache's reuse guards compare; `ns`, the shading normal (interpolated
/// `NORMAL`, normal map), orients the BSDF: cosines and hemisphere frames. Where they disagree,
/// nothing may pass through the surface: `ns` is flipped onto `n`'s side, a sampled direction
/// that falls below the geometric surface is mirrored back above it ([`Interaction::to_upper`],
/// which keeps its energy, so no black facets), and a light below the geometric surface gets
/// no shadow ray (no leaks).
#[derive(Clone, Copy, Debug)]
pub struct Interaction {
    pub p: Vec3A,
    /// Geometric normal of the front face (counter-clockwise winding).
    pub n_front: Vec3A,
    /// The geometric normal on the side the ray arrived from (surfaces reflect on both sides).
    pub n: Vec3A,
    /// The shading normal on the same side as `n` (`ns · n ≥ 0`); equal to `n` on flat faces.
    pub ns: Vec3A,
    /// Albedo / mirror reflectance here, textures and vertex colours applied.
    pub albedo: Vec3A,
    /// Emitted radiance toward the ray's origin (zero on the back face).
    pub emission: Vec3A,
    /// Did the ray arrive at the front (emitting) face?
    pub front: bool,
    pub prim: u32,
    pub material: u32,
    pub t: f32,
}

impl Interaction {
    #[inline]
    pub fn new(scene: &Scene, origin: Vec3A, dir: Vec3A, hit: &Hit) -> Interaction {
        let info = &scene.triangles[hit.prim as usize];
        let b = scene.bvh.barycentrics(origin, dir, hit);
        let p = scene.bvh.point_at(hit.prim, b);
        let front = info.normal.dot(dir) < 0.0;
        let n = if front { info.normal } else { -info.normal };
        let sp = scene.surface(hit.prim, b);
        let ns = if front { sp.ns_front } else { -sp.ns_front };
        Interaction {
            p,
            n_front: info.normal,
            n,
            ns: if ns.dot(n) < 0.0 { -ns } else { ns },
            albedo: sp.albedo,
            emission: if front { sp.emission } else { Vec3A::ZERO },
            front,
            prim: hit.prim,
            material: info.material,
            t: hit.t,
        }
    }

    /// `wi` if it leaves above the geometric surface, else its mirror image about the surface's
    /// plane: a direction sampled around the shading normal never passes through the surface.
    #[inline]
    pub fn to_upper(&self, wi: Vec3A) -> Vec3A {
        let c = wi.dot(self.n);
        if c < 0.0 { wi - self.n * (2.0 * c) } else { wi }
    }

    /// The cosine factor of a light from `wi`: against the shading normal, and zero when `wi`
    /// is below either normal (a shadow ray below the geometric surface would leave through
    /// the back).
    #[inline]
    pub fn cos_light(&self, wi: Vec3A) -> f32 {
        if wi.dot(self.n) <= 0.0 { 0.0 } else { self.ns.dot(wi).max(0.0) }
    }

    #[inline]
    pub fn material<'s>(&self, scene: &'s Scene) -> &'s Material {
        &scene.materials[self.material as usize]
    }

    /// Radiance emitted toward the ray's origin (front face only).
    #[inline]
    pub fn emitted(&self, _scene: &Scene) -> Vec3A {
        self.emission
    }

    #[inline]
    pub fn is_mirror(&self, scene: &Scene) -> bool {
        self.material(scene).kind == MaterialKind::Mirror
    }
}

/// The stratified explicit direct-light estimate at `si` ([`crate::direct::direct_stratified`])
/// with the cosine taken against the shading normal and lights below the geometric surface
/// skipped ([`Interaction::cos_light`]). On flat faces it is the same estimate, draw for draw.
pub fn direct_at(scene: &Scene, si: &Interaction, per_light: u32, sampler: &mut Sampler, rays: &mut RayCounts) -> Vec3A {
    crate::direct::direct_stratified(scene, si.p, si.n, |wi| si.cos_light(wi), per_light, sampler, rays)
}

/// Perfect mirror reflection of `d` about `n`.
#[inline]
pub fn reflect(d: Vec3A, n: Vec3A) -> Vec3A {
    d - n * (2.0 * d.dot(n))
}

/// Veach's power heuristic (β = 2) for two strategies.
#[inline]
pub fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 { a2 / (a2 + b2) } else { 0.0 }
}
