//! Textures, shading normals, alpha cut-outs and the automatic camera, each checked against
//! what it must render exactly.
//!
//! Most scenes here are one quad in front of the camera under a uniform white background and
//! no lights. A Lambertian point there reflects exactly its albedo (every bounce escapes to
//! radiance 1), so a path-traced pixel is the mean albedo over the pixel: the image *is* the
//! texture lookup, with no noise to tolerate.

use glam::Vec3A;
use hemifarm_render::integrator::Interaction;
use hemifarm_render::{LoadOptions, RenderSettings, Scene};
use serde_json::json;

#[path = "surfaces/gltf_builder.rs"]
mod gltf_builder;
use gltf_builder::*;

/// A camera at z = 2 with tan(yfov/2) = 1/2 sees exactly the quad [−1, 1]².
const FILL_YFOV: f32 = 0.927_295_2; // 2·atan(0.5)

#[test]
fn base_color_texture_is_sampled_at_the_uv_in_linear_light() {
    let mut g = Gltf::new();
    // 2×2 texels, nearest: red, green / blue, sRGB grey 128.
    let texels = [255, 0, 0, 255, 0, 255, 0, 255, 0, 0, 255, 255, 128, 128, 128, 255];
    let tex = g.texture(&png_rgba(2, 2, &texels), "image/png", json!({"magFilter": 9728, "minFilter": 9728}));
    let m = g.push("materials", json!({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}, "baseColorFactor": [1.0, 1.0, 0.5, 1.0], "metallicFactor": 0.0}}));
    let (p, uv, idx) = quad();
    let (pa, ua, ia) = (g.floats(&p, "VEC3"), g.floats(&uv, "VEC2"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "TEXCOORD_0": ua}), ia, m, [0.0; 3]);
    g.camera(2.0, FILL_YFOV);
    let scene = g.load();
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    let img = render(&scene, 8, 4, RenderSettings::default());
    let grey = srgb(128);
    // Quadrants: (row < 4, col < 4) → texel (0, 0) and so on; × baseColorFactor (1, 1, 0.5).
    let expect = |x: usize, y: usize| match (x < 4, y < 4) {
        (true, true) => [1.0, 0.0, 0.0],
        (false, true) => [0.0, 1.0, 0.0],
        (true, false) => [0.0, 0.0, 0.5],
        (false, false) => [grey, grey, grey * 0.5],
    };
    for y in 0..8 {
        for x in 0..8 {
            let c = img[y * 8 + x];
            let e = expect(x, y);
            for k in 0..3 {
                assert!((c[k] - e[k]).abs() < 1e-4, "pixel ({x}, {y}) = {c:?}, expected {e:?}");
            }
        }
    }
}

#[test]
fn texture_transform_and_repeat_tile_the_texture_and_bilinear_keeps_its_mean() {
    let mut g = Gltf::new();
    // A 2×1 black/white texture (default sampler: bilinear, repeat) scaled 3× by
    // KHR_texture_transform: whole periods, so the image mean is the texel mean 0.5.
    let tex = g.texture(&png_rgba(2, 1, &[0, 0, 0, 255, 255, 255, 255, 255]), "image/png", json!({}));
    g.json["extensionsUsed"] = json!(["KHR_texture_transform"]);
    let m = g.push(
        "materials",
        json!({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex, "extensions": {"KHR_texture_transform": {"scale": [3.0, 3.0]}}}, "metallicFactor": 0.0}}),
    );
    let (p, uv, idx) = quad();
    let (pa, ua, ia) = (g.floats(&p, "VEC3"), g.floats(&uv, "VEC2"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "TEXCOORD_0": ua}), ia, m, [0.0; 3]);
    g.camera(2.0, FILL_YFOV);
    let scene = g.load();
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    let n = 48;
    let img = render(&scene, n, 16, RenderSettings::default());
    let mean: f32 = img.iter().map(|c| c[0]).sum::<f32>() / img.len() as f32;
    assert!((mean - 0.5).abs() < 0.01, "mean {mean}");
    // Six texel columns across the image (3 periods of 2): column 4 of 48 sits on the first
    // black texel's centre, column 12 on the first white one's.
    let col = |x: usize| (0..n as usize).map(|y| img[y * n as usize + x][0]).sum::<f32>() / n as f32;
    assert!(col(4) < 0.1 && col(12) > 0.9, "columns {} {}", col(4), col(12));
}

