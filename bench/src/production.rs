//! Production-sized scenes (issue 12): generated textured meshes of 1M and 5M triangles
//! (`--quick`: one small one) written as `.glb` in a temporary folder, then loaded, rendered
//! and traced the way a worker does it.
//!
//! Per size it measures: load + BVH seconds (`Scene::load`: read, parse, decode the texture,
//! build the BVH) and the BVH build alone on the same triangles; resident memory before and
//! after loading (Linux `/proc/self/status` VmRSS; the peak VmHWM is reset first through
//! `/proc/self/clear_refs`, so it is this scene's peak) and from it bytes per triangle (the
//! RSS growth minus the decoded texels) and bytes per texel (the decoded images' bytes over
//! their texels); the peak RSS through loading and rendering a small frame; and the
//! traversal's rays per second against bare obvhs on the scene's own tree and rays (the
//! [`crate::traversal`] harness). Goals: peak < 8 GiB, load + BVH < 10 s, traversal ≤ 1.3×.

use crate::plan::Plan;
use crate::procfs::{self, Who};
use crate::traversal::{TraversalRow, make_rays, measure};
use anyhow::{Context, Result};
use glam::Vec3A;
use hemifarm_render::bvh::{BuildProfile, Bvh};
use hemifarm_render::settings::RenderSettings;
use hemifarm_render::{LoadOptions, Rect, Scene, render_tile};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct ProductionRow {
    pub triangles: usize,
    pub texels: u64,
    pub file_bytes: u64,
    pub load_seconds: f64,
    pub bvh_seconds: f64,
    /// The steps of that build.
    pub bvh_profile: BuildProfile,
    pub rss_before: u64,
    pub rss_after: u64,
    pub peak_rss: u64,
    pub bytes_per_triangle: f64,
    pub bytes_per_texel: f64,
    pub render_seconds: f64,
    pub traversal: Vec<TraversalRow>,
}

/// (VmRSS, VmHWM) in bytes; zeros where `/proc` is not there.
fn rss() -> (u64, u64) {
    let (rss, hwm) = procfs::memory(Who::Me);
    (rss.unwrap_or(0), hwm.unwrap_or(0))
}

/// A displaced sphere of about `triangles` triangles (an indexed grid with normals and UVs,
/// as an exporter writes it) with a `tex`×`tex` base-colour texture, a camera and a constant
/// background as the light; written as a `.glb`.
pub fn write_mesh_glb(path: &Path, triangles: usize, tex: u32) -> Result<u64> {
    let (doc, bin) = mesh_gltf(triangles, tex)?;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?);
    let total = write_glb(&mut f, &doc, &bin)?;
    f.flush()?;
    Ok(total)
}

/// [`write_mesh_glb`]'s sphere (a 64×64 texture) moving over 2 s at 24 fps (frames 0–48):
/// LINEAR translation keys at 0, 1 and 2 s on its node, so every frame poses all its triangles
/// anew and builds a new BVH, as a moving mesh in an exported animation does. As `.glb` bytes.
pub fn moving_mesh_glb(triangles: usize) -> Result<Vec<u8>> {
    let (mut doc, mut bin) = mesh_gltf(triangles, 64)?;
    let times = [0.0f32, 1.0, 2.0];
    let moves = [[-0.3f32, 0.0, 0.0], [0.3, 0.15, -0.2], [0.0, -0.1, 0.3]];
    let mut view = |bytes: Vec<u8>| {
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        let views = doc["bufferViews"].as_array_mut().expect("the mesh has buffer views");
        views.push(serde_json::json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()}));
        bin.extend_from_slice(&bytes);
        views.len() - 1
    };
    let t = view(times.iter().flat_map(|x| x.to_le_bytes()).collect());
    let v = view(moves.iter().flatten().flat_map(|x| x.to_le_bytes()).collect());
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let accessors = doc["accessors"].as_array_mut().expect("the mesh has accessors");
    accessors.push(serde_json::json!({"bufferView": t, "componentType": 5126, "count": 3, "type": "SCALAR", "min": [0.0], "max": [2.0]}));
    accessors.push(serde_json::json!({"bufferView": v, "componentType": 5126, "count": 3, "type": "VEC3"}));
    let (ta, va) = (accessors.len() - 2, accessors.len() - 1);
    doc["animations"] = serde_json::json!([{
        "name": "move",
        "samplers": [{"input": ta, "output": va, "interpolation": "LINEAR"}],
        "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
    }]);
    doc["scenes"][0]["extras"]["fps"] = serde_json::json!(24);
    doc["buffers"][0]["byteLength"] = serde_json::json!(bin.len());
    doc["asset"]["generator"] = serde_json::json!("hemifarm bench (moving mesh)");
    let mut out = Vec::new();
    write_glb(&mut out, &doc, &bin)?;
    Ok(out)
}

