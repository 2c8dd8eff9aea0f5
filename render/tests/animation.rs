//! glTF animation end to end: the shipped animated scenes pose their nodes at a frame's time,
//! bad animations and frames are refused naming the fault, a frame renders the same whichever
//! sequence it is part of, and an unanimated load is bit-for-bit the still scene.
//!
//! Two measurements are `#[ignore]`d (run with `-- --ignored --nocapture`): the BVH rebuild
//! time of a 262k-triangle moving mesh, and the flicker table of docs/ANIMATION.md.

mod common;
use common::*;
use glam::Vec3A;
use hemifarm_render::film::Film;
use hemifarm_render::scene::MaterialKind;
use hemifarm_render::{FrameTime, LoadOptions, Method, RenderSettings, Scene};
use serde_json::{Value, json};
use std::time::Instant;

fn load_json_at(g: &Value, at: FrameTime) -> Result<Scene, String> {
    load_at(&serde_json::to_vec(g).unwrap(), at)
}

fn close(a: Vec3A, b: Vec3A, tol: f32) -> bool {
    (a - b).abs().max_element() < tol
}

/// Centre of the bounding box of the triangles with material `m` (the cube's, in the room).
fn centre_of_material(s: &Scene, m: u32) -> Vec3A {
    let (mut lo, mut hi) = (Vec3A::splat(f32::MAX), Vec3A::splat(f32::MIN));
    for (i, t) in s.triangles.iter().enumerate() {
        if t.material == m {
            let rt = &s.bvh.tris[i];
            // obvhs keeps e1 = v0 − v1 and e2 = v2 − v0.
            for p in [rt.v0, rt.v0 - rt.e1, rt.v0 + rt.e2] {
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
    }
    (lo + hi) * 0.5
}

#[test]
fn the_camera_moves_through_the_room() {
    let still = load("room");
    let f0 = frame("room_camera_move.gltf", 0);
    // Frame 0 is the room's own camera (its matrix, written as TRS).
    assert!(close(f0.camera.origin, still.camera.origin, 1e-5), "{:?}", f0.camera.origin);
    assert!(close(f0.camera.forward, still.camera.forward, 1e-4), "{:?} vs {:?}", f0.camera.forward, still.camera.forward);
    // Frame 24 is the middle key (t = 1 s): at (−1, 1.4, 1.4), turned 40° right.
    let f24 = frame("room_camera_move.gltf", 24);
    assert!(close(f24.camera.origin, Vec3A::new(-1.0, 1.4, 1.4), 1e-5), "{:?}", f24.camera.origin);
    let yaw = (-f24.camera.forward.x).atan2(-f24.camera.forward.z).to_degrees();
    assert!((yaw + 40.0).abs() < 0.01, "yaw {yaw}");
    // Frame 12 is halfway along the first segment, linearly.
    let f12 = frame("room_camera_move.gltf", 12);
    assert!(close(f12.camera.origin, Vec3A::new(-0.5, 1.45, 1.9), 1e-5), "{:?}", f12.camera.origin);
    let info = f12.animation.as_ref().unwrap();
    assert_eq!((info.fps, info.last_frame, info.channels, info.time), (24.0, 48, 2, Some(0.5)));
}

#[test]
fn the_cube_moves_and_the_walls_stay() {
    let still = load("room");
    let cube = still.materials.iter().position(|m| m.name == "cube_red").unwrap() as u32;
    assert_eq!(still.materials[cube as usize].kind, MaterialKind::Diffuse);
    let f0 = frame("room_moving_cube.gltf", 0);
    assert!(close(centre_of_material(&f0, cube), centre_of_material(&still, cube), 1e-5));
    // The CUBICSPLINE key at t = 1 s (frame 24) and, at frame 48, the last one.
    assert!(close(centre_of_material(&frame("room_moving_cube.gltf", 24), cube), Vec3A::new(-0.2, 0.5, -0.1), 1e-4));
    assert!(close(centre_of_material(&frame("room_moving_cube.gltf", 48), cube), Vec3A::new(-1.0, 0.5, -1.0), 1e-4));
    // The walls and the camera do not move.
    let f30 = frame("room_moving_cube.gltf", 30);
    assert_eq!(f30.camera.origin, still.camera.origin);
    assert_eq!(centre_of_material(&f30, 0), centre_of_material(&still, 0));
    // The STEP scale holds 0.8 from 1 s on: the cube's box is 0.8 m tall at frame 30.
    let h = |s: &Scene| {
        let ys: Vec<f32> = (0..s.triangles.len())
            .filter(|&i| s.triangles[i].material == cube)
            .flat_map(|i| {
                let t = &s.bvh.tris[i];
                [t.v0.y, t.v0.y - t.e1.y, t.v0.y + t.e2.y]
            })
            .collect();
        ys.iter().cloned().fold(f32::MIN, f32::max) - ys.iter().cloned().fold(f32::MAX, f32::min)
    };
    assert!(
        (h(&f30) - 0.8).abs() < 1e-4 && (h(&frame("room_moving_cube.gltf", 23)) - 1.0).abs() < 1e-4,
        "{} {}",
        h(&f30),
        h(&frame("room_moving_cube.gltf", 23))
    );
}

#[test]
fn without_a_frame_an_animated_scene_is_the_still_one_bit_for_bit() {
    let settings = RenderSettings { width: Some(32), height: Some(32), spp: Some(2), ..Default::default() };
    let still = render(&load("room"), &settings, 2, 16);
    let rest = Scene::load(&scenes_dir().join("room_moving_cube.gltf"), &LoadOptions::default()).unwrap();
    assert!(rest.warnings.iter().any(|w| w.contains("rest pose")), "{:?}", rest.warnings);
    assert_eq!(render(&rest, &settings, 2, 16).channels[0].data, still.channels[0].data);
}

#[test]
fn a_frame_renders_the_same_in_any_sequence() {
    // Frames rendered in a sequence (one thread, tiles in order) and alone (other threads and
    // tile order) are the same pixels, for both integrators.
    for method in [Method::Path, Method::Hemicache] {
        let settings = RenderSettings { width: Some(32), height: Some(32), spp: Some(2), method, ..Default::default() };
        let seq: Vec<Film> = (5..8).map(|f| render(&frame("room_moving_cube.gltf", f), &settings, 1, 16)).collect();
        let alone = render(&frame("room_moving_cube.gltf", 6), &settings, 3, 16);
        assert_eq!(seq[1].channels[0].data, alone.channels[0].data, "{method:?}");
        // And the frames do differ: the cube moved.
        assert_ne!(seq[0].channels[0].data, seq[1].channels[0].data, "{method:?}");
    }
}

/// Adds a one-channel animation of node 8 (the cube) to `g`, with raw key times and values.
fn with_animation(mut g: Value, times: &[f32], values: &[[f32; 3]], interp: &str) -> Value {
    let a = embed_accessors(
        &mut g,
        vec![
            (times.iter().flat_map(|t| t.to_le_bytes()).collect(), json!({"componentType": 5126, "count": times.len(), "type": "SCALAR"})),
            (
                values.iter().flatten().flat_map(|v| v.to_le_bytes()).collect(),
                json!({"componentType": 5126, "count": values.len(), "type": "VEC3"}),
            ),
        ],
    );
    g["animations"] = json!([{
        "name": "broken",
        "channels": [{"sampler": 0, "target": {"node": 8, "path": "translation"}}],
        "samplers": [{"input": a, "output": a + 1, "interpolation": interp}],
    }]);
    g
}

fn refuse(name: &str, r: Result<Scene, String>, expect: &[&str]) {
    match r {
        Ok(_) => panic!("{name}: accepted"),
        Err(e) => {
            for x in expect {
                assert!(e.contains(x), "{name}: error {e:?} does not mention {x:?}");
            }
        }
    }
}

#[test]
fn bad_animations_and_frames_are_refused_naming_the_fault() {
    let at = FrameTime::frame(1);
    let ok = with_animation(gltf("room.gltf"), &[0.0, 1.0], &[[0.0; 3], [1.0, 0.5, 0.0]], "LINEAR");
    assert!(load_json_at(&ok, at).is_ok());
    refuse(
        "count mismatch",
        load_json_at(&with_animation(gltf("room.gltf"), &[0.0, 1.0, 2.0], &[[0.0; 3], [1.0, 0.5, 0.0]], "LINEAR"), at),
        &["animation 0 (broken) channel 0 (sampler 0)", "3 input times need 3 output values", "has 2"],
    );
    refuse(
        "cubic count",
        load_json_at(&with_animation(gltf("room.gltf"), &[0.0, 1.0], &[[0.0; 3], [1.0, 0.5, 0.0]], "CUBICSPLINE"), at),
        &["channel 0", "need 6 output values"],
    );
    refuse(
        "times backwards",
        load_json_at(&with_animation(gltf("room.gltf"), &[0.0, 2.0, 1.0], &[[0.0; 3]; 3], "STEP"), at),
        &["animation 0 (broken)", "must increase", "key 2 is at 1 s"],
    );
    refuse(
        "NaN time",
        load_json_at(&with_animation(gltf("room.gltf"), &[0.0, f32::NAN], &[[0.0; 3]; 2], "STEP"), at),
        &["non-finite time"],
    );
    let mut missing = ok.clone();
    missing["animations"][0]["channels"][0]["target"]["node"] = json!(42);
    refuse("missing node", load_json_at(&missing, at), &["animation 0 (broken) channel 0", "targets node 42", "10 nodes"]);
    let mut path = ok.clone();
    path["animations"][0]["channels"][0]["target"]["path"] = json!("colour");
    refuse("unknown path", load_json_at(&path, at), &["channel 0", "unknown target path"]);
    // Frames: past the end, on a still scene, and a bad frame rate in the file.
    refuse("past the end", load_json_at(&ok, FrameTime::frame(25)), &["frame 25", "past the end", "last frame is 24"]);
    refuse("still scene", load_json_at(&gltf("room.gltf"), FrameTime::frame(3)), &["frame 3", "no animation"]);
    let mut fps = ok.clone();
    fps["scenes"][0]["extras"]["fps"] = json!(-5);
    refuse("bad fps", load_json_at(&fps, at), &["fps", "-5"]);
    // extras.fps moves the end: 1 s at 10 fps is frame 10.
    fps["scenes"][0]["extras"]["fps"] = json!(10);
    assert_eq!(load_json_at(&fps, FrameTime::frame(10)).unwrap().animation.unwrap().last_frame, 10);
    refuse("past the end at 10 fps", load_json_at(&fps, FrameTime::frame(11)), &["frame 11", "at 10 fps"]);
    // The settings' fps wins over the file's.
    assert!(load_json_at(&fps, FrameTime { frame: Some(24), fps: Some(24.0) }).is_ok());
}

/// A `n`×`n` grid of quads (2n² triangles) in the plane y = 0, as vertex triples.
fn grid(n: usize, offset: Vec3A) -> Vec<[Vec3A; 3]> {
    let mut v = Vec::with_capacity(2 * n * n);
    let s = 1.0 / n as f32;
    for i in 0..n {
        for j in 0..n {
            let p = |a: usize, b: usize| offset + Vec3A::new(a as f32 * s, ((a * 7 + b * 13) % 17) as f32 * 1e-3, b as f32 * s);
            v.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
            v.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
        }
    }
    v
}

#[test]
#[ignore = "a measurement: cargo test --release -p hemifarm-render --test animation -- --ignored bvh_rebuild --nocapture"]
fn bvh_rebuild_time_of_a_moving_262k_triangle_mesh() {
    // 362² quads = 262 088 triangles, moved per frame as an animated node would be.
    let n = 362;
    let (mut times, mut core) = (Vec::new(), Vec::new());
    for f in 0..5 {
        let verts = grid(n, Vec3A::new(0.01 * f as f32, 0.0, 0.0));
        let t0 = Instant::now();
        let (bvh, _) = hemifarm_render::bvh::Bvh::build(&verts);
        times.push(t0.elapsed().as_secs_f64());
        assert_eq!(bvh.tris.len(), verts.len());
        // The same build through obvhs directly, for its split: the binary BVH build (what a
        // refit would replace) against the whole, which adds the conversion to the wide BVH.
        let tris: Vec<obvhs::triangle::Triangle> =
            verts.iter().map(|v| obvhs::triangle::Triangle { v0: v[0], v1: v[1], v2: v[2] }).collect();
        let mut c = std::time::Duration::default();
        obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, obvhs::BvhBuildParams::medium_build(), &mut c);
        core.push(c.as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    core.sort_by(f64::total_cmp);
    println!(
        "bvh rebuild, {} triangles: median {:.3} s (min {:.3}, max {:.3}) over 5 frames; of which the binary BVH build, median {:.3} s",
        2 * n * n,
        times[2],
        times[0],
        times[4],
        core[2]
    );
}

// --- flicker -------------------------------------------------------------------------------
