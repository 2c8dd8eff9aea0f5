//! The guard against obvhs's PLOC tie pathology (docs/RELIABILITY.md §2): which inputs are
//! tie-prone, and the jittered boxes PLOC chooses their tree on.

use glam::Vec3A;
use obvhs::aabb::Aabb;
use rayon::prelude::*;

/// At least this many triangles in groups of [`TIE_GROUP`] or more that share one box size
/// switch the build to jittered boxes.
const TIE_TRIANGLES: usize = 1024;
const TIE_GROUP: usize = 16;

/// True if many triangles have bitwise-equal bounding-box extents: coincident copies, or equal
/// copies in a row. obvhs's PLOC pairs each node with its cheapest neighbour and breaks equal
/// costs towards the farthest one (`cost <= best_cost`), so in a run of equally spaced or
/// coincident equal boxes nodes seldom choose each other and each pass merges O(1) pairs: the
/// build is quadratic (20,000 coincident triangles: 12 s; 20,000 in an evenly spaced row: 52 s).
///
/// Counted by sorting the sizes (as 96-bit keys) rather than hashing them: equal sizes end up
/// side by side, and the sort runs on every core (several times faster than the `HashMap` over
/// every box this replaced: `bvh_build` example, docs/BENCHMARKS.md).
pub(super) fn has_tie_prone_boxes(boxes: &[Aabb]) -> bool {
    if boxes.len() < TIE_TRIANGLES {
        return false;
    }
    let mut sizes: Vec<u128> = boxes
        .par_iter()
        .map(|b| {
            let [x, y, z] = (b.max - b.min).to_array().map(f32::to_bits);
            (u128::from(x) << 64) | (u128::from(y) << 32) | u128::from(z)
        })
        .collect();
    sizes.par_sort_unstable();
    sizes.chunk_by(|a, b| a == b).map(<[u128]>::len).filter(|&n| n >= TIE_GROUP).sum::<usize>() >= TIE_TRIANGLES
}

/// A deterministic value in [-0.5, 0.5) from a triangle index and an axis (splitmix64).
fn jitter(i: u64, axis: u64) -> f32 {
    let mut z = i.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ axis.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32 - 0.5
}

/// The boxes moved by a deterministic jitter of up to 5% of their size (a function of the
/// triangle's index, `global`), so no two PLOC costs tie. PLOC chooses the tree on these; the
/// leaves then get the exact boxes back and every node is refit before reinsertion and
/// conversion. The tree is exact — only its shape comes from the jittered boxes — so hits are the
/// same as with any other tree.
pub(super) fn jittered_boxes(exact: &[Aabb], global: impl Fn(usize) -> u64) -> Vec<Aabb> {
    exact
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let s = 0.05 * (b.max - b.min).max_element();
            let i = global(i);
            let o = Vec3A::new(jitter(i, 0), jitter(i, 1), jitter(i, 2)) * s;
            Aabb::new(b.min + o, b.max + o)
        })
        .collect()
}
