//! A rigidly moving mesh as an instance of a two-level BVH: its hits are the flat BVH's, a
//! frame posed from another frame's scene is the loaded frame bit for bit, and (a measurement,
//! `#[ignore]`d) what a frame's scene update costs on a 262k-triangle mesh.
//!
//! The scene is `room_moving_cube.gltf` with the cube's mesh replaced by a bumpy sheet of
//! 2·n² triangles: it slides, turns and shrinks with the cube's animation.

mod common;
use common::*;
use glam::Vec3A;
use hemifarm_render::bvh::Bvh;
use hemifarm_render::{FrameTime, Method, RenderSettings, Scene};
use serde_json::json;
use std::time::Instant;

/// `room_moving_cube.gltf` whose moving node (8) holds an `n`×`n` grid of quads, 0.8 m wide,
/// with bumps of a few cm, instead of the cube.
fn moving_sheet(n: usize) -> Vec<u8> {
    let mut g = gltf("room_moving_cube.gltf");
    let mut positions: Vec<u8> = Vec::new();
    for i in 0..=n {
        for j in 0..=n {
            let (x, z) = (i as f32 / n as f32 - 0.5, j as f32 / n as f32 - 0.5);
            let y = 0.03 * ((i * 7 + j * 13) % 11) as f32 / 11.0 + 0.1 * (x * 9.0).sin() * (z * 7.0).cos();
            positions.extend([0.8 * x, y, 0.8 * z].iter().flat_map(|v| v.to_le_bytes()));
        }
    }
    let mut indices: Vec<u8> = Vec::new();
    let at = |i: usize, j: usize| (i * (n + 1) + j) as u32;
    for i in 0..n {
        for j in 0..n {
            let q = [at(i, j), at(i, j + 1), at(i + 1, j + 1), at(i, j), at(i + 1, j + 1), at(i + 1, j)];
            indices.extend(q.iter().flat_map(|v| v.to_le_bytes()));
        }
    }
    let count = (n + 1) * (n + 1);
    let a = embed_accessors(
        &mut g,
        vec![
            (positions, json!({"componentType": 5126, "count": count, "type": "VEC3", "min": [-0.4, -0.2, -0.4], "max": [0.4, 0.2, 0.4]})),
            (indices, json!({"componentType": 5125, "count": 6 * n * n, "type": "SCALAR"})),
        ],
    );
    g["meshes"][8]["primitives"] = json!([{"attributes": {"POSITION": a}, "indices": a + 1, "material": 1, "mode": 4}]);
    serde_json::to_vec(&g).unwrap()
}

/// A deterministic value in [0, 1) from (i, k).
fn rnd(i: u64, k: u64) -> f32 {
    let mut z = (i * 8 + k).wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
}

/// Ray `i`: from a random point in the room, in a random direction or (even `i`) at a random
/// point of a random triangle of `moving`.
fn random_ray(s: &Scene, moving: &[u32], i: u64) -> (Vec3A, Vec3A) {
    let o = Vec3A::new(-1.9 + 3.8 * rnd(i, 0), 0.05 + 2.4 * rnd(i, 1), -1.9 + 3.8 * rnd(i, 2));
    if i % 2 == 0 {
        let v = s.bvh.vertices(moving[(rnd(i, 3) * moving.len() as f32) as usize % moving.len()]);
        let (a, b) = (rnd(i, 4), rnd(i, 5));
        let (a, b) = if a + b > 1.0 { (1.0 - a, 1.0 - b) } else { (a, b) };
        return (o, (v[0] + (v[1] - v[0]) * a + (v[2] - v[0]) * b - o).normalize());
    }
    let (z, phi) = (2.0 * rnd(i, 3) - 1.0, std::f32::consts::TAU * rnd(i, 4));
    let r = (1.0 - z * z).sqrt();
    (o, Vec3A::new(r * phi.cos(), z, r * phi.sin()))
}

/// A flat BVH over `s`'s triangles (the scene's own, in the flat tree's order).
fn flat_bvh(s: &Scene) -> Bvh {
    let world: Vec<[Vec3A; 3]> = (0..s.bvh.tris.len() as u32).map(|p| s.bvh.vertices(p)).collect();
    // The tree is built over the corners; the triangles tested are the scene's own (corners
    // rebuilt from obvhs's edges need not give its edges back bit for bit).
    let (mut flat, order) = Bvh::build(&world);
    flat.tris = order.iter().map(|&i| s.bvh.tris[i as usize]).collect();
    flat
}

fn moving_triangles(s: &Scene) -> Vec<u32> {
    (0..s.triangles.len() as u32).filter(|&p| s.triangles[p as usize].material == 1).collect()
}

/// Closest hits and occlusion of `s`'s two-level BVH against a flat BVH built over the same
/// world-space triangles, on `rays` random rays inside the room, half of them aimed at the
/// moving mesh: the same distance bit for bit, and the same triangle unless two triangles are
/// hit at exactly that distance. Returns the number of such ties.
fn assert_two_level_is_flat(s: &Scene, rays: u64) -> usize {
    assert!(s.bvh.is_two_level());
    let flat = flat_bvh(s);
    let moving = moving_triangles(s);
    let mut ties = 0;
    for i in 0..rays {
        let (o, d) = random_ray(s, &moving, i);
        let (a, b) = (s.bvh.intersect(o, d, f32::INFINITY), flat.intersect(o, d, f32::INFINITY));
        assert_eq!(a.map(|h| h.t.to_bits()), b.map(|h| h.t.to_bits()), "ray {i}: distance");
        if let (Some(a), Some(b)) = (a, b) {
            if s.bvh.vertices(a.prim) != flat.vertices(b.prim) {
                ties += 1;
            }
            for tmax in [a.t * 0.999, a.t * 1.001] {
                assert_eq!(s.bvh.occluded(o, d, tmax), flat.occluded(o, d, tmax), "ray {i}: occlusion before {tmax}");
            }
        }
    }
    ties
}

