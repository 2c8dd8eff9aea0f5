//! Hostile scenes: small files that ask for unbounded work. Each is built here from
//! `room.gltf` and must be refused with an error naming the limit and the node, or accepted,
//! in a few seconds (the bounds are generous ceilings for a loaded 2-core machine, not
//! benchmarks: before the limits, the 21-level chain ran for over ten minutes).

mod common;
use base64::Engine;
use common::*;
use hemifarm_render::{Limits, LoadOptions, Scene};
use serde_json::{Value, json};
use std::time::{Duration, Instant};

/// A ceiling on load time that only a pathology would exceed.
const FAST: Duration = Duration::from_secs(5);

fn room() -> Value {
    serde_json::from_slice(&std::fs::read(scenes_dir().join("room.gltf")).unwrap()).unwrap()
}

/// Loads `g` with `limits`, asserting it took less than [`FAST`].
fn timed_load(what: &str, g: &Value, limits: &Limits) -> Result<Scene, String> {
    let bytes = serde_json::to_vec(g).unwrap();
    let t = Instant::now();
    let r = Scene::from_gltf_slice_with_limits(&bytes, None, &LoadOptions::default(), limits).map_err(|e| e.to_string());
    let took = t.elapsed();
    // Printed for docs/RELIABILITY.md (`--nocapture`).
    eprintln!(
        "{what}: {} bytes, {took:.2?}: {}",
        bytes.len(),
        r.as_ref().map(|s| format!("accepted, {} triangles", s.triangle_count)).unwrap_or_else(|e| e.clone())
    );
    assert!(took < FAST, "{what}: {} bytes took {took:?} to load", bytes.len());
    r
}

fn refused(what: &str, g: &Value, limits: &Limits, expect: &[&str]) {
    match timed_load(what, g, limits) {
        Ok(s) => panic!("{what}: accepted ({} triangles, {} lights)", s.triangle_count, s.lights.len()),
        Err(msg) => {
            for e in expect {
                assert!(msg.contains(e), "{what}: error {msg:?} does not mention {e:?}");
            }
        }
    }
}

