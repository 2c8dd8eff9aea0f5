//! Traversal benchmark (issue 2): the renderer's BVH queries ([`hemifarm_render::bvh::Bvh::intersect`]
//! and [`hemifarm_render::bvh::Bvh::occluded`], wrapper included) against bare obvhs
//! (`CwBvh::ray_traverse` / `ray_traverse_miss` with `RtTriangle::intersect` on pre-built
//! `Ray`s) on the same tree and the same rays, single-threaded, alternating A/B so load drifts
//! hit both alike. Rays: one camera ray per pixel and one cosine-weighted bounce from each hit,
//! generated deterministically; occlusion queries end just short of each ray's closest hit
//! (unoccluded shadow segments, which must traverse the whole way). Timing is per block of
//! rays, A and B back to back, and the best time counts is the sum over blocks of each block's
//! fastest repeat, which filters out preemption by other processes on a loaded machine. Scenes: `room`, and a displaced sphere of ≥ 100k triangles
//! inside a box (made here, so it needs no file).

use crate::plan::Plan;
use anyhow::{Context, Result};
use glam::{Mat4, Vec3, Vec3A};
use hemifarm_render::bvh::Bvh;
use hemifarm_render::camera::Camera;
use hemifarm_render::sampling::{Frame, cosine_hemisphere, mix64};
use hemifarm_render::{LoadOptions, Scene};
use obvhs::ray::{Ray, RayHit};
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

#[derive(Clone, Debug, serde::Serialize)]
pub struct TraversalRow {
    pub scene: String,
    pub triangles: usize,
    pub rays: usize,
    /// `closest` or `occluded`.
    pub query: String,
    /// `renderer` or `bare-obvhs`.
    pub implementation: String,
    pub best_seconds: f64,
    pub median_seconds: f64,
    /// Rays per second per thread, from the best of the repeats.
    pub rays_per_second: f64,
    /// best renderer seconds / best bare seconds (1 on the bare rows).
    pub overhead: f64,
    pub repeats: usize,
}

pub(super) struct TestRay {
    origin: Vec3A,
    dir: Vec3A,
    /// For the occlusion query: just short of the closest hit (an unoccluded shadow segment,
    /// the worst case: the whole segment is traversed), or infinity for rays that escape.
    tmax_occ: f32,
}

/// Camera rays through pixel centres and one cosine bounce off each hit's front side.
pub(super) fn make_rays(bvh: &Bvh, cam: &Camera, size: u32) -> Vec<TestRay> {
    let mut rays = Vec::with_capacity((size * size * 2) as usize);
    let mut bounces = Vec::new();
    for y in 0..size {
        for x in 0..size {
            let (o, d) = cam.ray(size, size, x as f32 + 0.5, y as f32 + 0.5);
            rays.push(TestRay { origin: o, dir: d, tmax_occ: f32::INFINITY });
            if let Some(h) = bvh.intersect(o, d, f32::INFINITY) {
                let p = bvh.hit_point(o, d, &h);
                let ng = bvh.tris[h.prim as usize].ng;
                let mut n = -ng.normalize_or_zero();
                if n.dot(d) > 0.0 {
                    n = -n;
                }
                let r = mix64(((y as u64) << 32) | x as u64);
                let u = glam::Vec2::new((r >> 40) as f32 / (1u64 << 24) as f32, ((r >> 16) & 0xff_ffff) as f32 / (1u64 << 24) as f32);
                let dir = Frame::new(n).to_world(cosine_hemisphere(u)).normalize();
                bounces.push(TestRay { origin: hemifarm_render::bvh::offset_origin(p, n, dir), dir, tmax_occ: f32::INFINITY });
            }
        }
    }
    rays.extend(bounces);
    for r in &mut rays {
        r.tmax_occ = bvh.intersect(r.origin, r.dir, f32::INFINITY).map(|h| h.t * 0.999).unwrap_or(f32::INFINITY);
    }
    rays
}

/// A sphere of radius ~1 displaced by a few sine octaves, `n`×`n`/2 quads → n² triangles,
/// inside a 6 m box; flat triangles, no shared vertices, like the scenes.
fn displaced_sphere(n: u32) -> Vec<[Vec3A; 3]> {
    let (nphi, nth) = (n, n / 2);
    let p = |i: u32, j: u32| {
        let phi = i as f32 / nphi as f32 * std::f32::consts::TAU;
        let th = j as f32 / nth as f32 * std::f32::consts::PI;
        let r = 1.0 + 0.08 * (7.0 * phi).sin() * (5.0 * th).sin() + 0.03 * (23.0 * phi + 1.0).sin() * (19.0 * th).cos();
        Vec3A::new(r * th.sin() * phi.cos(), r * th.cos(), r * th.sin() * phi.sin())
    };
    let mut v = Vec::with_capacity((n * n) as usize + 12);
    for j in 0..nth {
        for i in 0..nphi {
            let (a, b, c, d) = (p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1));
            v.push([a, b, c]);
            v.push([a, c, d]);
        }
    }
    let s = 3.0;
    let c = |x: f32, y: f32, z: f32| Vec3A::new(x * s, y * s, z * s);
    for (a, b, cc, d) in [
        (c(-1., -1., -1.), c(1., -1., -1.), c(1., -1., 1.), c(-1., -1., 1.)),
        (c(-1., 1., -1.), c(-1., 1., 1.), c(1., 1., 1.), c(1., 1., -1.)),
        (c(-1., -1., -1.), c(-1., 1., -1.), c(1., 1., -1.), c(1., -1., -1.)),
        (c(-1., -1., 1.), c(1., -1., 1.), c(1., 1., 1.), c(-1., 1., 1.)),
        (c(-1., -1., -1.), c(-1., -1., 1.), c(-1., 1., 1.), c(-1., 1., -1.)),
        (c(1., -1., -1.), c(1., 1., -1.), c(1., 1., 1.), c(1., -1., 1.)),
    ] {
        v.push([a, b, cc]);
        v.push([a, cc, d]);
    }
    v
}