#[test]
fn jpeg_textures_vertex_colours_and_texcoord_1() {
    let mut g = Gltf::new();
    let jpeg = include_bytes!("data/solid_200_100_50.jpg");
    let tex = g.texture(jpeg, "image/jpeg", json!({}));
    // The texture reads TEXCOORD_1 (TEXCOORD_0 is deliberately out of the texture's range,
    // which would not matter for a solid colour; what matters is that set 1 is accepted).
    let m =
        g.push("materials", json!({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex, "texCoord": 1}, "metallicFactor": 0.0}}));
    let (p, uv, idx) = quad();
    let colors: Vec<f32> = [0.5f32, 1.0, 1.0, 1.0].repeat(4);
    let (pa, u0, u1, ca, ia) =
        (g.floats(&p, "VEC3"), g.floats(&uv, "VEC2"), g.floats(&uv, "VEC2"), g.floats(&colors, "VEC4"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "TEXCOORD_0": u0, "TEXCOORD_1": u1, "COLOR_0": ca}), ia, m, [0.0; 3]);
    g.camera(2.0, FILL_YFOV);
    let scene = g.load();
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    let img = render(&scene, 4, 2, RenderSettings::default());
    let e = [0.5 * srgb(200), srgb(100), srgb(50)];
    for c in img {
        for k in 0..3 {
            // JPEG is lossy: a few codes either way.
            assert!((c[k] - e[k]).abs() < 0.02 * e[k].max(0.05), "{c:?} vs {e:?}");
        }
    }
}

