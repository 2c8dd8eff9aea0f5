//! A large scene's BVH built in chunks side by side: the triangles cut into runs of Morton order
//! (spatially compact, like the runs a PLOC pass merges anyway), one CWBVH per run, and the runs'
//! trees stitched under one 8-wide root. obvhs builds (and converts) a tree on one thread; the
//! chunks let every core work on one, and their count depends on the triangle count alone, so
//! the tree is the same on any thread count.

use glam::{DVec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::cwbvh::CwBvh;
use obvhs::cwbvh::node::CwBvhNode;
use obvhs::ploc::morton::morton_encode_u64_unorm;
use rayon::prelude::*;

/// The most chunks a build is cut into: the children of one CWBVH root. A fixed bound, so the cut
/// depends on the scene alone, never on the thread count.
pub const MAX_CHUNKS: usize = 8;

/// How many chunks a build of `n` triangles is cut into: a power of two, at most
/// [`MAX_CHUNKS`], of at least `chunk_triangles` each (0: one chunk).
pub(super) fn chunk_count(n: usize, chunk_triangles: usize) -> usize {
    if chunk_triangles == 0 || n < 2 * chunk_triangles.max(2) {
        return 1;
    }
    let k = n / chunk_triangles.max(2);
    (1usize << k.ilog2()).min(MAX_CHUNKS)
}

/// The triangles cut into `k` equal chunks of consecutive Morton order (of their box centres,
/// ties by index), each listing its triangles; `[None]` for one chunk (every triangle in input
/// order, exactly an unchunked build).
pub(super) fn morton_chunks(boxes: &[Aabb], k: usize) -> Vec<Option<Vec<u32>>> {
    if k <= 1 {
        return vec![None];
    }
    let total = boxes.iter().fold(Aabb::empty(), |a, b| a.union(b));
    let scale = 1.0 / total.diagonal().as_dvec3().max(DVec3::splat(f64::MIN_POSITIVE));
    let offset = -total.min.as_dvec3() * scale;
    let mut keys: Vec<u128> = boxes
        .par_iter()
        .enumerate()
        .map(|(i, b)| (u128::from(morton_encode_u64_unorm(b.center().as_dvec3() * scale + offset)) << 32) | i as u128)
        .collect();
    // The keys are unique, so the sorted order is the same whatever the sort's algorithm or threads.
    keys.par_sort_unstable();
    let n = keys.len();
    (0..k).map(|c| Some(keys[c * n / k..(c + 1) * n / k].iter().map(|&key| key as u32).collect())).collect()
}

/// The chunks' trees (in chunk order; their primitives are chunk positions, `ids` maps them to
/// triangles) as one CWBVH: a root whose child slot c is chunk c's root, then each chunk's nodes.
pub(super) fn stitch(mut parts: Vec<CwBvh>, ids: &[Option<Vec<u32>>]) -> CwBvh {
    let k = parts.len();
    if k == 1 {
        return parts.pop().expect("one chunk");
    }
    assert!(k <= MAX_CHUNKS, "a root has {MAX_CHUNKS} child slots");
    let total_aabb = parts.iter().fold(Aabb::empty(), |a, p| a.union(&p.total_aabb));
    let (root, slots) = root(&parts.iter().map(|p| p.total_aabb).collect::<Vec<_>>());
    // The root's internal children are stored in slot order from node 1 on.
    let position = |c: usize| 1 + (0..slots[c]).filter(|&s| root.imask & (1 << s) != 0).count();
    let mut nodes = Vec::with_capacity(1 + parts.iter().map(|p| p.nodes.len()).sum::<usize>());
    nodes.push(root);
    nodes.extend(parts.iter().map(|p| p.nodes[0]));
    let mut primitive_indices = Vec::with_capacity(ids.iter().flatten().map(Vec::len).sum());
    // Each chunk's tree is dropped once copied, so stitching holds one tree and one chunk's.
    for (c, (part, ids)) in parts.into_iter().zip(ids).enumerate() {
        // The chunk's node j ≥ 1 moves to node_base + j - 1 (its root to its slot's place);
        // its primitive p to prim_base + p.
        let (node_base, prim_base) = (nodes.len() as u32, primitive_indices.len() as u32);
        let moved = |mut n: CwBvhNode| {
            n.child_base_idx = node_base + n.child_base_idx - 1;
            n.primitive_base_idx += prim_base;
            n
        };
        nodes[position(c)] = moved(part.nodes[0]);
        nodes.extend(part.nodes[1..].iter().map(|&n| moved(n)));
        let ids = ids.as_ref().expect("a chunk of several lists its triangles");
        primitive_indices.extend(part.primitive_indices.iter().map(|&p| ids[p as usize]));
    }
    CwBvh { nodes, primitive_indices, total_aabb, exact_node_aabbs: None, uses_spatial_splits: false }
}

/// A CWBVH node whose children are internal nodes with boxes `children`, and the child slot of
/// each, encoded as obvhs's converter encodes a node (`Bvh2Converter`): the origin at the box
/// minimum, a power-of-two scale per axis so 255 steps span the box, child boxes rounded outwards
/// to the grid, and children placed in slots by direction (`order_children`), so that traversal,
/// which visits the slots in an order set by the ray's octant, meets near children first.
fn root(children: &[Aabb]) -> (CwBvhNode, Vec<usize>) {
    let aabb = children.iter().fold(Aabb::empty(), |a, b| a.union(b));
    let p = aabb.min;
    let e = ((aabb.max - aabb.min).max(Vec3A::splat(1e-20)) * (1.0 / 255.0)).log2().ceil().exp2();
    let rcp_e = 1.0 / e;
    let mut node = CwBvhNode {
        p: p.into(),
        e: e.to_array().map(|c| (c.to_bits() >> 23) as u8),
        imask: 0,
        child_base_idx: 1,
        primitive_base_idx: 0,
        ..Default::default()
    };
    let slots = order_children(&aabb, children);
    for (b, &i) in children.iter().zip(&slots) {
        let lo = ((b.min - p) * rcp_e).floor().clamp(Vec3A::ZERO, Vec3A::splat(255.0));
        let hi = ((b.max - p) * rcp_e).ceil().clamp(Vec3A::ZERO, Vec3A::splat(255.0));
        node.imask |= 1 << i;
        // Internal child: 001 in the high bits, the slot + 24 in the low five.
        node.child_meta[i] = (24 + i as u8) | 0b0010_0000;
        (node.child_min_x[i], node.child_min_y[i], node.child_min_z[i]) = (lo.x as u8, lo.y as u8, lo.z as u8);
        (node.child_max_x[i], node.child_max_y[i], node.child_max_z[i]) = (hi.x as u8, hi.y as u8, hi.z as u8);
    }
    (node, slots)
}

/// obvhs's greedy slot assignment: slot s stands for the direction with signs (s & 4, s & 2,
/// s & 1) set negative; repeatedly, the unassigned child and free slot whose direction points
/// least towards the child (lowest dot product of the direction and the child's offset from the
/// parent's centre) are paired.
fn order_children(parent: &Aabb, children: &[Aabb]) -> Vec<usize> {
    let dir = |s: usize| Vec3A::new(sign(s & 4), sign(s & 2), sign(s & 1));
    let cost = |c: usize, s: usize| dir(s).dot(children[c].center() - parent.center());
    let mut slot = vec![usize::MAX; children.len()];
    let mut filled = [false; 8];
    loop {
        let mut best: Option<(f32, usize, usize)> = None;
        for c in (0..children.len()).filter(|&c| slot[c] == usize::MAX) {
            for s in (0..8).filter(|&s| !filled[s]) {
                if best.is_none_or(|(min, _, _)| cost(c, s) < min) {
                    best = Some((cost(c, s), c, s));
                }
            }
        }
        let Some((_, c, s)) = best else { return slot };
        filled[s] = true;
        slot[c] = s;
    }
}

fn sign(bit: usize) -> f32 {
    if bit != 0 { -1.0 } else { 1.0 }
}