/// The sphere's glTF document and its binary chunk (see [`write_mesh_glb`]).
fn mesh_gltf(triangles: usize, tex: u32) -> Result<(serde_json::Value, Vec<u8>)> {
    let nphi = ((triangles as f64).sqrt().ceil() as u32).max(4);
    let nth = (nphi / 2).max(2);
    let (cols, rows) = (nphi + 1, nth + 1);
    let mut pos: Vec<f32> = Vec::with_capacity((cols * rows * 3) as usize);
    let mut nrm: Vec<f32> = Vec::with_capacity((cols * rows * 3) as usize);
    let mut uv: Vec<f32> = Vec::with_capacity((cols * rows * 2) as usize);
    for j in 0..rows {
        for i in 0..cols {
            let (u, v) = (i as f32 / nphi as f32, j as f32 / nth as f32);
            let (phi, th) = (u * std::f32::consts::TAU, v * std::f32::consts::PI);
            let r = 1.0 + 0.05 * (9.0 * phi).sin() * (7.0 * th).sin() + 0.02 * (31.0 * phi + 1.0).sin() * (29.0 * th).cos();
            let d = Vec3A::new(th.sin() * phi.cos(), th.cos(), th.sin() * phi.sin());
            pos.extend_from_slice(&(d * r).to_array());
            nrm.extend_from_slice(&d.to_array());
            uv.extend_from_slice(&[u * 8.0, v * 4.0]);
        }
    }
    let mut idx: Vec<u32> = Vec::with_capacity((nphi * nth * 6) as usize);
    for j in 0..nth {
        for i in 0..nphi {
            let (a, b, c, d) = (j * cols + i, j * cols + i + 1, (j + 1) * cols + i + 1, (j + 1) * cols + i);
            // Counter-clockwise seen from outside; degenerate pole triangles are kept (exporters
            // write them too).
            idx.extend_from_slice(&[a, c, b, a, d, c]);
        }
    }
    let png = checker_png(tex)?;
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut push = |bytes: &[u8], bin: &mut Vec<u8>| {
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        views.push(serde_json::json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len()}));
        bin.extend_from_slice(bytes);
    };
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    push(&f32s(&pos), &mut bin);
    push(&f32s(&nrm), &mut bin);
    push(&f32s(&uv), &mut bin);
    push(&idx.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>(), &mut bin);
    push(&png, &mut bin);
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let nverts = (cols * rows) as usize;
    let doc = serde_json::json!({
        "asset": {"version": "2.0", "generator": "hemifarm bench (production)"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1], "extras": {"background_radiance": [1.0, 1.0, 1.0]}}],
        "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0.0, 0.3, 2.6]}],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.9, "znear": 0.01, "aspectRatio": 1.0}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2}, "indices": 3, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "textures": [{"source": 0, "sampler": 0}],
        "samplers": [{"wrapS": 10497, "wrapT": 10497}],
        "images": [{"bufferView": 4, "mimeType": "image/png"}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": nverts, "type": "VEC3",
             "min": [-1.1, -1.1, -1.1], "max": [1.1, 1.1, 1.1]},
            {"bufferView": 1, "componentType": 5126, "count": nverts, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": nverts, "type": "VEC2"},
            {"bufferView": 3, "componentType": 5125, "count": idx.len(), "type": "SCALAR"},
        ],
        "bufferViews": views,
        "buffers": [{"byteLength": bin.len()}],
    });
    Ok((doc, bin))
}

/// `doc` and `bin` as a `.glb` (header, JSON chunk, BIN chunk) into `f`; the bytes written.
fn write_glb(f: &mut impl Write, doc: &serde_json::Value, bin: &[u8]) -> Result<u64> {
    let mut json = serde_json::to_vec(doc)?;
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    f.write_all(b"glTF")?;
    f.write_all(&2u32.to_le_bytes())?;
    f.write_all(&(total as u32).to_le_bytes())?;
    f.write_all(&(json.len() as u32).to_le_bytes())?;
    f.write_all(b"JSON")?;
    f.write_all(&json)?;
    f.write_all(&(bin.len() as u32).to_le_bytes())?;
    f.write_all(b"BIN\0")?;
    f.write_all(bin)?;
    Ok(total as u64)
}

