//! Ray queries on an obvhs compressed wide BVH (CWBVH): closest hit and early-exit occlusion.
//!
//! Two obvhs traps are handled here once: `hit.primitive_id` indexes `primitive_indices`, so the
//! triangles are reordered into that order at build time (and [`Bvh::build`] returns the order
//! so the scene lays its per-triangle data out the same way); and barycentrics come from
//! `RtTriangle::compute_barycentric` (the plain `Triangle` one returns scaled values).
//!
//! Alpha cut-outs (glTF `alphaMode` MASK, and BLEND rendered as a stochastic cut-out) are part
//! of the BVH: a candidate hit on a cut-out triangle is evaluated inside traversal and skipped
//! where it is transparent, for closest hits and shadow rays alike. The test itself (UV, alpha
//! texture, vertex alpha) is the scene's, handed in as an [`AlphaTest`], as pbrt-v4 keeps the
//! alpha texture on the primitive rather than in the aggregate; scenes without cut-outs take the
//! plain traversal.
//!
//! A scene with rigidly moving meshes traverses two levels ([`Bvh::two_level`],
//! `two_level.rs`): instances with bottom-level trees built once, a top level per frame.

mod build;
mod chunks;
mod ties;
mod two_level;

pub use build::{BuildOptions, BuildProfile, MAX_CHUNKS};
pub use two_level::{Blas, PAD, Placement};

use glam::{Vec2, Vec3A};
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use rayon::prelude::*;
use std::sync::Arc;
use two_level::TwoLevel;

pub struct Bvh {
    /// The flat tree over `tris`, or, for a two-level BVH, the top level over the instances;
    /// either way its `total_aabb` is the bounds of the triangles.
    pub cwbvh: CwBvh,
    /// Triangles in BVH primitive order, in world space.
    pub tris: Vec<RtTriangle>,
    /// The alpha test, when any triangle is a cut-out.
    pub cutouts: Option<Cutouts>,
    two_level: Option<TwoLevel>,
}

/// A scene's alpha test of its cut-out triangles.
pub trait AlphaTest: Send + Sync + std::fmt::Debug {
    /// Is cut-out `cutout` (a value of [`Cutouts::index`]) opaque at barycentrics `b` (weights
    /// of vertices 1 and 2)? `coin` draws the stochastic choice of a BLEND material.
    fn opaque(&self, cutout: u32, b: Vec2, coin: &dyn Fn() -> f32) -> bool;
}

/// Which triangles are cut-outs, and the scene's test of them.
#[derive(Clone, Debug)]
pub struct Cutouts {
    /// Per triangle (BVH order): the alpha test's index of it, or `u32::MAX` for opaque ones.
    pub index: Vec<u32>,
    pub test: Arc<dyn AlphaTest>,
}

impl Cutouts {
    /// Is triangle `prim` opaque where `ray` hits it?
    #[inline]
    fn opaque(&self, tri: &RtTriangle, prim: usize, ray: &Ray) -> bool {
        let i = self.index[prim];
        if i == u32::MAX {
            return true;
        }
        let b = tri.compute_barycentric(ray);
        self.test.opaque(i, b, &|| {
            // BLEND: a hash of the ray and the triangle, so the choice is deterministic per ray
            // and independent between rays (a pure function of the inputs keeps tiles
            // reproducible).
            let d = ray.direction.to_array().map(f32::to_bits);
            let o = ray.origin.to_array().map(f32::to_bits);
            let mut h = crate::sampling::mix64((prim as u64) ^ 0x5bd1_e995);
            for w in o.iter().chain(d.iter()) {
                h = crate::sampling::mix64(h ^ *w as u64);
            }
            (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
        })
    }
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
        let (bvh, order, _) = Self::build_profiled(verts);
        (bvh, order)
    }

    /// [`Bvh::build`], with the time each step took.
    pub fn build_profiled(verts: &[[Vec3A; 3]]) -> (Bvh, Vec<u32>, BuildProfile) {
        Self::build_with(verts, &BuildOptions::default())
    }

    /// [`Bvh::build_profiled`] with other build settings (for comparing them; scenes use the
    /// defaults).
    pub fn build_with(verts: &[[Vec3A; 3]], opts: &BuildOptions) -> (Bvh, Vec<u32>, BuildProfile) {
        let mut profile = BuildProfile::default();
        let cwbvh = build::build_cwbvh(verts, opts, &mut profile);
        let order = cwbvh.primitive_indices.clone();
        let tris = build::timed(&mut profile.reorder, || {
            order
                .par_iter()
                .map(|&i| {
                    let [v0, v1, v2] = verts[i as usize];
                    RtTriangle::from(&Triangle { v0, v1, v2 })
                })
                .collect()
        });
        (Bvh { cwbvh, tris, cutouts: None, two_level: None }, order, profile)
    }

