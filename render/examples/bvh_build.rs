//! Where a large BVH build's time goes, and what the tree is worth: builds the BVH of a
//! displaced-sphere grid of about N triangles (the shape of `hemifarm bench --only-production`'s
//! meshes, without the file) with a few build settings and prints each step's time
//! (`BuildProfile`) and the closest-hit rays per second of each tree (one thread; camera rays
//! and one bounce each, best of 3).
//!
//! ```text
//! cargo run --release -p hemifarm-render --example bvh_build -- 1000000 5000000
//! cargo run --release -p hemifarm-render --example bvh_build -- --only=1 5000000   # one variant
//! ```

use glam::UVec2;
use glam::Vec3A;
use hemifarm_render::bvh::{BuildOptions, Bvh};
use obvhs::BvhBuildParams;
use obvhs::ray::Ray;
use std::time::Instant;

/// An indexed `nphi`×`nphi/2` grid on a displaced unit sphere, two triangles per cell.
fn sphere(triangles: usize) -> Vec<[Vec3A; 3]> {
    let nphi = ((triangles as f64).sqrt().ceil() as u32).max(4);
    let nth = (nphi / 2).max(2);
    let p = |i: u32, j: u32| {
        let (u, v) = (i as f32 / nphi as f32, j as f32 / nth as f32);
        let (phi, th) = (u * std::f32::consts::TAU, v * std::f32::consts::PI);
        let r = 1.0 + 0.05 * (9.0 * phi).sin() * (7.0 * th).sin() + 0.02 * (31.0 * phi + 1.0).sin() * (29.0 * th).cos();
        Vec3A::new(th.sin() * phi.cos(), th.cos(), th.sin() * phi.sin()) * r
    };
    let mut out = Vec::with_capacity((nphi * nth * 2) as usize);
    for j in 0..nth {
        for i in 0..nphi {
            let (a, b, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
            out.push([a, c, b]);
            out.push([a, d, c]);
        }
    }
    out
}

/// Closest-hit rays per second (millions), and node and triangle tests per ray (the tree's
/// quality, free of the machine's load): a 512² pinhole view of the sphere, then one deterministic bounce from
/// each hit.
fn traversal(bvh: &Bvh) -> (f64, f64, f64) {
    let eye = Vec3A::new(0.0, 0.3, 2.6);
    let size = 512;
    let mut rays = Vec::new();
    for y in 0..size {
        for x in 0..size {
            let d = Vec3A::new((x as f32 + 0.5) / size as f32 - 0.5, 0.5 - (y as f32 + 0.5) / size as f32, -1.0).normalize();
            rays.push((eye, d));
            if let Some(h) = bvh.intersect(eye, d, f32::INFINITY) {
                let p = bvh.hit_point(eye, d, &h);
                let k = hemifarm_render::sampling::mix64(((y as u64) << 32) | x as u64);
                let b = Vec3A::new((k & 0xffff) as f32, ((k >> 16) & 0xffff) as f32, ((k >> 32) & 0xffff) as f32) / 65535.0 - 0.5;
                let n = p.normalize();
                let dir = (n + b).normalize();
                rays.push((hemifarm_render::bvh::offset_origin(p, n, dir), dir));
            }
        }
    }
    // Node and triangle tests of each closest-hit query, through obvhs's own traversal loop.
    let (mut nodes, mut tests) = (0u64, 0u64);
    for &(o, d) in &rays {
        let mut ray = Ray::new(o, d, 0.0, f32::INFINITY);
        let mut state = bvh.cwbvh.new_traversal(ray.direction);
        let mut node;
        obvhs::traverse!(
            bvh.cwbvh,
            node,
            state,
            {
                nodes += 1;
                node.intersect_ray(&ray, state.oct_inv4)
            },
            {
                tests += 1;
                let t = bvh.tris[state.primitive_id as usize].intersect(&ray);
                if t < ray.tmax {
                    ray.tmax = t;
                }
            }
        );
    }
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let mut acc = 0.0f32;
        for &(o, d) in &rays {
            acc += bvh.intersect(o, d, f32::INFINITY).map_or(0.0, |h| h.t);
        }
        std::hint::black_box(acc);
        best = best.min(t.elapsed().as_secs_f64());
    }
    let per_ray = |k: u64| k as f64 / rays.len() as f64;
    (rays.len() as f64 / best / 1e6, per_ray(nodes), per_ray(tests))
}

/// The tie guard as it was before `render/src/bvh/build.rs` sorted the sizes: a `HashMap`
/// over every box's size (timed for comparison only).
fn hashmap_tie_check(verts: &[[Vec3A; 3]]) -> bool {
    let mut groups: std::collections::HashMap<[u32; 3], usize> = std::collections::HashMap::new();
    for v in verts {
        let size = v[0].max(v[1]).max(v[2]) - v[0].min(v[1]).min(v[2]);
        *groups.entry(size.to_array().map(f32::to_bits)).or_default() += 1;
    }
    groups.values().filter(|&&n| n >= 16).sum::<usize>() >= 1024
}

fn main() {
    // `--only=I`: just variant I (to time one build's CPU seconds from outside).
    let args: Vec<String> = std::env::args().skip(1).collect();
    let only: Option<usize> = args.iter().find_map(|a| a.strip_prefix("--only=")).map(|i| i.parse().expect("a variant index"));
    let sizes: Vec<usize> = args.iter().filter(|a| !a.starts_with("--")).map(|a| a.parse().expect("a triangle count")).collect();
    let sizes = if sizes.is_empty() { vec![1_000_000] } else { sizes };
    let default = BuildOptions::default();
    let variants = [
        ("medium, 1 chunk (default)", default),
        ("medium, chunks of 2^17", BuildOptions { chunk_triangles: 1 << 17, ..default }),
        ("medium, chunks of 2^18", BuildOptions { chunk_triangles: 1 << 18, ..default }),
        ("fast, chunks of 2^17", BuildOptions { params: BvhBuildParams::fast_build(), chunk_triangles: 1 << 17 }),
        ("fast, 1 chunk", BuildOptions { params: BvhBuildParams::fast_build(), ..default }),
    ];
    println!(
        "triangles,variant,chunks,boxes_s,tie_check_s,partition_s,chunks_s,ploc_thread_s,reinsertion_thread_s,cwbvh_thread_s,reorder_s,total_s,jittered,closest_mrays,nodes_per_ray,tests_per_ray,hashmap_tie_check_s"
    );
    for n in sizes {
        let verts = sphere(n);
        let hashmap_s = if only.is_none() {
            let t = Instant::now();
            std::hint::black_box(hashmap_tie_check(&verts));
            t.elapsed().as_secs_f64()
        } else {
            f64::NAN
        };
        for (i, (name, opts)) in variants.iter().enumerate() {
            if only.is_some_and(|o| o != i) {
                continue;
            }
            let (bvh, _, p) = Bvh::build_with(&verts, opts);
            let s = |d: std::time::Duration| d.as_secs_f64();
            let (mrays, nodes, tests) = traversal(&bvh);
            println!(
                "{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{:.3},{:.2},{:.2},{:.3}",
                verts.len(),
                name,
                p.chunk_count,
                s(p.boxes),
                s(p.tie_check),
                s(p.partition),
                s(p.chunks),
                s(p.ploc),
                s(p.reinsertion),
                s(p.cwbvh),
                s(p.reorder),
                s(p.total()),
                p.jittered,
                mrays,
                nodes,
                tests,
                hashmap_s,
            );
        }
    }
}