/// A `size`×`size` RGB checker with a gradient, as PNG.
fn checker_png(size: u32) -> Result<Vec<u8>> {
    let mut rgb = Vec::with_capacity((size * size * 3) as usize);
    for y in 0..size {
        for x in 0..size {
            let c = if ((x / 32) + (y / 32)) % 2 == 0 { 200u8 } else { 60 };
            rgb.extend_from_slice(&[c, (x * 255 / size.max(1)) as u8, (y * 255 / size.max(1)) as u8]);
        }
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, size, size);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(&rgb)?;
    Ok(out)
}

fn measure_one(dir: &Path, triangles: usize, tex: u32, traversal_size: u32, repeats: usize) -> Result<ProductionRow> {
    let path = dir.join(format!("mesh_{triangles}.glb"));
    let file_bytes = write_mesh_glb(&path, triangles, tex)?;
    procfs::reset_peak();
    let (rss_before, _) = rss();
    let t = Instant::now();
    let opts = LoadOptions { max_triangles: usize::MAX, ..Default::default() };
    let scene = Scene::load(&path, &opts).with_context(|| format!("{}", path.display()))?;
    let load_seconds = t.elapsed().as_secs_f64();
    let (rss_after, _) = rss();
    let texels: u64 = scene.textures.images.iter().map(|i| i.width as u64 * i.height as u64).sum();
    let tex_bytes = scene.textures.texel_bytes() as u64;
    let n = scene.triangles.len();
    // The BVH build alone, on the same triangles (the share of load + BVH that is the tree).
    let verts: Vec<[Vec3A; 3]> = (0..n as u32).map(|p| scene.bvh.vertices(p)).collect();
    let t = Instant::now();
    let (bvh, _, bvh_profile) = Bvh::build_profiled(&verts);
    let bvh_seconds = t.elapsed().as_secs_f64();
    drop(bvh);
    drop(verts);
    let settings = RenderSettings { width: Some(64), height: Some(64), spp: Some(1), ..Default::default() };
    let t = Instant::now();
    let out = render_tile(&scene, &settings, Rect { x: 0, y: 0, w: 64, h: 64 });
    let render_seconds = t.elapsed().as_secs_f64();
    anyhow::ensure!(out.film.mean_radiance() > 0.0, "the {n}-triangle scene rendered black");
    let (_, peak_rss) = rss();
    let rays = make_rays(&scene.bvh, &scene.camera, traversal_size);
    let traversal = measure(&format!("production_{n}"), &scene.bvh, &rays, repeats);
    let _ = std::fs::remove_file(&path);
    Ok(ProductionRow {
        triangles: n,
        texels,
        file_bytes,
        load_seconds,
        bvh_seconds,
        bvh_profile,
        rss_before,
        rss_after,
        peak_rss,
        bytes_per_triangle: (rss_after.saturating_sub(rss_before).saturating_sub(tex_bytes)) as f64 / n as f64,
        bytes_per_texel: tex_bytes as f64 / texels.max(1) as f64,
        render_seconds,
        traversal,
    })
}

/// The sizes measured: 1M and 5M triangles with a 4096² texture; `--quick`: 20k with 256².
pub fn run(plan: &Plan) -> Result<Vec<ProductionRow>> {
    let dir = tempfile::Builder::new().prefix("hemifarm-bench-production-").tempdir()?;
    let (sizes, tex, repeats): (&[usize], u32, usize) = if plan.quick { (&[20_000], 256, 1) } else { (&[1_000_000, 5_000_000], 4096, 3) };
    sizes.iter().map(|&n| measure_one(dir.path(), n, tex, plan.traversal_size, repeats)).collect()
}

