//! `--reuse control` (issue 20): the hemicache's cache as a control variate for one path-traced
//! direction per sample. It must be deterministic per tile (so a farm's stitched tiles are the
//! local render), leave `--reuse paper` (the default) as it was, and be unbiased: the mean of
//! many passes converges to the reference, where the paper's rule keeps its bias.

mod common;
use common::*;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::settings::Reuse;
use hemifarm_render::{FrameOptions, Method, Rect, RenderSettings, render_frame, render_tile, render_tile_pass};

fn control(w: u32, h: u32) -> RenderSettings {
    RenderSettings { width: Some(w), height: Some(h), method: Method::Hemicache, reuse: Reuse::Control, ..Default::default() }
}

/// A tile depends only on (scene, settings, tile, pass); passes rendered tile by tile on each
/// pass's own grid, as the farm's waves render them, accumulate to `render_frame`'s film; the
/// setting reaches the renderer (the image is not the paper's) and travels in JSON.
#[test]
fn control_reuse_is_deterministic_per_tile_and_stitches_to_the_local_render() {
    let scene = load("room");
    let s = RenderSettings { spp: Some(2), ..control(48, 40) };
    let rect = Rect { x: 16, y: 16, w: 16, h: 16 };
    assert_eq!(render_tile(&scene, &s, rect).film, render_tile(&scene, &s, rect).film);
    assert_eq!(render_tile_pass(&scene, &s, rect, 0).film, render_tile(&scene, &s, rect).film);
    let paper = RenderSettings { reuse: Reuse::Paper, ..s.clone() };
    assert_ne!(render_tile(&scene, &paper, rect).film, render_tile(&scene, &s, rect).film);

    let (a, acc) = three_passes_stitched(&scene, &s);
    assert_eq!(a.estimated_relmse, acc.estimated_relmse());
    // Unbiased by construction: no bias probes, no bias term.
    assert_eq!(a.estimated_bias, None);
    assert_eq!(a.stats.probe_hemispheres, 0);

    // JSON: the field round-trips; settings without it (every job written before it) read as
    // the paper's rule and serialise as before.
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains(r#""reuse":"control""#), "{json}");
    assert_eq!(serde_json::from_str::<RenderSettings>(&json).unwrap(), s);
    assert!(!serde_json::to_string(&paper).unwrap().contains(r#""reuse":"#));
    assert_eq!(serde_json::from_str::<RenderSettings>("{}").unwrap().reuse, Reuse::Paper);
    let clip = RenderSettings { light_removal: hemifarm_render::settings::LightRemoval::Clip, ..s.clone() };
    assert!(clip.validate().unwrap_err().contains("reuse control"));
}

/// Issue 20 goal 3, reduced: on the scenes where the paper's rule is most biased (a wall
/// mirror, a dark room lit through a doorway), the mean luminance of 16 control passes at
/// 64×64 matches the reference (box-downsampled) within four standard errors of the passes'
/// scatter plus 0.5% (what our converged path tracer and Mitsuba may differ by). The paper's
/// rule, same passes, is printed beside it (measured: thin_wall 0.9805 ± 0.0055 against
/// control's 1.0034 ± 0.0084); this bound is too loose to fail it, so it is not asserted. The
/// full version (64 passes, every scene, relMSE) is the ignored test below.
#[test]
fn the_mean_of_control_passes_matches_the_reference_luminance() {
    let mut report = Vec::new();
    for name in ["mirror", "thin_wall"] {
        let reference = box_downsample(&reference_film(name), 4);
        let target = mean_lum(&reference);
        let s = RenderSettings { spp: Some(4), ..control(64, 64) };
        let (lum, se, _) = pass_means(name, &s, 16);
        let (paper, paper_se, _) = pass_means(name, &RenderSettings { reuse: Reuse::Paper, ..s.clone() }, 16);
        report.push(format!(
            "{name}: control {:.4} ± {:.4}, paper {:.4} ± {:.4} (of the reference)",
            lum / target,
            se / target,
            paper / target,
            paper_se / target
        ));
        assert!((lum - target).abs() <= 4.0 * se + 0.005 * target, "{}", report.join("\n"));
    }
    eprintln!("{}", report.join("\n"));
}

/// Issue 20 goal 3, full: on every scene with a reference, at 128×128 (tiny at its 16×16), the
/// mean of 64 default control passes is no farther from the reference than its own estimated
/// variance plus twice the floor. The floor is what our converged path tracer still differs
/// from the reference by, measured as in the honesty test in `passes.rs`: the reference's noise
/// plus any difference in how the two renderers read the scene.
#[test]
#[ignore = "about 15 minutes on a quiet 2-core machine: run with --ignored; see docs/HEMICACHE.md"]
fn the_mean_of_64_control_passes_is_within_twice_the_floor_on_every_scene() {
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(ref_dir().join("meta.json")).unwrap()).unwrap();
    let mut names: Vec<&str> = meta.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    names.sort();
    let mut failures = Vec::new();
    for name in names.into_iter().filter(|n| scenes_dir().join(format!("{n}.gltf")).exists()) {
        let full = reference_film(name);
        let reference = box_downsample(&full, (full.rect.w / 128).max(1));
        let (w, h) = (reference.rect.w, reference.rect.h);
        let scene = load(name);
        let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
        let path = RenderSettings { width: Some(w), height: Some(h), spp: Some(256), passes: Some(4), ..Default::default() };
        let converged = render_frame(&scene, &path, &opts, &|_, _| {}).unwrap();
        let floor = compare(&converged.film, &reference).unwrap().relmse - converged.estimated_relmse.unwrap();
        let (_, _, acc) = pass_means(name, &control(w, h), 64);
        let relmse = compare(&acc.film(), &reference).unwrap().relmse;
        let var = acc.estimated_relmse().unwrap();
        let excess = relmse - var;
        eprintln!("{name:14} 64 passes: relMSE {relmse:.6} = variance {var:.6} + {excess:.6} (floor {floor:.6})");
        if excess > 2.0 * floor.max(0.0) + 1e-5 {
            failures.push(format!("{name}: relMSE {relmse:.6} - variance {var:.6} = {excess:.6} > 2 x floor {floor:.6}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
