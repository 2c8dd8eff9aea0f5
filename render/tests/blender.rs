//! The shipped Blender examples, exported by Blender's own glTF exporter (bpy 5.0, options as
//! in docs/blender.md).
//!
//! `tests/scenes/blender/blender_room.glb` (`tools/blender/make_blender_room.py`): it loads
//! with the lights and triangles the file holds, Blender's watts come back as the radiant
//! intensities docs/blender.md promises, what hemifarm does not support is named in the
//! warnings, and it renders to a finite, positive image.
//!
//! `tests/scenes/blender/blender_textured.glb` (`tools/blender/make_blender_textured.py`):
//! PNG and JPEG base-colour textures, a tangent-space normal map with Blender's TANGENTs, a
//! Shade Smooth torus, an Alpha Clip fence card. It loads with no warning at all, and renders
//! like its Mitsuba reference `tests/ref/blender_textured.exr` (converted by tools/eval with the
//! same texture, UV, normal, normal-map and alpha conventions): the path tracer within 1% of
//! the mean luminance with at most 1.3× Mitsuba's relMSE at 16 spp
//! (`tests/ref/peers/peer_blender_textured_mitsuba.csv`) and the normal-mapped wall within 1.5%
//! (which a flipped green channel is not), the hemicache within 2%.

mod common;
use common::{mitsuba_relmse, reference_film, render, scenes_dir, score};
use hemifarm_render::film::{Film, luminance};
use hemifarm_render::image_metrics::{Metrics, compare};
use hemifarm_render::scene::texture::TextureSet;
use hemifarm_render::scene::{ATTR_NORMAL, ATTR_TANGENT, ATTR_UV0, AlphaMode, Light, MaterialKind};
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::f32::consts::PI;
use std::sync::Arc;