pub fn write_csv(path: &Path, rows: &[ProductionRow]) -> Result<()> {
    let mut f = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    writeln!(
        f,
        "triangles,texels,file_bytes,load_seconds,bvh_seconds,rss_before,rss_after,peak_rss,bytes_per_triangle,bytes_per_texel,render_seconds,closest_overhead,occluded_overhead,closest_mrays_renderer,closest_mrays_bare,bvh_boxes_seconds,bvh_tie_check_seconds,bvh_partition_seconds,bvh_chunks_seconds,bvh_ploc_thread_seconds,bvh_reinsertion_thread_seconds,bvh_cwbvh_thread_seconds,bvh_reorder_seconds,bvh_chunk_count,bvh_jittered"
    )?;
    for r in rows {
        let get = |q: &str, imp: &str| r.traversal.iter().find(|t| t.query == q && t.implementation == imp);
        let over = |q: &str| get(q, "renderer").map_or(f64::NAN, |t| t.overhead);
        let mrays = |imp: &str| get("closest", imp).map_or(f64::NAN, |t| t.rays_per_second / 1e6);
        let p = &r.bvh_profile;
        writeln!(
            f,
            "{},{},{},{:.3},{:.3},{},{},{},{:.1},{:.2},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{}",
            r.triangles,
            r.texels,
            r.file_bytes,
            r.load_seconds,
            r.bvh_seconds,
            r.rss_before,
            r.rss_after,
            r.peak_rss,
            r.bytes_per_triangle,
            r.bytes_per_texel,
            r.render_seconds,
            over("closest"),
            over("occluded"),
            mrays("renderer"),
            mrays("bare-obvhs"),
            p.boxes.as_secs_f64(),
            p.tie_check.as_secs_f64(),
            p.partition.as_secs_f64(),
            p.chunks.as_secs_f64(),
            p.ploc.as_secs_f64(),
            p.reinsertion.as_secs_f64(),
            p.cwbvh.as_secs_f64(),
            p.reorder.as_secs_f64(),
            p.chunk_count,
            u8::from(p.jittered),
        )?;
    }
    Ok(())
}

/// The "Production-sized scenes" section of the report, from the rows.
pub fn markdown(rows: &[ProductionRow], command: &str) -> String {
    let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
    let mut s = String::from("## Production-sized scenes (issue 12)\n\n");
    s += &format!(
        "Generated textured meshes (a displaced sphere as an indexed grid with normals and UVs, one base-colour PNG), written as `.glb` and loaded as a worker loads them. From `{command}` (`production.csv`).\n\n"
    );
    s += "| triangles | texels | file MiB | load + BVH s | BVH alone s | peak RSS GiB | B/triangle | B/texel | closest: ours / bare obvhs Mrays/s | overhead closest | overhead occluded |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
    for r in rows {
        let get = |q: &str, imp: &str| r.traversal.iter().find(|t| t.query == q && t.implementation == imp);
        let over = |q: &str| get(q, "renderer").map_or(f64::NAN, |t| t.overhead);
        let mr = |imp: &str| get("closest", imp).map_or(f64::NAN, |t| t.rays_per_second / 1e6);
        s += &format!(
            "| {} | {} | {:.1} | {:.2} | {:.2} | {:.2} | {:.0} | {:.1} | {:.2} / {:.2} | {:.2}× | {:.2}× |\n",
            r.triangles,
            r.texels,
            r.file_bytes as f64 / (1u64 << 20) as f64,
            r.load_seconds,
            r.bvh_seconds,
            gib(r.peak_rss),
            r.bytes_per_triangle,
            r.bytes_per_texel,
            mr("renderer"),
            mr("bare-obvhs"),
            over("closest"),
            over("occluded"),
        );
    }
    s += "\nThe BVH build alone, by step (wall seconds; PLOC, reinsertion and CWBVH conversion are thread seconds summed over the chunks, which run side by side; `render/src/bvh/build.rs`):\n\n| triangles | chunks | boxes | tie check | partition | chunks (wall) | PLOC (thread) | reinsertion (thread) | CWBVH (thread) | reorder | total |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
    for r in rows {
        let p = &r.bvh_profile;
        let f = |d: std::time::Duration| format!("{:.2}", d.as_secs_f64());
        s += &format!(
            "| {}{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.triangles,
            if p.jittered { " (jittered)" } else { "" },
            p.chunk_count,
            f(p.boxes),
            f(p.tie_check),
            f(p.partition),
            f(p.chunks),
            f(p.ploc),
            f(p.reinsertion),
            f(p.cwbvh),
            f(p.reorder),
            f(p.total()),
        );
    }
    s
}