    /// The two-level BVH over `instances` (their triangles at `first..first + blas.len()` of
    /// `tris`, world space, each in its bottom level's primitive order): the top level is built
    /// here, the bottom levels are the instances' own.
    pub fn two_level(tris: Vec<RtTriangle>, instances: Vec<Placement>) -> Bvh {
        debug_assert_eq!(instances.iter().map(|p| p.blas.len()).sum::<usize>(), tris.len());
        let cwbvh = TwoLevel::top(&instances);
        // The top level's primitive ids index its `primitive_indices`: the instances in that order.
        let instances = cwbvh.primitive_indices.iter().map(|&i| instances[i as usize].clone()).collect();
        Bvh { cwbvh, tris, cutouts: None, two_level: Some(TwoLevel { instances }) }
    }

    /// The frame's instances (static part included) of a two-level BVH; empty for a flat one.
    pub fn instances(&self) -> &[Placement] {
        self.two_level.as_ref().map_or(&[], |t| &t.instances)
    }

    /// Whether this is a two-level BVH (`cwbvh` then holds only the top level).
    pub fn is_two_level(&self) -> bool {
        self.two_level.is_some()
    }

    /// Closest hit along `dir` from `origin` within (0, tmax).
    #[inline]
    pub fn intersect(&self, origin: Vec3A, dir: Vec3A, tmax: f32) -> Option<Hit> {
        let ray = Ray::new(origin, dir, 0.0, tmax);
        if let Some(tl) = &self.two_level {
            let hit = match &self.cutouts {
                None => tl.intersect(&self.cwbvh, ray, |r, id| self.tris[id].intersect(r)),
                Some(c) => tl.intersect(&self.cwbvh, ray, |r, id| self.cutout_intersect(c, r, id)),
            };
            return hit.map(|(t, prim)| Hit { t, prim });
        }
        let mut hit = RayHit::none();
        let found = match &self.cutouts {
            None => self.cwbvh.ray_traverse(ray, &mut hit, |r, id| self.tris[id].intersect(r)),
            Some(c) => self.cwbvh.ray_traverse(ray, &mut hit, |r, id| self.cutout_intersect(c, r, id)),
        };
        if found { Some(Hit { t: hit.t, prim: hit.primitive_id }) } else { None }
    }

    /// True if anything blocks the segment from `origin` along `dir` before `tmax`.
    #[inline]
    pub fn occluded(&self, origin: Vec3A, dir: Vec3A, tmax: f32) -> bool {
        let ray = Ray::new(origin, dir, 0.0, tmax);
        if let Some(tl) = &self.two_level {
            return match &self.cutouts {
                None => tl.occluded(&self.cwbvh, ray, |r, id| self.tris[id].intersect(r)),
                Some(c) => tl.occluded(&self.cwbvh, ray, |r, id| self.cutout_intersect(c, r, id)),
            };
        }
        match &self.cutouts {
            None => !self.cwbvh.ray_traverse_miss(ray, |r, id| self.tris[id].intersect(r)),
            Some(c) => !self.cwbvh.ray_traverse_miss(ray, |r, id| self.cutout_intersect(c, r, id)),
        }
    }

    /// A triangle test that lets rays through the transparent parts of cut-outs.
    #[inline]
    fn cutout_intersect(&self, c: &Cutouts, r: &Ray, id: usize) -> f32 {
        let tri = &self.tris[id];
        let t = tri.intersect(r);
        if t < r.tmax && !c.opaque(tri, id, r) { f32::INFINITY } else { t }
    }

    /// Barycentric weights (of vertices 1 and 2) of `hit` on its triangle.
    #[inline]
    pub fn barycentrics(&self, origin: Vec3A, dir: Vec3A, hit: &Hit) -> Vec2 {
        let ray = Ray::new(origin, dir, 0.0, f32::INFINITY);
        self.tris[hit.prim as usize].compute_barycentric(&ray)
    }

    /// The point at barycentrics `b` on triangle `prim`.
    #[inline]
    pub fn point_at(&self, prim: u32, b: Vec2) -> Vec3A {
        let tri = &self.tris[prim as usize];
        let (v0, v1, v2) = (tri.v0, tri.v0 - tri.e1, tri.v0 + tri.e2);
        v0 * (1.0 - b.x - b.y) + v1 * b.x + v2 * b.y
    }

    /// The three vertices of triangle `prim` (BVH order), in their input order.
    #[inline]
    pub fn vertices(&self, prim: u32) -> [Vec3A; 3] {
        let tri = &self.tris[prim as usize];
        [tri.v0, tri.v0 - tri.e1, tri.v0 + tri.e2]
    }