#[test]
fn the_two_level_bvh_hits_what_the_flat_one_hits() {
    let sheet = moving_sheet(24);
    for f in [0, 17, 30, 48] {
        let s = load_at(&sheet, FrameTime::frame(f)).unwrap();
        let ties = assert_two_level_is_flat(&s, 3000);
        assert!(ties <= 3, "frame {f}: {ties} rays hit another triangle at the same distance");
    }
    let cube = std::fs::read(scenes_dir().join("room_moving_cube.gltf")).unwrap();
    assert_two_level_is_flat(&load_at(&cube, FrameTime::frame(30)).unwrap(), 2000);
    // Nothing moves in the camera move: one flat tree, as a still's.
    let camera = std::fs::read(scenes_dir().join("room_camera_move.gltf")).unwrap();
    assert!(!load_at(&camera, FrameTime::frame(30)).unwrap().bvh.is_two_level());
}

#[test]
fn a_frame_posed_from_another_is_the_loaded_frame_bit_for_bit() {
    let sheet = moving_sheet(12);
    let first = load_at(&sheet, FrameTime::frame(5)).unwrap();
    let mut prev = first.repose(FrameTime::frame(6)).unwrap().unwrap();
    for f in [30, 48, 2] {
        let posed = prev.repose(FrameTime::frame(f)).unwrap().unwrap();
        let loaded = load_at(&sheet, FrameTime::frame(f)).unwrap();
        let vertices = |s: &Scene| (0..s.bvh.tris.len() as u32).map(|p| s.bvh.vertices(p)).collect::<Vec<_>>();
        assert_eq!(vertices(&posed), vertices(&loaded), "frame {f}: triangles");
        assert_eq!(posed.bvh.cwbvh.total_aabb, loaded.bvh.cwbvh.total_aabb, "frame {f}");
        for method in [Method::Path, Method::Hemicache] {
            let settings = RenderSettings { width: Some(24), height: Some(24), spp: Some(2), method, ..Default::default() };
            assert_eq!(render(&posed, &settings, 2, 12).channels[0].data, render(&loaded, &settings, 2, 12).channels[0].data, "frame {f}");
        }
        prev = posed;
    }
    // The rest pose is loaded, not posed; a still scene has no frames to pose.
    assert!(first.repose(FrameTime::default()).is_none());
    let still = load("room");
    assert!(still.repose(FrameTime::frame(1)).unwrap().unwrap_err().to_string().contains("no animation"));
}

#[test]
#[ignore = "a measurement: cargo test --release -p hemifarm-render --test moving_mesh -- --ignored scene_update --nocapture"]
fn scene_update_of_a_moving_262k_triangle_mesh() {
    // 362² quads = 262 088 triangles on the moving node. HEMIFARM_MOVING_MESH=PATH also writes
    // the scene there (for `hemifarm render --frames ... --frame-chunk K`).
    let sheet = moving_sheet(362);
    if let Ok(path) = std::env::var("HEMIFARM_MOVING_MESH") {
        std::fs::write(&path, &sheet).unwrap();
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (mut loads, mut poses) = (Vec::new(), Vec::new());
    let mut scene = load_at(&sheet, FrameTime::frame(0)).unwrap();
    assert!(scene.bvh.is_two_level());
    // Alternating, so the machine's load bends both alike: a whole load of frame f, then the
    // same frame posed from the frame before.
    for f in 1..=5 {
        let t = Instant::now();
        let loaded = load_at(&sheet, FrameTime::frame(f)).unwrap();
        loads.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let posed = scene.repose(FrameTime::frame(f)).unwrap().unwrap();
        poses.push(t.elapsed().as_secs_f64());
        assert_eq!(posed.triangle_count, loaded.triangle_count);
        scene = posed;
    }
    let (load, pose) = (median(loads), median(poses));
    println!(
        "{} triangles: load of a frame (parse, walk, every BVH) median {load:.3} s; scene update (repose: the moving mesh transformed, top level built) median {pose:.4} s; ratio {:.1}x",
        scene.triangle_count,
        load / pose
    );
    // What the two levels cost a ray: closest hits of the same rays through the scene's BVH and
    // a flat one over the same triangles, alternating, 5 rounds of 200k rays.
    let (flat, moving) = (flat_bvh(&scene), moving_triangles(&scene));
    let rays: Vec<(Vec3A, Vec3A)> = (0..200_000).map(|i| random_ray(&scene, &moving, i)).collect();
    let time = |bvh: &Bvh| {
        let t = Instant::now();
        let hits = rays.iter().filter(|(o, d)| bvh.intersect(*o, *d, f32::INFINITY).is_some()).count();
        (t.elapsed().as_secs_f64(), hits)
    };
    let (mut two, mut one) = (Vec::new(), Vec::new());
    for _ in 0..5 {
        let (a, ha) = time(&scene.bvh);
        let (b, hb) = time(&flat);
        assert_eq!(ha, hb);
        two.push(a);
        one.push(b);
    }
    let (two, one) = (median(two), median(one));
    println!("closest hits of 200k rays: two-level {two:.4} s, flat {one:.4} s (median of 5); two-level / flat {:.2}", two / one);
}
