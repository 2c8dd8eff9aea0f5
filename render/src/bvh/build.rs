//! Building the CWBVH: triangle boxes, the PLOC-tie guard, then PLOC, reinsertion and the CWBVH
//! conversion — on the whole scene, or on Morton-ordered chunks of a large one side by side —
//! each step timed ([`BuildProfile`]) so the production benchmark can say where a large scene's
//! build time goes.
//!
//! The tree is a pure function of the triangles: every step is sequential or splits its work
//! by index only, and the chunks are cut by the triangle count alone, so the same scene builds
//! the same tree on any machine and thread count (the farm's bit-identical tiles depend on it,
//! ARCHITECTURE.md invariant 1).

use super::chunks::{chunk_count, morton_chunks, stitch};
use super::ties::{has_tie_prone_boxes, jittered_boxes};
use glam::Vec3A;
use obvhs::BvhBuildParams;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;
use obvhs::bvh2::reinsertion::ReinsertionOptimizer;
use obvhs::cwbvh::CwBvh;
use obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh;
use obvhs::ploc::PlocBuilder;
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// Where a build's time goes: wall time of each step, and the thread time of PLOC, reinsertion
/// and conversion, which run once per chunk, chunks side by side (so those three sum over
/// chunks and can exceed the wall time of `chunks`).
#[derive(Clone, Copy, Debug, Default)]
pub struct BuildProfile {
    /// Triangle boxes.
    pub boxes: Duration,
    /// The tie guard (`has_tie_prone_boxes`).
    pub tie_check: Duration,
    /// Cutting the triangles into Morton-ordered chunks.
    pub partition: Duration,
    /// Every chunk's PLOC, reinsertion and conversion, and stitching their trees: wall time.
    pub chunks: Duration,
    /// Thread time of PLOC (on jittered boxes when the guard fired, plus the refit).
    pub ploc: Duration,
    /// Thread time of reinsertion.
    pub reinsertion: Duration,
    /// Thread time of the BVH2 → CWBVH conversion.
    pub cwbvh: Duration,
    /// Triangles laid out in primitive order (`RtTriangle`s).
    pub reorder: Duration,
    pub chunk_count: usize,
    /// Whether the guard fired and PLOC ran on jittered boxes.
    pub jittered: bool,
}

impl BuildProfile {
    /// The build's wall time.
    pub fn total(&self) -> Duration {
        self.boxes + self.tie_check + self.partition + self.chunks + self.reorder
    }
}

/// Runs `f`, adding its wall time to `slot`.
pub(super) fn timed<T>(slot: &mut Duration, f: impl FnOnce() -> T) -> T {
    let t = Instant::now();
    let out = f();
    *slot += t.elapsed();
    out
}

/// How a tree is built. [`BuildOptions::default`] is what scenes use; the fields are open so
/// the `bvh_build` example can compare settings on the same triangles.
#[derive(Clone, Copy, Debug)]
pub struct BuildOptions {
    pub params: BvhBuildParams,
    /// Scenes of at least twice this many triangles are cut into Morton-ordered chunks of
    /// about this size (a power of two of them, at most [`MAX_CHUNKS`]), each built on its own
    /// and all side by side, then stitched under one root; 0 (the default): one chunk.
    ///
    /// Off by default: on the production meshes chunks cut the build's wall time on 2 cores but
    /// cost the tree 9–17% more node visits per closest-hit ray (`bvh_build` example,
    /// docs/REAL_SCENES.md "Production-sized scenes"), and the whole build already meets its
    /// time goal.
    pub chunk_triangles: usize,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions { params: BvhBuildParams::medium_build(), chunk_triangles: 0 }
    }
}

pub use super::chunks::MAX_CHUNKS;

/// The CWBVH over `verts`, with the times of its steps (all but `reorder`).
pub(super) fn build_cwbvh(verts: &[[Vec3A; 3]], opts: &BuildOptions, profile: &mut BuildProfile) -> CwBvh {
    let exact: Vec<Aabb> = timed(&mut profile.boxes, || verts.par_iter().map(triangle_box).collect());
    build_cwbvh_over_boxes(&exact, opts, profile)
}

/// The CWBVH over primitives with boxes `exact` (triangles, or the instances of a top level).
pub(super) fn build_cwbvh_over_boxes(exact: &[Aabb], opts: &BuildOptions, profile: &mut BuildProfile) -> CwBvh {
    let params = opts.params;
    profile.jittered = timed(&mut profile.tie_check, || has_tie_prone_boxes(exact));
    let chunks = timed(&mut profile.partition, || morton_chunks(exact, chunk_count(exact.len(), opts.chunk_triangles)));
    profile.chunk_count = chunks.len();
    let jittered = profile.jittered;
    let (parts, times): (Vec<CwBvh>, Vec<[Duration; 3]>) = timed(&mut profile.chunks, || {
        chunks
            .par_iter()
            .map(|ids| {
                let mut t = [Duration::ZERO; 3];
                let mut bvh2 = timed(&mut t[0], || chunk_tree(exact, ids.as_deref(), jittered, &params));
                timed(&mut t[1], || ReinsertionOptimizer::default().run(&mut bvh2, params.reinsertion_batch_ratio, None));
                let cwbvh = timed(&mut t[2], || bvh2_to_cwbvh(&bvh2, params.max_prims_per_leaf.clamp(1, 3), true, false));
                (cwbvh, t)
            })
            .unzip()
    });
    profile.ploc = times.iter().map(|t| t[0]).sum();
    profile.reinsertion = times.iter().map(|t| t[1]).sum();
    profile.cwbvh = times.iter().map(|t| t[2]).sum();
    timed(&mut profile.chunks, || stitch(parts, &chunks))
}

/// PLOC over one chunk (`None`: every triangle); leaves index the chunk's own positions.
fn chunk_tree(exact: &[Aabb], ids: Option<&[u32]>, jittered: bool, params: &BvhBuildParams) -> Bvh2 {
    let exact: std::borrow::Cow<[Aabb]> = match ids {
        None => exact.into(),
        Some(ids) => ids.iter().map(|&i| exact[i as usize]).collect::<Vec<_>>().into(),
    };
    let ploc = |boxes: &[Aabb]| {
        PlocBuilder::with_capacity(boxes.len()).build(
            params.ploc_search_distance,
            boxes,
            (0..boxes.len() as u32).collect(),
            params.sort_precision,
            params.search_depth_threshold,
        )
    };
    if !jittered {
        return ploc(&exact);
    }
    // PLOC chooses the shape on jittered boxes (a function of each triangle's index); then the
    // leaves get their exact boxes back and every node is refit, so the tree is exact.
    let mut bvh2 = ploc(&jittered_boxes(&exact, |local| ids.map_or(local, |ids| ids[local] as usize) as u64));
    for node in bvh2.nodes.iter_mut().filter(|n| n.is_leaf()) {
        let prims = &bvh2.primitive_indices[node.first_index as usize..(node.first_index + node.prim_count) as usize];
        node.set_aabb(prims.iter().fold(Aabb::empty(), |acc, &p| acc.union(&exact[p as usize])));
    }
    bvh2.refit_all();
    bvh2
}

/// A triangle's bounding box (as obvhs's `Triangle::aabb`).
pub(super) fn triangle_box(v: &[Vec3A; 3]) -> Aabb {
    Aabb::from_points(v)
}
