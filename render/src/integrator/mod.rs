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
use crate::scene::{Material, MaterialKind, Scene};
use crate::stats::RenderStats;
use glam::Vec3A;

/// A rendered tile: its pixels and what it took.
#[derive(Clone, Debug)]
pub struct TileOutput {
    pub film: Film,
    pub stats: RenderStats,
}

/// A ray's hit, resolved against the scene.
#[derive(Clone, Copy, Debug)]
pub struct Interaction {
    pub p: Vec3A,
    /// Geometric normal of the front face (counter-clockwise winding).
    pub n_front: Vec3A,
    /// The normal on the side the ray arrived from (surfaces reflect on both sides).
    pub n: Vec3A,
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
        let p = scene.bvh.hit_point(origin, dir, hit);
        let front = info.normal.dot(dir) < 0.0;
        Interaction {
            p,
            n_front: info.normal,
            n: if front { info.normal } else { -info.normal },
            front,
            prim: hit.prim,
            material: info.material,
            t: hit.t,
        }
    }

    #[inline]
    pub fn material<'s>(&self, scene: &'s Scene) -> &'s Material {
        &scene.materials[self.material as usize]
    }

    /// Radiance emitted toward the ray's origin (front face only).
    #[inline]
    pub fn emitted(&self, scene: &Scene) -> Vec3A {
        if self.front { self.material(scene).emission } else { Vec3A::ZERO }
    }

    #[inline]
    pub fn is_mirror(&self, scene: &Scene) -> bool {
        self.material(scene).kind == MaterialKind::Mirror
    }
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
