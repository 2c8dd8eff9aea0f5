//! `tests/scenes/textured.gltf` (textures with REPEAT / CLAMP_TO_EDGE and KHR_texture_transform,
//! TEXCOORD_1, a smooth sphere with COLOR_0, an alpha-MASK screen casting a cut-out shadow)
//! against its Mitsuba reference `tests/ref/textured.exr`, converted by tools/eval with the same
//! texture, UV, vertex-normal and alpha conventions. The path tracer must be unbiased (mean
//! luminance within 1%) with no more noise per sample than 1.3× Mitsuba's (relMSE at 16 spp,
//! tests/ref/peers/peer_textured_mitsuba.csv); the hemicache within 2% of the mean luminance.

mod common;
use common::*;
use hemifarm_render::image_metrics::Metrics;
use hemifarm_render::{Method, RenderSettings};

fn textured(s: &RenderSettings) -> Metrics {
    let scene = load("textured");
    assert!(scene.warnings.is_empty(), "textured.gltf must load without warnings: {:?}", scene.warnings);
    score(&scene, "textured", s)
}

#[test]
fn textured_path_matches_mitsuba() {
    let spp = 16;
    let m = textured(&RenderSettings { width: Some(256), height: Some(256), spp: Some(spp), ..Default::default() });
    let peer = mitsuba_relmse("peer_textured_mitsuba.csv", "textured", spp);
    eprintln!(
        "textured path {spp} spp: relMSE {:.5} (Mitsuba {peer:.5}, ratio {:.3}), mean-lum ratio {:.4}",
        m.relmse,
        m.relmse / peer,
        m.mean_lum_ratio
    );
    assert!((m.mean_lum_ratio - 1.0).abs() < 0.01, "textured: mean-luminance ratio {}", m.mean_lum_ratio);
    assert!(m.relmse <= 1.3 * peer, "textured: relMSE {} > 1.3 × Mitsuba's {peer}", m.relmse);
}

#[test]
fn textured_hemicache_is_unbiased() {
    let m = textured(&RenderSettings { width: Some(256), height: Some(256), method: Method::Hemicache, ..Default::default() });
    eprintln!("textured hemicache: relMSE {:.5}, mean-lum ratio {:.4}", m.relmse, m.mean_lum_ratio);
    assert!((m.mean_lum_ratio - 1.0).abs() < 0.02, "textured: hemicache mean-luminance ratio {}", m.mean_lum_ratio);
}