fn read_glb(name: &str) -> Vec<u8> {
    let p = scenes_dir().join("blender").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn glb() -> Vec<u8> {
    read_glb("blender_room.glb")
}

/// The GLB's JSON chunk (header 12 bytes, then chunk length, type, data).
fn glb_json(bytes: &[u8]) -> serde_json::Value {
    assert_eq!(&bytes[..4], b"glTF", "not a GLB");
    let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    assert_eq!(&bytes[16..20], b"JSON");
    serde_json::from_slice(&bytes[20..20 + len]).unwrap()
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-4 * b.abs().max(1.0)
}

#[test]
fn blender_export_loads_with_its_lights_triangles_and_warnings() {
    let bytes = glb();
    let json = glb_json(&bytes);
    assert!(json["asset"]["generator"].as_str().unwrap().starts_with("Khronos glTF Blender I/O"), "{}", json["asset"]);
    let scene = Scene::from_gltf_slice(&bytes, None, &LoadOptions::default()).expect("the Blender export must load");

    // Triangles: what the file's index accessors hold (every node is instanced once). The
    // bevel modifier was applied: a plain cube would give 12 + 12 + 224 + 2 = 250.
    let mut expected = 0;
    for mesh in json["meshes"].as_array().unwrap() {
        for prim in mesh["primitives"].as_array().unwrap() {
            let acc = prim["indices"].as_u64().unwrap() as usize;
            expected += json["accessors"][acc]["count"].as_u64().unwrap() as usize / 3;
        }
    }
    assert_eq!(scene.triangle_count, expected);
    assert!(expected > 250, "the cube's bevel was not applied ({expected} triangles)");

    // Lights: the point and the spot (KHR_lights_punctual, Standard mode), the emissive
    // ceiling panel as an area light; the sun is skipped.
    let mut points = Vec::new();
    let mut spots = Vec::new();
    let mut areas = Vec::new();
    for l in &scene.lights {
        match l {
            Light::Point { intensity, .. } => points.push(*intensity),
            Light::Spot { intensity, cos_outer, .. } => spots.push((*intensity, *cos_outer)),
            Light::Area { radiance, area, .. } => areas.push((*radiance, *area)),
        }
    }
    assert_eq!((points.len(), spots.len(), areas.len()), (1, 1, 1), "lights: {:?}", scene.lights.len());
    // Blender exports W/(4π)·683 cd; hemifarm reads cd/683 W/sr: a 150 W point lamp with colour
    // (1, 0.9, 0.8) is 150/(4π) W/sr per unit colour.
    let p = points[0];
    let i150 = 150.0 / (4.0 * PI);
    assert!(close(p.x, i150) && close(p.y, 0.9 * i150) && close(p.z, 0.8 * i150), "point intensity {p:?}, want {i150} × colour");
    // The spot: Blender gives spots the power of a point lamp regardless of the cone.
    let (s, cos_outer) = spots[0];
    let i300 = 300.0 / (4.0 * PI);
    assert!(close(s.x, i300) && close(s.y, i300) && close(s.z, i300), "spot intensity {s:?}, want {i300}");
    assert!(close(cos_outer, 25f32.to_radians().cos()), "spot half-angle: cos {cos_outer}");
    // The panel: Principled emission colour × strength 8 is its radiance; 1 m².
    let (r, area) = areas[0];
    assert!(close(r.x, 8.0) && close(r.y, 0.95 * 8.0) && close(r.z, 0.85 * 8.0), "panel radiance {r:?}");
    assert!(close(area, 1.0), "panel area {area}");

    // Materials: no mirror (the metal sphere is rough), the walls are 0.8 grey.
    assert!(scene.materials.iter().all(|m| m.kind == MaterialKind::Diffuse));
    let walls = scene.materials.iter().find(|m| m.name == "Walls").unwrap();
    assert!(close(walls.albedo.x, 0.8));

    // What hemifarm does not support is named, and nothing else is warned about.
    let w = scene.warnings.join("\n");
    assert!(w.contains("directional lights are not supported"), "{w}");
    assert!(w.contains("spot falloff"), "{w}");
    assert!(w.contains("BrushedMetal") && w.contains("Lambertian"), "{w}");
    assert_eq!(scene.warnings.len(), 3, "unexpected warnings:\n{w}");

    // The scene's custom properties came through as extras.
    assert_eq!(scene.resolution, Some((160, 120)));
}

#[test]
fn blender_export_renders_to_a_finite_positive_image() {
    let scene = Scene::from_gltf_slice(&glb(), None, &LoadOptions::default()).unwrap();
    let settings = RenderSettings { width: Some(64), height: Some(48), spp: Some(8), max_depth: 8, ..RenderSettings::default() };
    let frame = render_frame(&scene, &settings, &FrameOptions { threads: 2, tile_size: 16, reverse_order: false }, &|_, _| {}).unwrap();
    let film = frame.film;
    let n = 64 * 48;
    let mut lit = 0;
    for i in 0..n {
        let c = film.rgb(i);
        assert!(c.iter().all(|v| v.is_finite() && *v >= 0.0), "pixel {i} = {c:?}");
        if c.iter().any(|v| *v > 0.0) {
            lit += 1;
        }
    }
    let mean = film.mean_radiance();
    assert!(mean.is_finite() && mean > 0.0, "mean radiance {mean}");
    // A closed room lit from inside: every pixel sees a lit surface.
    assert!(lit as f64 > 0.95 * n as f64, "only {lit}/{n} pixels received light");
}

fn textured_scene() -> (serde_json::Value, Scene) {
    let bytes = read_glb("blender_textured.glb");
    let scene = Scene::from_gltf_slice(&bytes, None, &LoadOptions::default()).expect("the Blender export must load");
    (glb_json(&bytes), scene)
}

#[test]
fn blender_textured_export_loads_its_textures_normals_and_mask_without_warnings() {
    let (json, scene) = textured_scene();
    assert!(json["asset"]["generator"].as_str().unwrap().starts_with("Khronos glTF Blender I/O"), "{}", json["asset"]);
    // Nothing is left out: every texture, the normal map, the tangents and the mask are rendered.
    assert!(scene.warnings.is_empty(), "blender_textured.glb must load without warnings:\n{}", scene.warnings.join("\n"));

    // The images Blender wrote (a JPEG among the PNGs) all decoded.
    let mimes: Vec<&str> = json["images"].as_array().unwrap().iter().map(|i| i["mimeType"].as_str().unwrap()).collect();
    assert!(mimes.contains(&"image/jpeg") && mimes.contains(&"image/png"), "{mimes:?}");
    assert_eq!(scene.textures.images.len(), mimes.len());
    assert!(scene.textures.images.iter().all(|i| i.width > 0), "an image did not decode");

    let mat = |name: &str| scene.materials.iter().position(|m| m.name == name).unwrap_or_else(|| panic!("no material {name}"));
    for name in ["CheckerFloor", "PlankWall", "Fence"] {
        assert!(scene.materials[mat(name)].base_color_texture.is_some(), "{name} has no base colour texture");
    }
    let (_, nscale) = scene.materials[mat("Clapboards")].normal_texture.expect("Clapboards has no normal map");
    assert_eq!(nscale, 1.0);
    assert_eq!(scene.materials[mat("Fence")].alpha_mode, AlphaMode::Mask { cutoff: 0.5 });

    // The normal-mapped wall has Blender's TANGENTs (and UVs); the torus is smooth: its vertex
    // normals are not its faces' normals.
    let tris = |m: usize| scene.triangles.iter().filter(move |t| t.material == m as u32);
    let clap = mat("Clapboards");
    assert!(tris(clap).count() > 0 && tris(clap).all(|t| t.attrs & (ATTR_TANGENT | ATTR_UV0) == ATTR_TANGENT | ATTR_UV0));
    let torus = mat("BlueGlaze");
    let bent = tris(torus)
        .filter(|t| {
            assert!(t.attrs & ATTR_NORMAL != 0);
            t.verts.iter().any(|&v| glam::Vec3A::from(scene.vertices[v as usize].normal).dot(t.normal) < 0.99)
        })
        .count();
    assert!(bent * 2 > tris(torus).count(), "the torus is not smooth-shaded ({bent} of {} triangles)", tris(torus).count());

    // Lit by the emissive panel and the 60 W point lamp; the custom property's resolution.
    assert_eq!(scene.lights.len(), 2);
    assert_eq!(scene.resolution, Some((256, 256)));
}

/// Mean luminance of the pixels x in `x0..x1`, y in `y0..y1` of a 256-pixel-wide film.
fn block_luminance(film: &Film, (x0, x1): (usize, usize), (y0, y1): (usize, usize)) -> f64 {
    let mut sum = 0.0;
    for y in y0..y1 {
        for x in x0..x1 {
            sum += luminance(film.rgb(y * 256 + x)) as f64;
        }
    }
    sum / ((x1 - x0) * (y1 - y0)) as f64
}

/// The path tracer at `spp` against the reference: the metrics, and the mean-luminance ratio of
/// the middle of the normal-mapped back wall (x 32..224, y 32..160), whose boards tilt up toward
/// the lights, so a misread normal map shows there.
fn path_against_reference(scene: &Scene, spp: u32) -> (Metrics, f64) {
    let film = render(scene, &RenderSettings { width: Some(256), height: Some(256), spp: Some(spp), ..Default::default() }, 0, 32);
    let reference = reference_film("blender_textured");
    let m = compare(&film, &reference).unwrap();
    assert_eq!(m.nonfinite_pixels, 0);
    let wall = |f: &Film| block_luminance(f, (32, 224), (32, 160));
    (m, wall(&film) / wall(&reference))
}

/// Right, the wall is 0.8% brighter than the reference: bounce directions below the geometric
/// surface are mirrored back above it by hemifarm and lost by Mitsuba's normalmap
/// (docs/REAL_SCENES.md); `blender_textured_flipped_normal_map_is_caught` shows what a wrong
/// green does.
const WALL_TOLERANCE: f64 = 0.015;

#[test]
fn blender_textured_path_matches_mitsuba() {
    let spp = 16;
    let (_, scene) = textured_scene();
    let (m, wall) = path_against_reference(&scene, spp);
    // Mitsuba's row: nice -n 10 python tools/eval/peer_mitsuba.py tests/scenes/blender/blender_textured.glb
    //     --spp 16 --out /tmp/peer --seed 1000 --score > tests/ref/peers/peer_blender_textured_mitsuba.csv
    let peer = mitsuba_relmse("peer_blender_textured_mitsuba.csv", "blender_textured", spp);
    eprintln!(
        "blender_textured path {spp} spp: relMSE {:.5} (Mitsuba {peer:.5}, ratio {:.3}), mean-lum ratio {:.4}, normal-mapped wall {wall:.4}",
        m.relmse,
        m.relmse / peer,
        m.mean_lum_ratio
    );
    assert!((m.mean_lum_ratio - 1.0).abs() < 0.01, "blender_textured: mean-luminance ratio {}", m.mean_lum_ratio);
    assert!(m.relmse <= 1.3 * peer, "blender_textured: relMSE {} > 1.3 × Mitsuba's {peer}", m.relmse);
    assert!((wall - 1.0).abs() < WALL_TOLERANCE, "blender_textured: the normal-mapped wall's mean-luminance ratio {wall}");
}

/// The wall check can fail: the same scene with the normal map's green channel flipped (a
/// DirectX-style map: the boards now tilt down) is caught.
#[test]
fn blender_textured_flipped_normal_map_is_caught() {
    let (_, mut scene) = textured_scene();
    let clap = scene.materials.iter().find(|m| m.name == "Clapboards").unwrap();
    let image = scene.textures.textures[clap.normal_texture.unwrap().0.texture as usize].image as usize;
    let mut images = scene.textures.images.clone();
    let flipped: Vec<u8> = images[image].rgba.chunks(4).flat_map(|p| [p[0], 255 - p[1], p[2], p[3]]).collect();
    images[image].rgba = Arc::from(flipped);
    scene.textures = Arc::new(TextureSet { images, textures: scene.textures.textures.clone() });
    let (m, wall) = path_against_reference(&scene, 16);
    eprintln!("blender_textured with the green flipped: mean-lum ratio {:.4}, normal-mapped wall {wall:.4}", m.mean_lum_ratio);
    assert!((wall - 1.0).abs() > WALL_TOLERANCE, "a flipped normal map passed the wall check ({wall})");
}

#[test]
fn blender_textured_hemicache_is_unbiased() {
    let (_, scene) = textured_scene();
    let m = score(
        &scene,
        "blender_textured",
        &RenderSettings { width: Some(256), height: Some(256), method: Method::Hemicache, ..Default::default() },
    );
    eprintln!("blender_textured hemicache: relMSE {:.5}, mean-lum ratio {:.4}", m.relmse, m.mean_lum_ratio);
    assert!((m.mean_lum_ratio - 1.0).abs() < 0.02, "blender_textured: hemicache mean-luminance ratio {}", m.mean_lum_ratio);
}
