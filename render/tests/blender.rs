//! The shipped Blender example, `tests/scenes/blender/blender_room.glb`, exported by Blender's
//! own glTF exporter (bpy 5.0, `tools/blender/make_blender_room.py`, options as in
//! docs/blender.md): it loads with the lights and triangles the file holds, Blender's watts
//! come back as the radiant intensities docs/blender.md promises, what hemifarm does not
//! support is named in the warnings, and it renders to a finite, positive image.

use hemifarm_render::scene::{Light, MaterialKind};
use hemifarm_render::{FrameOptions, LoadOptions, RenderSettings, Scene, render_frame};
use std::f32::consts::PI;
use std::path::PathBuf;

fn glb() -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/blender/blender_room.glb");
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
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