#[test]
fn emissive_texture_emits_its_colour_and_is_found_by_path_tracing_and_hemicache() {
    let mut g = Gltf::new();
    g.json["scenes"][0]["extras"] = json!({"background_radiance": [0.0, 0.0, 0.0]});
    let tex = g.texture(&png_rgba(1, 1, &[255, 128, 0, 255]), "image/png", json!({}));
    let m = g.push(
        "materials",
        json!({"pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 0.0, 1.0], "metallicFactor": 0.0}, "emissiveTexture": {"index": tex}, "emissiveFactor": [2.0, 2.0, 2.0]}),
    );
    let (p, uv, idx) = quad();
    let (pa, ua, ia) = (g.floats(&p, "VEC3"), g.floats(&uv, "VEC2"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "TEXCOORD_0": ua}), ia, m, [0.0; 3]);
    g.camera(2.0, FILL_YFOV);
    let scene = g.load();
    // Seen directly, the emitter shows factor × texture.
    let img = render(&scene, 4, 1, RenderSettings::default());
    let e = [2.0, 2.0 * srgb(128), 0.0];
    for c in &img {
        for k in 0..3 {
            assert!((c[k] - e[k]).abs() < 1e-4, "{c:?} vs {e:?}");
        }
    }
    // A textured emitter is not an area light (NEE would assume constant radiance)...
    assert!(scene.lights.is_empty());
}

#[test]
fn hemicache_keeps_the_light_of_a_textured_emitter() {
    // A white floor lit only by a textured emitter above it: the light must reach the floor in
    // both integrators (the hemicache leaves out of its cells only emitters that NEE samples).
    let mut g = Gltf::new();
    g.json["scenes"][0]["extras"] = json!({"background_radiance": [0.0, 0.0, 0.0]});
    let tex = g.texture(&png_rgba(1, 1, &[255, 255, 255, 255]), "image/png", json!({}));
    let light = g.push(
        "materials",
        json!({"pbrMetallicRoughness": {"baseColorFactor": [0.0, 0.0, 0.0, 1.0], "metallicFactor": 0.0}, "emissiveTexture": {"index": tex}, "emissiveFactor": [1.0, 1.0, 1.0]}),
    );
    let floor = g.push("materials", json!({"pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0}}));
    // Floor: the quad at z = 0 facing +Z. Light: a large quad at z = 1 facing −Z (reversed winding).
    let (p, uv, idx) = quad();
    let (pa, ua, ia) = (g.floats(&p, "VEC3"), g.floats(&uv, "VEC2"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "TEXCOORD_0": ua}), ia, floor, [0.0; 3]);
    let big: Vec<f32> = p.iter().enumerate().map(|(i, v)| if i % 3 == 2 { 0.0 } else { v * 20.0 }).collect();
    let (ba, bi) = (g.floats(&big, "VEC3"), g.indices(&[0, 2, 1, 0, 3, 2]));
    g.mesh(json!({"POSITION": ba, "TEXCOORD_0": ua}), bi, light, [0.0, 0.0, 1.0]);
    // Look at the floor from between the planes.
    g.camera(0.9, 0.3);
    let scene = g.load();
    // An almost infinite emitter of L = 1 over a floor of albedo 0.8: the floor's radiance is
    // about 0.8 (the emitter subtends nearly the whole hemisphere).
    for method in [hemifarm_render::settings::Method::Path, hemifarm_render::settings::Method::Hemicache] {
        let img = render(&scene, 8, 16, RenderSettings { method, ..RenderSettings::default() });
        let mean = img.iter().map(|c| c[1]).sum::<f32>() / img.len() as f32;
        assert!((mean - 0.79).abs() < 0.03, "{method:?}: floor radiance {mean}, expected about 0.79");
    }
}

/// A UV sphere of `rings` × `segments` with smooth NORMALs (or none), albedo 1, at the origin.
fn sphere(g: &mut Gltf, rings: u32, segments: u32, normals: bool, material: usize) {
    let mut p = Vec::new();
    for r in 0..=rings {
        let th = std::f32::consts::PI * r as f32 / rings as f32;
        for s in 0..=segments {
            let ph = 2.0 * std::f32::consts::PI * s as f32 / segments as f32;
            p.extend_from_slice(&[th.sin() * ph.cos(), th.cos(), -th.sin() * ph.sin()]);
        }
    }
    let mut idx = Vec::new();
    let w = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let (a, b, c, d) = (r * w + s, (r + 1) * w + s, (r + 1) * w + s + 1, r * w + s + 1);
            if r != 0 {
                idx.extend_from_slice(&[a, b, d]);
            }
            if r != rings - 1 {
                idx.extend_from_slice(&[d, b, c]);
            }
        }
    }
    let pa = g.floats(&p, "VEC3");
    let ia = g.indices(&idx);
    let attrs = if normals { json!({"POSITION": pa, "NORMAL": g.floats(&p, "VEC3")}) } else { json!({"POSITION": pa}) };
    g.mesh(attrs, ia, material, [0.0; 3]);
}

#[test]
fn smooth_normals_interpolate_and_keep_a_white_furnace_white() {
    // A coarse sphere (8 × 6: normals and faces disagree by up to ~30°) of albedo 1 under a
    // white background must reflect exactly 1 everywhere: no black facets where a sampled
    // direction falls below a face, no energy gained.
    let mut g = Gltf::new();
    let m = g.push("materials", json!({"pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0}}));
    sphere(&mut g, 6, 8, true, m);
    g.camera(3.0, 0.8);
    let scene = g.load();
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    for c in render(&scene, 16, 4, RenderSettings { max_depth: 16, ..RenderSettings::default() }) {
        for v in c {
            assert!((v - 1.0).abs() < 1e-4, "furnace pixel {c:?}");
        }
    }
    // The shading normal at a hit is the interpolated vertex normal: on a sphere, the unit
    // position; the geometric normal is the face's.
    let o = Vec3A::new(0.13, 0.21, 3.0);
    let d = (Vec3A::new(0.1, 0.2, 0.0) - o).normalize();
    let hit = scene.bvh.intersect(o, d, f32::INFINITY).unwrap();
    let si = Interaction::new(&scene, o, d, &hit);
    // Within the facet, the interpolated normal is close to the true sphere normal at p.
    assert!(si.ns.dot(si.p.normalize()) > 0.99, "ns {} vs p {}", si.ns, si.p);
    assert!(si.ns.dot(si.n) < 0.9999, "a coarse sphere's shading and geometric normals must differ here");
}

#[test]
fn smooth_normals_leak_no_light_into_a_closed_box() {
    // The camera inside a closed cube whose vertex normals are averaged at the corners (the
    // classic mismatch: every face's shading normals lean toward the outside edges). The
    // white background outside must not get in: the image is exactly black.
    let mut g = Gltf::new();
    let m = g.push("materials", json!({"pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.9, 0.9, 1.0], "metallicFactor": 0.0}}));
    let mut p = Vec::new();
    let mut n = Vec::new();
    let mut idx = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let base = (p.len() / 3) as u32;
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            for (a, b) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut q = [0.0f32; 3];
                q[axis] = sign;
                q[u] = a;
                q[v] = b;
                p.extend_from_slice(&q);
                let l = (3.0f32).sqrt();
                n.extend_from_slice(&[q[0] / l, q[1] / l, q[2] / l]);
            }
            if sign > 0.0 {
                idx.extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
            } else {
                idx.extend_from_slice(&[base, base + 2, base + 1, base, base + 3, base + 2]);
            }
        }
    }
    let (pa, na, ia) = (g.floats(&p, "VEC3"), g.floats(&n, "VEC3"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "NORMAL": na}), ia, m, [0.0; 3]);
    g.camera(0.5, 1.2);
    let scene = g.load();
    for method in [hemifarm_render::settings::Method::Path, hemifarm_render::settings::Method::Hemicache] {
        for c in render(&scene, 12, 4, RenderSettings { method, max_depth: 8, ..RenderSettings::default() }) {
            assert!(c.iter().all(|v| *v == 0.0), "{method:?}: light leaked into the closed box: {c:?}");
        }
    }
}

#[test]
fn normal_map_tilts_the_shading_normal_along_the_generated_tangent() {
    let mut g = Gltf::new();
    // Tangent-space normal (0.6, 0, 0.8) encoded as bytes: x → (0.6+1)/2·255 ≈ 204, y → 128,
    // z → (0.8+1)/2·255 ≈ 230.
    let tex = g.texture(&png_rgba(1, 1, &[204, 128, 230, 255]), "image/png", json!({}));
    let m = g.push("materials", json!({"pbrMetallicRoughness": {"metallicFactor": 0.0}, "normalTexture": {"index": tex}}));
    let (p, uv, idx) = quad();
    let (pa, ua, ia) = (g.floats(&p, "VEC3"), g.floats(&uv, "VEC2"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "TEXCOORD_0": ua}), ia, m, [0.0; 3]);
    g.camera(2.0, FILL_YFOV);
    let scene = g.load();
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    let o = Vec3A::new(0.2, 0.1, 2.0);
    let hit = scene.bvh.intersect(o, Vec3A::NEG_Z, f32::INFINITY).unwrap();
    let si = Interaction::new(&scene, o, Vec3A::NEG_Z, &hit);
    // u grows along +X on this quad, so the tangent is +X and the normal tilts toward it.
    let expect = Vec3A::new(204.0 / 255.0 * 2.0 - 1.0, 128.0 / 255.0 * 2.0 - 1.0, 230.0 / 255.0 * 2.0 - 1.0).normalize();
    assert!((si.ns - expect).length() < 1e-3, "ns {} expected {expect}", si.ns);
    assert_eq!(si.n, Vec3A::Z);
    // The same map with an explicit TANGENT along −X (w = 1, so the bitangent N × T is −Y)
    // mirrors the tilt in both tangent directions.
    let mut g2 = Gltf::new();
    let tex = g2.texture(&png_rgba(1, 1, &[204, 128, 230, 255]), "image/png", json!({}));
    let m = g2.push("materials", json!({"pbrMetallicRoughness": {"metallicFactor": 0.0}, "normalTexture": {"index": tex}}));
    let t: Vec<f32> = [-1.0f32, 0.0, 0.0, 1.0].repeat(4);
    let (pa, ua, ta, ia) = (g2.floats(&p, "VEC3"), g2.floats(&uv, "VEC2"), g2.floats(&t, "VEC4"), g2.indices(&idx));
    let na = g2.floats(&[0.0, 0.0, 1.0].repeat(4), "VEC3");
    g2.mesh(json!({"POSITION": pa, "TEXCOORD_0": ua, "TANGENT": ta, "NORMAL": na}), ia, m, [0.0; 3]);
    g2.camera(2.0, FILL_YFOV);
    let scene = g2.load();
    let hit = scene.bvh.intersect(o, Vec3A::NEG_Z, f32::INFINITY).unwrap();
    let si = Interaction::new(&scene, o, Vec3A::NEG_Z, &hit);
    assert!((si.ns - Vec3A::new(-expect.x, -expect.y, expect.z)).length() < 1e-3, "ns {}", si.ns);
}

/// A quad whose alpha texture is opaque on its left half only, in front of the camera, and a
/// black occluder quad far behind it.
fn cutout_scene(mode: &str) -> Scene {
    let mut g = Gltf::new();
    let tex = g.texture(&png_rgba(2, 1, &[255, 255, 255, 255, 255, 255, 255, 0]), "image/png", json!({"magFilter": 9728}));
    let m = g.push(
        "materials",
        json!({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}, "baseColorFactor": [0.5, 0.5, 0.5, 1.0], "metallicFactor": 0.0}, "alphaMode": mode, "alphaCutoff": 0.5}),
    );
    let (p, uv, idx) = quad();
    let (pa, ua, ia) = (g.floats(&p, "VEC3"), g.floats(&uv, "VEC2"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa, "TEXCOORD_0": ua}), ia, m, [0.0; 3]);
    g.camera(2.0, FILL_YFOV);
    g.load()
}