/// Appends a chain of `levels` nodes under a new scene root, node k listing node k+1 as its
/// child twice, so the last node (`leaf`) is reached by 2^(levels-1) paths. Returns the index
/// of the leaf node.
fn add_doubling_chain(g: &mut Value, levels: usize, leaf: Value) -> usize {
    let nodes = g["nodes"].as_array_mut().unwrap();
    let first = nodes.len();
    for k in 0..levels - 1 {
        nodes.push(json!({"name": format!("level{k}"), "children": [first + k + 1, first + k + 1]}));
    }
    nodes.push(leaf);
    g["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(first));
    first + levels - 1
}

fn add_point_light(g: &mut Value) {
    g["extensionsUsed"].as_array_mut().unwrap().push(json!("KHR_lights_punctual"));
    g["extensions"] = json!({"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 10.0}]}});
}

#[test]
fn a_doubling_chain_of_21_levels_is_refused_at_the_node_instance_limit() {
    let mut g = room();
    let bytes_before = serde_json::to_vec(&g).unwrap().len();
    add_doubling_chain(&mut g, 21, json!({"name": "bottom", "mesh": 8}));
    // The file: a few KB that expand to 2^20 instances of the cube mesh.
    assert!(serde_json::to_vec(&g).unwrap().len() - bytes_before < 2000);
    refused("21-level chain", &g, &Limits::default(), &["max_node_instances", "node ", "(level", "1000000"]);
}

#[test]
fn a_doubling_chain_within_the_limits_counts_every_visit() {
    let mut g = room();
    add_doubling_chain(&mut g, 11, json!({"name": "bottom", "mesh": 8}));
    // 2^10 instances of the 12-triangle cube, all at the same place (coincident: the jittered
    // BVH build), plus the room's 36 triangles.
    let s = timed_load("11-level chain", &g, &Limits::default()).unwrap();
    assert_eq!(s.triangle_count, 36 + 1024 * 12);
    // The same file under a triangle limit just below what it expands to.
    let limits = Limits { max_triangles: 36 + 1024 * 12 - 1, ..Limits::default() };
    refused("11-level chain, triangle limit", &g, &limits, &["max_triangles", "node "]);
    let limits = Limits { max_node_instances: 10 + 2047 - 1, ..Limits::default() };
    refused("11-level chain, instance limit", &g, &limits, &["max_node_instances"]);
    let limits = Limits { max_node_instances: 10 + 2047, ..Limits::default() };
    assert!(timed_load("11-level chain, instance limit met exactly", &g, &limits).is_ok());
}

#[test]
fn two_to_the_22_point_lights_are_refused_at_the_light_limit() {
    let mut g = room();
    add_point_light(&mut g);
    add_doubling_chain(&mut g, 23, json!({"name": "bulb", "extensions": {"KHR_lights_punctual": {"light": 0}}}));
    refused("2^22 lights", &g, &Limits::default(), &["max_lights", "(level", "65536"]);
}

#[test]
fn two_to_the_22_cameras_are_refused_at_the_camera_limit() {
    let mut g = room();
    add_doubling_chain(&mut g, 23, json!({"name": "eye", "camera": 0}));
    refused("2^22 cameras", &g, &Limits::default(), &["max_cameras", "(level"]);
}

#[test]
fn a_thousand_lights_are_accepted() {
    let mut g = room();
    add_point_light(&mut g);
    add_doubling_chain(&mut g, 11, json!({"name": "bulb", "extensions": {"KHR_lights_punctual": {"light": 0}}}));
    let s = timed_load("1024 lights", &g, &Limits::default()).unwrap();
    // 1024 point lights and the room's area light.
    assert_eq!(s.lights.len(), 1025);
}

#[test]
fn a_cycle_is_an_error_naming_the_node() {
    let mut g = room();
    let n = g["nodes"].as_array().unwrap().len();
    let nodes = g["nodes"].as_array_mut().unwrap();
    nodes.push(json!({"name": "a", "children": [n + 1]}));
    nodes.push(json!({"name": "b", "children": [n]}));
    g["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(n));
    // The gltf crate may refuse the cycle itself; if not, the walk must.
    match timed_load("cycle", &g, &Limits::default()) {
        Ok(_) => panic!("a cyclic node graph was accepted"),
        Err(msg) => assert!(msg.contains("cycle") || msg.contains("glTF"), "{msg}"),
    }
}

#[test]
fn deep_but_acyclic_hierarchies_hit_the_depth_limit() {
    let mut g = room();
    let nodes = g["nodes"].as_array_mut().unwrap();
    let first = nodes.len();
    for k in 0..300 {
        nodes.push(json!({"name": format!("d{k}"), "children": if k < 299 { json!([first + k + 1]) } else { json!([]) }}));
    }
    g["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(first));
    refused("300 levels", &g, &Limits::default(), &["256", "max_depth"]);
}

/// Replaces mesh 8 (the cube) with one primitive of `positions` and `indices`, in a second buffer.
fn set_cube_mesh(g: &mut Value, positions: &[[f32; 3]], indices: &[u32]) {
    let mut bytes: Vec<u8> = positions.iter().flatten().flat_map(|f| f.to_le_bytes()).collect();
    let pos_len = bytes.len();
    bytes.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    let uri = format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bytes));
    g["buffers"].as_array_mut().unwrap().push(json!({"byteLength": bytes.len(), "uri": uri}));
    let buf = g["buffers"].as_array().unwrap().len() - 1;
    let views = g["bufferViews"].as_array_mut().unwrap();
    views.push(json!({"buffer": buf, "byteOffset": 0, "byteLength": pos_len}));
    views.push(json!({"buffer": buf, "byteOffset": pos_len, "byteLength": bytes.len() - pos_len}));
    let v = views.len();
    let (lo, hi) = positions.iter().fold(([f32::MAX; 3], [f32::MIN; 3]), |(mut lo, mut hi), p| {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
        (lo, hi)
    });
    let accs = g["accessors"].as_array_mut().unwrap();
    accs.push(json!({"bufferView": v - 2, "componentType": 5126, "count": positions.len(), "type": "VEC3", "min": lo, "max": hi}));
    accs.push(json!({"bufferView": v - 1, "componentType": 5125, "count": indices.len(), "type": "SCALAR"}));
    let a = accs.len();
    g["meshes"][8]["primitives"] = json!([{"attributes": {"POSITION": a - 2}, "indices": a - 1, "material": 1}]);
}

#[test]
fn twenty_thousand_coincident_triangles_load_fast() {
    // The file: indices 0,1,2 repeated; the BVH build was quadratic on it (25 s).
    let mut g = room();
    let idx: Vec<u32> = (0..20_000).flat_map(|_| [0, 1, 2]).collect();
    set_cube_mesh(&mut g, &[[0.0, 0.1, 0.0], [0.3, 0.1, 0.0], [0.0, 0.4, 0.0]], &idx);
    let s = timed_load("20,000 coincident triangles", &g, &Limits::default()).unwrap();
    assert_eq!(s.triangle_count, 36 - 12 + 20_000);
}

#[test]
fn twenty_thousand_triangles_in_an_evenly_spaced_row_load_fast() {
    // Equal boxes at equal spacing tie obvhs's PLOC costs as coincident ones do (52 s before).
    let mut g = room();
    let mut pos = Vec::new();
    for i in 0..20_000 {
        let x = -1.0 + i as f32 / 8192.0;
        pos.extend([[x, 0.1, -0.5], [x + 1.0 / 16384.0, 0.1, -0.5], [x, 0.2, -0.5]]);
    }
    let idx: Vec<u32> = (0..60_000).collect();
    set_cube_mesh(&mut g, &pos, &idx);
    let s = timed_load("20,000 triangles in a row", &g, &Limits::default()).unwrap();
    assert_eq!(s.triangle_count, 36 - 12 + 20_000);
}

#[test]
fn a_huge_position_accessor_instanced_many_times_costs_its_triangles_not_its_vertices() {
    // 200,000 vertices, one triangle, 2^12 instances: transforming every vertex per instance
    // would be 8e8 transforms; only the referenced three are.
    let mut g = room();
    let mut pos = vec![[0.0f32, 0.0, 0.0]; 200_000];
    pos[1] = [0.1, 0.0, 0.0];
    pos[2] = [0.0, 0.1, 0.0];
    set_cube_mesh(&mut g, &pos, &[0, 1, 2]);
    g["nodes"][8].as_object_mut().unwrap().remove("mesh");
    add_doubling_chain(&mut g, 13, json!({"name": "tri", "mesh": 8}));
    let s = timed_load("big accessor instanced", &g, &Limits::default()).unwrap();
    assert_eq!(s.triangle_count, 24 + 4096);
}

#[test]
fn accessor_bytes_are_limited() {
    let g = room();
    // The loader reads POSITION and indices only: the room's 72 vertices (864 bytes) and 108
    // u32 indices (432 bytes).
    refused("accessor limit", &g, &Limits { max_accessor_bytes: 500, ..Limits::default() }, &["max_accessor_bytes", "accessor "]);
    refused("accessor limit", &g, &Limits { max_accessor_bytes: 1295, ..Limits::default() }, &["max_accessor_bytes"]);
    assert!(timed_load("accessor limit met", &g, &Limits { max_accessor_bytes: 1296, ..Limits::default() }).is_ok());
}

#[test]
fn the_wall_clock_budget_is_checked() {
    refused("zero time budget", &room(), &Limits { max_load_time: Some(Duration::ZERO), ..Limits::default() }, &["max_load_time"]);
}

#[test]
fn warnings_are_one_per_mesh_not_one_per_instance() {
    let mut g = room();
    g["meshes"][8]["primitives"][0]["mode"] = json!(0); // POINTS: skipped with a warning
    add_doubling_chain(&mut g, 11, json!({"name": "bottom", "mesh": 8}));
    let s = timed_load("warnings", &g, &Limits::default()).unwrap();
    assert_eq!(s.warnings.iter().filter(|w| w.contains("mode")).count(), 1, "{:?}", s.warnings);
}

/// The measurement behind docs/RELIABILITY.md: obvhs's own build against [`hemifarm_render::bvh::Bvh::build`]
/// on tie-prone input (coincident copies; equal triangles evenly spaced in a row). Ignored by
/// default because the plain obvhs build takes about a minute here:
///   cargo test --release -p hemifarm-render --test hostile -- --ignored --nocapture
#[test]
#[ignore]
fn measure_obvhs_plain_build_against_ours_on_ties() {
    use glam::Vec3A;
    use obvhs::triangle::Triangle;
    let cases: [(&str, fn(usize) -> [Vec3A; 3]); 2] = [
        ("coincident", |_| [Vec3A::new(0.0, 0.0, 0.0), Vec3A::new(1.0, 0.0, 0.0), Vec3A::new(0.0, 1.0, 0.0)]),
        ("row", |i| {
            let x = i as f32;
            [Vec3A::new(x, 0.0, 0.0), Vec3A::new(x + 0.5, 0.0, 0.0), Vec3A::new(x, 1.0, 0.0)]
        }),
    ];
    for (name, make) in cases {
        for n in [5_000, 10_000, 20_000] {
            let v: Vec<[Vec3A; 3]> = (0..n).map(make).collect();
            let tris: Vec<Triangle> = v.iter().map(|t| Triangle { v0: t[0], v1: t[1], v2: t[2] }).collect();
            let t = Instant::now();
            let _ = obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, obvhs::BvhBuildParams::medium_build(), &mut Duration::default());
            let plain = t.elapsed();
            let t = Instant::now();
            let _ = hemifarm_render::bvh::Bvh::build(&v);
            let ours = t.elapsed();
            eprintln!("{name} n={n}: obvhs build_cwbvh_from_tris {plain:.2?}, Bvh::build {ours:.2?}");
            assert!(ours < FAST, "{name} n={n}: {ours:?}");
        }
    }
}

#[test]
fn a_triangle_whose_area_overflows_is_refused() {
    // Found by fuzzing: finite vertices whose squared cross product overflows f32; the triangle
    // used to load with a NaN normal and area.
    let mut g = room();
    set_cube_mesh(&mut g, &[[0.0, 0.0, 0.0], [3e19, 0.0, 0.0], [0.0, 3e19, 0.0]], &[0, 1, 2]);
    refused("overflowing area", &g, &Limits::default(), &["mesh 8", "too large for single precision"]);
}