    /// The hit point, interpolated from the triangle's vertices rather than origin + t·dir, so
    /// its error is a few ulps of |p| whatever the ray's length.
    #[inline]
    pub fn hit_point(&self, origin: Vec3A, dir: Vec3A, hit: &Hit) -> Vec3A {
        self.point_at(hit.prim, self.barycentrics(origin, dir, hit))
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

    /// Closest hits of `bvh` against brute force over `v`, on 400 downward rays over x ∈ [0, 3000).
    fn assert_hits_are_brute_force(v: &[[Vec3A; 3]], bvh: &Bvh) {
        let tris: Vec<RtTriangle> = v.iter().map(|t| RtTriangle::from(&Triangle { v0: t[0], v1: t[1], v2: t[2] })).collect();
        for k in 0..400 {
            let o = Vec3A::new(k as f32 * 7.53 % 3000.0, 0.2 + (k % 7) as f32 * 0.1, 1.0);
            let d = Vec3A::new(0.001 * (k % 5) as f32, 0.0, -1.0).normalize();
            let brute = tris.iter().map(|t| t.intersect(&Ray::new(o, d, 0.0, f32::INFINITY))).fold(f32::INFINITY, f32::min);
            let hit = bvh.intersect(o, d, f32::INFINITY).map(|h| h.t).unwrap_or(f32::INFINITY);
            assert_eq!(hit, brute, "ray {k} from {o}");
        }
    }

    /// Coincident copies and an evenly spaced row.
    fn tie_prone() -> Vec<[Vec3A; 3]> {
        let tri = |x: f32, z: f32| [Vec3A::new(x, 0.0, z), Vec3A::new(x + 0.5, 0.0, z), Vec3A::new(x, 1.0, z)];
        let mut v: Vec<[Vec3A; 3]> = (0..3000).map(|i| tri(i as f32, -1.0)).collect();
        v.extend((0..3000).map(|_| tri(7.0, -2.0)));
        v
    }

    /// Triangles of varied sizes and depths along x ∈ [0, 3000): no two boxes alike.
    fn varied(n: usize) -> Vec<[Vec3A; 3]> {
        (0..n)
            .map(|i| {
                let r = |k: u64| (crate::sampling::mix64(i as u64 * 4 + k) >> 40) as f32 / (1u64 << 24) as f32;
                let (x, z, s) = (3000.0 * r(0), -1.0 - 3.0 * r(1), 0.2 + r(2));
                [Vec3A::new(x, -0.5, z), Vec3A::new(x + s, -0.5, z - 0.1 * r(3)), Vec3A::new(x, 1.0 + s, z)]
            })
            .collect()
    }

    /// Tie-prone input takes the jittered build; its tree must give the same closest hits as
    /// brute force over the triangles, whole or in chunks.
    #[test]
    fn jittered_build_is_exact_on_tie_prone_input() {
        let v = tie_prone();
        for chunk_triangles in [0, 512] {
            let (bvh, order, profile) = Bvh::build_with(&v, &BuildOptions { chunk_triangles, ..Default::default() });
            assert!(profile.jittered);
            assert_eq!(profile.chunk_count, if chunk_triangles == 0 { 1 } else { 8 });
            assert_eq!(order.len(), v.len());
            let mut seen = order.clone();
            seen.sort_unstable();
            assert!(seen.iter().enumerate().all(|(i, &o)| o as usize == i), "every triangle once");
            assert_hits_are_brute_force(&v, &bvh);
        }
    }

    /// The whole-scene build is obvhs's own `build_cwbvh_from_tris` (medium), node for node: the
    /// pipeline's steps change nothing in the tree.
    #[test]
    fn the_default_build_is_obvhs_medium_build() {
        let v = varied(20_000);
        let tris: Vec<Triangle> = v.iter().map(|t| Triangle { v0: t[0], v1: t[1], v2: t[2] }).collect();
        let theirs = obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, obvhs::BvhBuildParams::medium_build(), &mut Default::default());
        let (ours, order) = Bvh::build(&v);
        assert!(ours.cwbvh == theirs, "another tree");
        assert_eq!(order, theirs.primitive_indices);
    }

    /// A build cut into chunks (at most `MAX_CHUNKS`) finds the same closest hits as brute force.
    #[test]
    fn chunked_build_is_exact() {
        let v = varied(20_000);
        for (chunk_triangles, chunks) in [(0, 1), (1000, MAX_CHUNKS), (5000, 4)] {
            let (bvh, order, profile) = Bvh::build_with(&v, &BuildOptions { chunk_triangles, ..Default::default() });
            assert!(!profile.jittered);
            assert_eq!(profile.chunk_count, chunks);
            assert_eq!(order.len(), v.len());
            assert_hits_are_brute_force(&v, &bvh);
        }
    }

    /// The tree is the same on any number of threads (ARCHITECTURE.md invariant 1: a worker with
    /// more cores must build the tree another worker built).
    #[test]
    fn the_tree_does_not_depend_on_the_thread_count() {
        for (v, chunk_triangles) in [(varied(20_000), 1000), (tie_prone(), 512)] {
            let opts = BuildOptions { chunk_triangles, ..Default::default() };
            let build = |threads| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| Bvh::build_with(&v, &opts))
            };
            let (one, order_one, _) = build(1);
            for threads in [2, 3, 8] {
                let (other, order, _) = build(threads);
                assert!(one.cwbvh == other.cwbvh, "{threads} threads built another tree");
                assert_eq!(order_one, order);
            }
        }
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