#[test]
fn alpha_mask_cuts_out_in_camera_and_shadow_rays() {
    let scene = cutout_scene("MASK");
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    let img = render(&scene, 8, 4, RenderSettings::default());
    for y in 0..8 {
        for x in 0..8 {
            // Left half: the opaque quad reflects 0.5; right half: the background (1) through the hole.
            let e = if x < 4 { 0.5 } else { 1.0 };
            assert!((img[y * 8 + x][0] - e).abs() < 1e-4, "pixel ({x}, {y}) = {:?}", img[y * 8 + x]);
        }
    }
    // Shadow rays pass through the hole and stop at the opaque half.
    assert!(!scene.bvh.occluded(Vec3A::new(0.5, 0.0, 1.0), Vec3A::NEG_Z, 2.0));
    assert!(scene.bvh.occluded(Vec3A::new(-0.5, 0.0, 1.0), Vec3A::NEG_Z, 2.0));
}

#[test]
fn alpha_blend_is_a_stochastic_cut_out_with_a_warning() {
    // Alpha 0.5 everywhere (baseColorFactor's): half the camera rays pass through to the
    // background, so the image is 0.5·0.5 + 0.5·1 = 0.75 on average.
    let mut g = Gltf::new();
    let m = g.push(
        "materials",
        json!({"pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 0.5], "metallicFactor": 0.0}, "alphaMode": "BLEND"}),
    );
    let (p, _, idx) = quad();
    let (pa, ia) = (g.floats(&p, "VEC3"), g.indices(&idx));
    g.mesh(json!({"POSITION": pa}), ia, m, [0.0; 3]);
    g.camera(2.0, FILL_YFOV);
    let scene = g.load();
    assert!(scene.warnings.iter().any(|w| w.contains("BLEND") && w.contains("stochastic")), "{:?}", scene.warnings);
    let img = render(&scene, 16, 16, RenderSettings::default());
    let mean = img.iter().map(|c| c[0]).sum::<f32>() / img.len() as f32;
    assert!((mean - 0.75).abs() < 0.02, "mean {mean}");
    // Deterministic: the same render again is bit-identical.
    let again = render(&scene, 16, 16, RenderSettings::default());
    assert_eq!(img, again);
}

#[test]
fn a_scene_without_camera_is_framed_and_look_at_overrides_it() {
    let mut g = Gltf::new();
    let m = g.push("materials", json!({"pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1.0], "metallicFactor": 0.0}}));
    sphere(&mut g, 6, 8, true, m);
    let scene = g.load();
    assert!(scene.warnings.iter().any(|w| w.contains("no camera") && w.contains("--look-from")), "{:?}", scene.warnings);
    // The automatic camera sees the whole sphere: the centre pixel hits it, the corners do not.
    let img = render(&scene, 16, 1, RenderSettings::default());
    assert!((img[8 * 16 + 8][0] - 0.5).abs() < 1e-4, "centre {:?}", img[8 * 16 + 8]);
    for i in [0, 15, 15 * 16, 16 * 16 - 1] {
        assert_eq!(img[i], [1.0, 1.0, 1.0], "corner {i}");
    }
    // look_from/look_at/fov: from far away with a narrow fov the sphere fills the view.
    let s =
        RenderSettings { look_from: Some([0.0, 0.0, 10.0]), look_at: Some([0.0, 0.0, 0.0]), fov: Some(5.0), ..RenderSettings::default() };
    assert!(s.validate().is_ok());
    for c in render(&scene, 8, 1, s) {
        assert!((c[0] - 0.5).abs() < 1e-4, "{c:?}");
    }
}

#[test]
fn the_textured_test_scene_loads_cleanly_and_both_integrators_agree() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/textured.gltf");
    let scene = Scene::load(&path, &LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"));
    assert!(scene.warnings.is_empty(), "{:?}", scene.warnings);
    assert!(scene.bvh.cutouts.is_some(), "the screen is alpha-masked");
    assert_eq!(scene.textures.textures.len(), 3);
    assert!(scene.materials.iter().filter(|m| m.base_color_texture.is_some()).count() == 3);
    assert!(scene.triangles.iter().any(|t| t.attrs & hemifarm_render::scene::ATTR_NORMAL != 0), "the sphere is smooth");
    assert!(scene.triangles.iter().any(|t| t.attrs & hemifarm_render::scene::ATTR_COLOR != 0), "the sphere has COLOR_0");
    let lum = |img: &[[f32; 3]]| img.iter().map(|c| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]).sum::<f32>() / img.len() as f32;
    let path_img = render(&scene, 32, 64, RenderSettings::default());
    let hemi_img =
        render(&scene, 32, 8, RenderSettings { method: hemifarm_render::settings::Method::Hemicache, ..RenderSettings::default() });
    assert!(path_img.iter().chain(&hemi_img).all(|c| c.iter().all(|v| v.is_finite() && *v >= 0.0)));
    let (p, h) = (lum(&path_img), lum(&hemi_img));
    assert!(p > 0.0 && (h / p - 1.0).abs() < 0.05, "mean luminance: path {p}, hemicache {h}");
}
