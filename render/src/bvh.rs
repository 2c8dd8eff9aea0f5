//! Ray queries on an obvhs compressed wide BVH (CWBVH): closest hit and early-exit occlusion.
//!
//! Two obvhs traps are handled here once: `hit.primitive_id` indexes `primitive_indices`, so the
//! triangles are reordered into that order at build time (and [`Bvh::build`] returns the order
//! so the scene lays its per-triangle data out the same way); and barycentrics come from
//! `RtTriangle::compute_barycentric` (the plain `Triangle` one returns scaled values).

use glam::Vec3A;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use std::time::Duration;

pub struct Bvh {
    pub cwbvh: CwBvh,
    /// Triangles in BVH primitive order.
    pub tris: Vec<RtTriangle>,
}

impl std::fmt::Debug for Bvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Bvh({} triangles, {} nodes)", self.tris.len(), self.cwbvh.nodes.len())
    }
}

/// A closest hit: distance along the ray and the triangle (BVH order).
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    pub prim: u32,
}

/// How far a new ray's origin is pushed off the surface it leaves, relative to the point's
/// magnitude: well above the error of a barycentric hit point (a few ulps of |p|), well below
/// any feature the scenes model (a 1 cm wall at 100 m is still 50× larger).
const OFFSET_SCALE: f32 = 2e-5;

impl Bvh {
    /// Builds the BVH; returns it with `order[i]` = input index of the triangle now at i.
    pub fn build(verts: &[[Vec3A; 3]]) -> (Bvh, Vec<u32>) {
        let tris: Vec<Triangle> = verts.iter().map(|v| Triangle { v0: v[0], v1: v[1], v2: v[2] }).collect();
        let cwbvh = obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, obvhs::BvhBuildParams::medium_build(), &mut Duration::default());
        let order = cwbvh.primitive_indices.clone();
        let rt = order.iter().map(|&i| RtTriangle::from(&tris[i as usize])).collect();
        (Bvh { cwbvh, tris: rt }, order)
    }

    /// Closest hit along `dir` from `origin` within (0, tmax).
    #[inline]
    pub fn intersect(&self, origin: Vec3A, dir: Vec3A, tmax: f32) -> Option<Hit> {
        let ray = Ray::new(origin, dir, 0.0, tmax);
        let mut hit = RayHit::none();
        if self.cwbvh.ray_traverse(ray, &mut hit, |r, id| self.tris[id].intersect(r)) {
            Some(Hit { t: hit.t, prim: hit.primitive_id })
        } else {
            None
        }
    }

    /// True if anything blocks the segment from `origin` along `dir` before `tmax`.
    #[inline]
    pub fn occluded(&self, origin: Vec3A, dir: Vec3A, tmax: f32) -> bool {
        let ray = Ray::new(origin, dir, 0.0, tmax);
        !self.cwbvh.ray_traverse_miss(ray, |r, id| self.tris[id].intersect(r))
    }

    /// The hit point, interpolated from the triangle's vertices rather than origin + t·dir, so
    /// its error is a few ulps of |p| whatever the ray's length.
    #[inline]
    pub fn hit_point(&self, origin: Vec3A, dir: Vec3A, hit: &Hit) -> Vec3A {
        let tri = &self.tris[hit.prim as usize];
        let ray = Ray::new(origin, dir, 0.0, f32::INFINITY);
        let b = tri.compute_barycentric(&ray);
        let (v0, v1, v2) = (tri.v0, tri.v0 - tri.e1, tri.v0 + tri.e2);
        v0 * (1.0 - b.x - b.y) + v1 * b.x + v2 * b.y
    }
}

/// Pushes `p` off its surface (unit normal `n`) to the side `toward` points to, so a ray leaving
/// p does not hit the surface it starts on.
#[inline]
pub fn offset_origin(p: Vec3A, n: Vec3A, toward: Vec3A) -> Vec3A {
    let eps = OFFSET_SCALE * (1.0 + p.abs().max_element());
    if n.dot(toward) >= 0.0 { p + n * eps } else { p - n * eps }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(z: f32) -> [[Vec3A; 3]; 2] {
        let (a, b, c, d) = (Vec3A::new(-1.0, -1.0, z), Vec3A::new(1.0, -1.0, z), Vec3A::new(1.0, 1.0, z), Vec3A::new(-1.0, 1.0, z));
        [[a, b, c], [a, c, d]]
    }

    #[test]
    fn closest_hit_and_occlusion() {
        let mut v = Vec::new();
        v.extend(quad(-1.0));
        v.extend(quad(-3.0));
        let (bvh, order) = Bvh::build(&v);
        assert_eq!(order.len(), 4);
        let h = bvh.intersect(Vec3A::ZERO, Vec3A::NEG_Z, f32::INFINITY).unwrap();
        assert!((h.t - 1.0).abs() < 1e-5);
        // the hit triangle is one of the first quad's, in BVH order
        assert!(order[h.prim as usize] < 2);
        assert!(bvh.occluded(Vec3A::ZERO, Vec3A::NEG_Z, 2.0));
        assert!(!bvh.occluded(Vec3A::ZERO, Vec3A::NEG_Z, 0.5));
        assert!(bvh.intersect(Vec3A::ZERO, Vec3A::Z, f32::INFINITY).is_none());
        let p =
            bvh.hit_point(Vec3A::new(0.3, 0.2, 0.0), Vec3A::NEG_Z, &bvh.intersect(Vec3A::new(0.3, 0.2, 0.0), Vec3A::NEG_Z, 10.0).unwrap());
        assert!((p - Vec3A::new(0.3, 0.2, -1.0)).length() < 1e-5, "{p}");
    }

    #[test]
    fn offset_origins_do_not_self_intersect() {
        let (bvh, _) = Bvh::build(&quad(-1.0));
        let n = Vec3A::Z;
        for i in 0..200 {
            let x = -0.9 + 1.8 * (i as f32 / 200.0);
            let p = Vec3A::new(x, 0.37 * x, -1.0);
            let dir = Vec3A::new(0.3, -0.2, 0.9).normalize();
            let o = offset_origin(p, n, dir);
            assert!(bvh.intersect(o, dir, f32::INFINITY).is_none());
            let o = offset_origin(p, n, -dir);
            assert!(bvh.intersect(o, -dir, f32::INFINITY).is_none());
        }
    }
}
