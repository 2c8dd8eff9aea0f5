//! Two levels for rigid animation: each rigidly moving mesh is an instance with its own
//! bottom-level tree in object space, built once per scene, and a frame only places the
//! instances (a world-to-object transform and a world box each) and builds the small top level
//! over their boxes — pbrt-v4's `BVHAggregate` over `TransformedPrimitive`s, and the
//! two-level scheme of Wald, Boulos and Shirley, "Ray tracing deformable scenes using dynamic
//! bounding volume hierarchies" (TOG 2007) for the rigid parts.
//!
//! Only the node tests run in object space. A ray that enters an instance is carried into its
//! object space for the bottom level's boxes (direction not renormalised, so `t` is the same
//! along both), but every triangle is tested in world space, against the frame's world-space
//! triangle and the world ray. So a hit's distance and barycentrics are bit for bit those of a
//! flat BVH over the same triangles: the trees decide only which triangles are tried and in
//! which order (and so, among hits at exactly the same distance, which one wins). The bottom
//! level's boxes are padded by [`PAD`] of the mesh's size, so the rounding of the carried ray
//! cannot make a node test miss a triangle the world-space test would hit.

use super::build::{BuildOptions, BuildProfile, build_cwbvh_over_boxes, triangle_box};
use glam::{Affine3A, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use rayon::prelude::*;
use std::sync::Arc;

/// Padding of an object-space tree's boxes, relative to the mesh's size plus its distance from
/// its origin: far above the few ulps by which carrying a ray into object space can move it.
pub const PAD: f32 = 1e-5;

/// A bottom level: one mesh's tree, built once.
#[derive(Debug)]
pub struct Blas {
    pub(super) cwbvh: CwBvh,
}

impl Blas {
    /// The tree over triangles `verts` in the space rays will be carried into; `padded` for an
    /// object space (a moving mesh), not for geometry already in world space. Returns it and
    /// `order[i]` = input index of the triangle at primitive `i`.
    pub fn build(verts: &[[Vec3A; 3]], padded: bool) -> (Blas, Vec<u32>) {
        let mut boxes: Vec<Aabb> = verts.par_iter().map(triangle_box).collect();
        if padded {
            let whole = boxes.iter().fold(Aabb::empty(), |a, b| a.union(b));
            let size = whole.diagonal().max_element() + whole.min.abs().max(whole.max.abs()).max_element();
            let pad = Vec3A::splat(PAD * size);
            for b in &mut boxes {
                *b = Aabb::new(b.min - pad, b.max + pad);
            }
        }
        let cwbvh = build_cwbvh_over_boxes(&boxes, &BuildOptions::default(), &mut BuildProfile::default());
        let order = cwbvh.primitive_indices.clone();
        (Blas { cwbvh }, order)
    }

    /// Its triangle count.
    pub fn len(&self) -> usize {
        self.cwbvh.primitive_indices.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One instance as a frame places it.
#[derive(Clone, Debug)]
pub struct Placement {
    pub blas: Arc<Blas>,
    /// World to object space; `None` for geometry already in world space (the static part).
    pub to_object: Option<Affine3A>,
    /// Its first triangle in the frame's triangle order; the others follow in the bottom
    /// level's primitive order.
    pub first: u32,
    /// The box of its world-space triangles.
    pub bounds: Aabb,
}

/// The frame's instances; the top level is the [`super::Bvh`]'s `cwbvh`.
#[derive(Debug)]
pub(super) struct TwoLevel {
    pub(super) instances: Vec<Placement>,
}

impl TwoLevel {
    /// The top level over the instances' boxes; its `total_aabb` is their union, the exact
    /// bounds of the triangles (as a flat tree's is).
    pub(super) fn top(instances: &[Placement]) -> CwBvh {
        let boxes: Vec<Aabb> = instances.iter().map(|p| p.bounds).collect();
        let mut top = build_cwbvh_over_boxes(&boxes, &BuildOptions::default(), &mut BuildProfile::default());
        top.total_aabb = boxes.iter().fold(Aabb::empty(), |a, b| a.union(b));
        top
    }

    /// The ray in instance `p`'s space (the same ray for the static part).
    #[inline]
    fn carried(p: &Placement, r: &Ray) -> Ray {
        match &p.to_object {
            None => *r,
            Some(m) => Ray::new(m.transform_point3a(r.origin), m.transform_vector3a(r.direction), r.tmin, r.tmax),
        }
    }

    /// The closest hit: (t, triangle). `test(world ray, triangle)` is the triangle test.
    #[inline]
    pub(super) fn intersect(&self, top: &CwBvh, ray: Ray, test: impl Fn(&Ray, usize) -> f32) -> Option<(f32, u32)> {
        let mut hit = RayHit::none();
        let mut prim = 0u32;
        let found = top.ray_traverse(ray, &mut hit, |r, i| {
            let p = &self.instances[i];
            let mut h = RayHit::none();
            let first = p.first as usize;
            // The bottom level's triangles are tested with the world ray, cut at the distance
            // the carried one has reached.
            if p.blas.cwbvh.ray_traverse(Self::carried(p, r), &mut h, |lr, id| test(&Ray { tmax: lr.tmax, ..*r }, first + id)) {
                // Closer than r.tmax, so the top level takes it.
                prim = p.first + h.primitive_id;
                h.t
            } else {
                f32::INFINITY
            }
        });
        found.then_some((hit.t, prim))
    }

    /// True if any triangle blocks `ray` before its `tmax`.
    #[inline]
    pub(super) fn occluded(&self, top: &CwBvh, ray: Ray, test: impl Fn(&Ray, usize) -> f32) -> bool {
        !top.ray_traverse_miss(ray, |r, i| {
            let p = &self.instances[i];
            let first = p.first as usize;
            if p.blas.cwbvh.ray_traverse_miss(Self::carried(p, r), |_, id| test(r, first + id)) { f32::INFINITY } else { r.tmin }
        })
    }
}