fn time_it(f: &mut dyn FnMut() -> f32) -> f64 {
    let t = Instant::now();
    black_box(f());
    t.elapsed().as_secs_f64()
}

/// Rays per timed block: a block takes about a millisecond, shorter than a scheduler slice, so
/// the fastest of the repeats of each block is one that no other process interrupted.
const BLOCK: usize = 2048;

fn ours(bvh: &Bvh, rays: &[TestRay], closest: bool) -> f32 {
    let mut acc = 0.0f32;
    for r in rays {
        if closest {
            if let Some(h) = bvh.intersect(black_box(r.origin), black_box(r.dir), f32::INFINITY) {
                acc += h.t;
            }
        } else if bvh.occluded(black_box(r.origin), black_box(r.dir), r.tmax_occ) {
            acc += 1.0;
        }
    }
    acc
}

fn bare(bvh: &Bvh, rays: &[Ray], closest: bool) -> f32 {
    let mut acc = 0.0f32;
    let tris = &bvh.tris;
    for r in rays {
        let r = *black_box(r);
        if closest {
            let mut hit = RayHit::none();
            if bvh.cwbvh.ray_traverse(r, &mut hit, |ray, id| tris[id].intersect(ray)) {
                acc += hit.t;
            }
        } else if !bvh.cwbvh.ray_traverse_miss(r, |ray, id| tris[id].intersect(ray)) {
            acc += 1.0;
        }
    }
    acc
}

pub(super) fn measure(scene: &str, bvh: &Bvh, rays: &[TestRay], repeats: usize) -> Vec<TraversalRow> {
    let pre: Vec<Ray> = rays.iter().map(|r| Ray::new(r.origin, r.dir, 0.0, f32::INFINITY)).collect();
    let pre_occ: Vec<Ray> = rays.iter().map(|r| Ray::new(r.origin, r.dir, 0.0, r.tmax_occ)).collect();
    let blocks = rays.len().div_ceil(BLOCK);
    let mut out = Vec::new();
    for query in ["closest", "occluded"] {
        let closest = query == "closest";
        let pre = if closest { &pre } else { &pre_occ };
        // Per block, the fastest repeat; per repeat, the whole pass (for the median).
        let (mut ob, mut bb) = (vec![f64::INFINITY; blocks], vec![f64::INFINITY; blocks]);
        let (mut ours_pass, mut bare_pass) = (Vec::new(), Vec::new());
        for _ in 0..repeats {
            let (mut to, mut tb) = (0.0, 0.0);
            for k in 0..blocks {
                let range = k * BLOCK..((k + 1) * BLOCK).min(rays.len());
                let a = time_it(&mut || ours(bvh, &rays[range.clone()], closest));
                let b = time_it(&mut || bare(bvh, &pre[range.clone()], closest));
                ob[k] = ob[k].min(a);
                bb[k] = bb[k].min(b);
                to += a;
                tb += b;
            }
            ours_pass.push(to);
            bare_pass.push(tb);
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        };
        let (ob, om) = (ob.iter().sum::<f64>(), median(&mut ours_pass));
        let (bb, bm) = (bb.iter().sum::<f64>(), median(&mut bare_pass));
        for (imp, best, med, overhead) in [("renderer", ob, om, ob / bb), ("bare-obvhs", bb, bm, 1.0)] {
            out.push(TraversalRow {
                scene: scene.into(),
                triangles: bvh.tris.len(),
                rays: rays.len(),
                query: query.into(),
                implementation: imp.into(),
                best_seconds: best,
                median_seconds: med,
                rays_per_second: rays.len() as f64 / best,
                overhead,
                repeats,
            });
        }
    }
    out
}

pub fn run(plan: &Plan, scene_dir: &Path) -> Result<Vec<TraversalRow>> {
    let repeats = if plan.quick { 2 } else { 9 };
    let size = plan.traversal_size;
    let mut out = Vec::new();

    let p = scene_dir.join("room.gltf");
    let room = Scene::load(&p, &LoadOptions::default()).with_context(|| format!("traversal scene {}", p.display()))?;
    let rays = make_rays(&room.bvh, &room.camera, size);
    out.extend(measure("room", &room.bvh, &rays, repeats));

    // n² sphere triangles: the smallest power-of-two grid at or above the plan's count.
    let n = ((plan.traversal_tris as f64).sqrt().ceil() as u32).next_power_of_two();
    let verts = displaced_sphere(n);
    let (bvh, _) = Bvh::build(&verts);
    let eye = Vec3::new(0.4, 0.6, 2.8);
    let fwd = (-eye).normalize();
    let right = fwd.cross(Vec3::Y).normalize();
    let up = right.cross(fwd);
    let world = Mat4::from_cols(right.extend(0.0), up.extend(0.0), (-fwd).extend(0.0), eye.extend(1.0));
    let cam = Camera::from_world(world, 50f32.to_radians(), Some(1.0)).context("sphere camera")?;
    let rays = make_rays(&bvh, &cam, size);
    out.extend(measure("displaced_sphere", &bvh, &rays, repeats));
    Ok(out)
}

/// The measurements as OUT/traversal.csv (one column per [`TraversalRow`] field, in order).
pub fn write_csv(path: &Path, rows: &[TraversalRow]) -> Result<()> {
    crate::csvfile::write(path, rows)
}
