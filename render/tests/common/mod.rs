//! Helpers shared by the renderer's integration tests.
#![allow(dead_code)]

use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{Metrics, compare};
use hemifarm_render::passes::{PassAccumulator, plan_pass_tiles};
use hemifarm_render::tile::channel_names;
use hemifarm_render::{
    Frame, FrameOptions, FrameTime, LoadOptions, Rect, RenderSettings, Scene, render_frame, render_pass, render_tile_pass,
};
use std::path::PathBuf;

pub fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes")
}

pub fn ref_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/ref")
}

pub fn load(name: &str) -> Scene {
    Scene::load(&scenes_dir().join(format!("{name}.gltf")), &LoadOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Frame `f` of scene file `name` (with its extension), loaded.
pub fn frame(name: &str, f: u32) -> Scene {
    Scene::load_frame(&scenes_dir().join(name), &LoadOptions::default(), FrameTime::frame(f))
        .unwrap_or_else(|e| panic!("{name} frame {f}: {e}"))
}

/// Scene file `name`'s glTF JSON, to edit before loading it with [`load_at`].
pub fn gltf(name: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(scenes_dir().join(name)).unwrap()).unwrap()
}

/// The glTF `bytes` loaded at frame time `at`, or the loader's error as text.
pub fn load_at(bytes: &[u8], at: FrameTime) -> Result<Scene, String> {
    Scene::from_gltf_slice_frame(bytes, None, &LoadOptions::default(), at).map_err(|e| e.to_string())
}

pub fn render(scene: &Scene, settings: &RenderSettings, threads: usize, tile: u32) -> Film {
    render_frame(scene, settings, &FrameOptions { threads, tile_size: tile, reverse_order: false }, &|_, _| {}).unwrap().film
}

/// The Mitsuba reference `tests/ref/{name}.exr`.
pub fn reference_film(name: &str) -> Film {
    Film::read_exr(&ref_dir().join(format!("{name}.exr"))).unwrap_or_else(|e| panic!("{name}.exr: {e}"))
}

/// `scene` rendered with `settings` (all cores, 32-pixel tiles) against the Mitsuba reference
/// `tests/ref/{reference}.exr`; no pixel may be non-finite.
pub fn score(scene: &Scene, reference: &str, settings: &RenderSettings) -> Metrics {
    let film = render(scene, settings, 0, 32);
    let m = compare(&film, &reference_film(reference)).unwrap();
    assert_eq!(m.nonfinite_pixels, 0, "{reference}: non-finite pixels");
    m
}

pub fn expected_mean(name: &str) -> f64 {
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(scenes_dir().join(format!("{name}.gltf"))).unwrap()).unwrap();
    j["scenes"][0]["extras"]["expected_mean_radiance"].as_f64().unwrap()
}

/// Mitsuba's relMSE on `scene` at `spp` from a shipped peer curve (`tests/ref/peers/FILE`).
pub fn mitsuba_relmse(file: &str, scene: &str, spp: u32) -> f64 {
    let csv = std::fs::read_to_string(ref_dir().join("peers").join(file)).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        if f[col("scene")] == scene && f[col("spp")] == spp.to_string() {
            return f[col("relmse")].parse().unwrap();
        }
    }
    panic!("no Mitsuba row for {scene} at {spp} spp")
}

/// Appends `parts` to the glTF JSON `g` as one embedded (base64) buffer, each part's bytes in a
/// buffer view of its own with its accessor (`parts[i].1`, given all but `bufferView`); returns
/// the index of the first accessor added.
pub fn embed_accessors(g: &mut serde_json::Value, parts: Vec<(Vec<u8>, serde_json::Value)>) -> usize {
    use base64::Engine;
    let bytes: Vec<u8> = parts.iter().flat_map(|(b, _)| b.iter().copied()).collect();
    let buffer = g["buffers"].as_array().unwrap().len();
    g["buffers"].as_array_mut().unwrap().push(serde_json::json!({
        "byteLength": bytes.len(),
        "uri": format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bytes)),
    }));
    let first = g["accessors"].as_array().unwrap().len();
    let mut offset = 0;
    for (data, mut accessor) in parts {
        let view = g["bufferViews"].as_array().unwrap().len();
        g["bufferViews"]
            .as_array_mut()
            .unwrap()
            .push(serde_json::json!({"buffer": buffer, "byteOffset": offset, "byteLength": data.len()}));
        accessor["bufferView"] = serde_json::json!(view);
        g["accessors"].as_array_mut().unwrap().push(accessor);
        offset += data.len();
    }
    first
}

/// Mean luminance of R, G, B (Rec. 709 weights, as `compare`'s luminance ratio).
pub fn mean_lum(f: &Film) -> f64 {
    let (r, g, b) = (f.channel("R").unwrap(), f.channel("G").unwrap(), f.channel("B").unwrap());
    let sum: f64 = (0..r.len()).map(|i| 0.2126 * r[i] as f64 + 0.7152 * g[i] as f64 + 0.0722 * b[i] as f64).sum();
    sum / r.len() as f64
}

/// `passes` passes of `s` on scene `name`: the mean luminance of their mean, its standard
/// error from the passes' scatter, and the passes accumulated.
pub fn pass_means(name: &str, s: &RenderSettings, passes: u32) -> (f64, f64, PassAccumulator) {
    let scene = load(name);
    let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
    let s = RenderSettings { passes: Some(passes), ..s.clone() };
    let (w, h) = (s.width.unwrap(), s.height.unwrap());
    let mut acc = PassAccumulator::new(Rect { x: 0, y: 0, w, h }, &channel_names(s.method));
    let lums: Vec<f64> = (0..passes)
        .map(|p| {
            let f = render_pass(&scene, &s, &opts, p, &|_, _| {}).unwrap().film;
            acc.add(&f);
            mean_lum(&f)
        })
        .collect();
    let n = lums.len() as f64;
    let mean = lums.iter().sum::<f64>() / n;
    let sd = (lums.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (mean, sd / n.sqrt(), acc)
}

/// Three passes of `s` (48×40) in 16-pixel tiles, rendered with one thread and with two in
/// reverse tile order (asserted the same film), and tile by tile on each pass's own grid as
/// the farm's waves render them: the frame and that accumulator, asserted to hold its film.
pub fn three_passes_stitched(scene: &Scene, s: &RenderSettings) -> (Frame, PassAccumulator) {
    let three = RenderSettings { passes: Some(3), ..s.clone() };
    let opts = |threads| FrameOptions { threads, tile_size: 16, reverse_order: threads == 2 };
    let a = render_frame(scene, &three, &opts(1), &|_, _| {}).unwrap();
    let b = render_frame(scene, &three, &opts(2), &|_, _| {}).unwrap();
    assert_eq!(a.film, b.film, "passes must not depend on threads or tile order");
    let mut acc = PassAccumulator::new(Rect { x: 0, y: 0, w: 48, h: 40 }, &channel_names(s.method));
    for pass in 0..3 {
        for r in plan_pass_tiles(48, 40, 16, pass) {
            acc.add(&render_tile_pass(scene, s, r, pass).film);
        }
    }
    assert_eq!(a.film, acc.film());
    (a, acc)
}
