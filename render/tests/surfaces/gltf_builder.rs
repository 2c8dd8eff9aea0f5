//! The scenes `surfaces.rs` renders, built in code: a glTF with one binary buffer, quads,
//! PNG textures and the render call every check uses.

use base64::Engine;
use hemifarm_render::{FrameOptions, LoadOptions, RenderSettings, Scene, render_frame};
use serde_json::{Value, json};

/// A glTF under construction: JSON plus one binary buffer (embedded as a data URI at the end).
pub(crate) struct Gltf {
    pub(crate) json: Value,
    pub(crate) bin: Vec<u8>,
}

impl Gltf {
    pub(crate) fn new() -> Gltf {
        Gltf {
            json: json!({
                "asset": {"version": "2.0"},
                "scene": 0,
                "scenes": [{"nodes": [], "extras": {"background_radiance": [1.0, 1.0, 1.0]}}],
                "nodes": [], "meshes": [], "materials": [], "accessors": [], "bufferViews": [],
                "textures": [], "images": [], "samplers": []
            }),
            bin: Vec::new(),
        }
    }

    pub(crate) fn push(&mut self, key: &str, v: Value) -> usize {
        let a = self.json[key].as_array_mut().unwrap();
        a.push(v);
        a.len() - 1
    }

    pub(crate) fn view(&mut self, bytes: &[u8]) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let off = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.push("bufferViews", json!({"buffer": 0, "byteOffset": off, "byteLength": bytes.len()}))
    }

    pub(crate) fn floats(&mut self, data: &[f32], ty: &str) -> usize {
        let n = match ty {
            "VEC2" => 2,
            "VEC3" => 3,
            "VEC4" => 4,
            _ => 1,
        };
        let bytes: Vec<u8> = data.iter().flat_map(|f| f.to_le_bytes()).collect();
        let view = self.view(&bytes);
        let mut acc = json!({"bufferView": view, "componentType": 5126, "count": data.len() / n, "type": ty});
        if ty == "VEC3" {
            let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            for v in data.chunks(3) {
                for k in 0..3 {
                    lo[k] = lo[k].min(v[k]);
                    hi[k] = hi[k].max(v[k]);
                }
            }
            acc["min"] = json!(lo);
            acc["max"] = json!(hi);
        }
        self.push("accessors", acc)
    }

    pub(crate) fn indices(&mut self, idx: &[u32]) -> usize {
        let bytes: Vec<u8> = idx.iter().flat_map(|i| i.to_le_bytes()).collect();
        let view = self.view(&bytes);
        self.push("accessors", json!({"bufferView": view, "componentType": 5125, "count": idx.len(), "type": "SCALAR"}))
    }

    /// An image from a buffer view and a texture using it with `sampler` (JSON).
    pub(crate) fn texture(&mut self, encoded: &[u8], mime: &str, sampler: Value) -> usize {
        let view = self.view(encoded);
        let image = self.push("images", json!({"bufferView": view, "mimeType": mime}));
        let s = self.push("samplers", sampler);
        self.push("textures", json!({"source": image, "sampler": s}))
    }

    /// A mesh node with one primitive of `attributes` (name → accessor) and `material`.
    pub(crate) fn mesh(&mut self, attributes: Value, indices: usize, material: usize, translation: [f32; 3]) {
        let mesh = self.push("meshes", json!({"primitives": [{"attributes": attributes, "indices": indices, "material": material}]}));
        let node = self.push("nodes", json!({"mesh": mesh, "translation": translation}));
        self.json["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(node));
    }

    /// A camera at `z` on the axis looking down −Z with vertical fov `yfov`.
    pub(crate) fn camera(&mut self, z: f32, yfov: f32) {
        self.json["cameras"] = json!([{"type": "perspective", "perspective": {"yfov": yfov, "znear": 0.01, "aspectRatio": 1.0}}]);
        let node = self.push("nodes", json!({"camera": 0, "translation": [0.0, 0.0, z]}));
        self.json["scenes"][0]["nodes"].as_array_mut().unwrap().push(json!(node));
    }

    pub(crate) fn bytes(&self) -> Vec<u8> {
        let mut j = self.json.clone();
        let uri = format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&self.bin));
        j["buffers"] = json!([{"byteLength": self.bin.len(), "uri": uri}]);
        for k in ["textures", "images", "samplers", "materials"] {
            if j[k].as_array().is_some_and(|a| a.is_empty()) {
                j.as_object_mut().unwrap().remove(k);
            }
        }
        serde_json::to_vec(&j).unwrap()
    }

    pub(crate) fn load(&self) -> Scene {
        Scene::from_gltf_slice(&self.bytes(), None, &LoadOptions::default()).unwrap_or_else(|e| panic!("{e}"))
    }
}

/// The quad [−1, 1]² at z = 0 facing +Z, UV (0, 0) at its top-left corner: positions, UVs,
/// indices (counter-clockwise seen from +Z).
pub(crate) fn quad() -> (Vec<f32>, Vec<f32>, Vec<u32>) {
    let p = vec![-1.0, -1.0, 0.0, 1.0, -1.0, 0.0, 1.0, 1.0, 0.0, -1.0, 1.0, 0.0];
    let uv = vec![0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
    (p, uv, vec![0, 1, 2, 0, 2, 3])
}

pub(crate) fn png_rgba(w: u32, h: u32, rgba: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(png::ColorType::Rgba);
        e.set_depth(png::BitDepth::Eight);
        let mut wr = e.write_header().unwrap();
        wr.write_image_data(rgba).unwrap();
    }
    out
}

/// Path-traced image, `size`² pixels, as linear RGB rows.
pub(crate) fn render(scene: &Scene, size: u32, spp: u32, settings: RenderSettings) -> Vec<[f32; 3]> {
    let s = RenderSettings { width: Some(size), height: Some(size), spp: Some(spp), ..settings };
    let frame = render_frame(scene, &s, &FrameOptions { threads: 2, tile_size: 16, reverse_order: false }, &|_, _| {}).unwrap();
    (0..(size * size) as usize).map(|i| frame.film.rgb(i)).collect()
}

pub(crate) fn srgb(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}
