//! `--reuse control` (issue 20): the hemicache's cache as a control variate for one path-traced
//! direction per sample. It must be deterministic per tile (so a farm's stitched tiles are the
//! local render), leave `--reuse paper` (the default) as it was, and be unbiased: the mean of
//! many passes converges to the reference, where the paper's rule keeps its bias.

mod common;
use common::*;
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::passes::{PassAccumulator, plan_pass_tiles};
use hemifarm_render::settings::Reuse;
use hemifarm_render::tile::channel_names;
use hemifarm_render::{FrameOptions, Method, Rect, RenderSettings, render_frame, render_pass, render_tile, render_tile_pass};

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
    let opts = |threads| FrameOptions { threads, tile_size: 16, reverse_order: threads == 2 };
    let rect = Rect { x: 16, y: 16, w: 16, h: 16 };
    assert_eq!(render_tile(&scene, &s, rect).film, render_tile(&scene, &s, rect).film);
    assert_eq!(render_tile_pass(&scene, &s, rect, 0).film, render_tile(&scene, &s, rect).film);
    let paper = RenderSettings { reuse: Reuse::Paper, ..s.clone() };
    assert_ne!(render_tile(&scene, &paper, rect).film, render_tile(&scene, &s, rect).film);

    let three = RenderSettings { passes: Some(3), ..s.clone() };
    let a = render_frame(&scene, &three, &opts(1), &|_, _| {}).unwrap();
    let b = render_frame(&scene, &three, &opts(2), &|_, _| {}).unwrap();
    assert_eq!(a.film, b.film, "passes must not depend on threads or tile order");
    let mut acc = PassAccumulator::new(Rect { x: 0, y: 0, w: 48, h: 40 }, &channel_names(s.method));
    for pass in 0..3 {
        for r in plan_pass_tiles(48, 40, 16, pass) {
            acc.add(&render_tile_pass(&scene, &s, r, pass).film);
        }
    }
    assert_eq!(a.film, acc.film());
    assert_eq!(a.estimated_relmse, acc.estimated_relmse());
    // Unbiased by construction: no bias probes, no bias term.
    assert_eq!(a.estimated_bias, None);
    assert_eq!(a.stats.probe_hemispheres, 0);

    // JSON: the field round-trips; settings without it (every job written before it) read as
    // the paper's rule and serialise as before.
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains(r#""reuse":"control""#), "{json}");
    assert_eq!(serde_json::from_str::<RenderSettings>(&json).unwrap(), s);
    assert!(!serde_json::to_string(&paper).unwrap().contains("reuse"));
    assert_eq!(serde_json::from_str::<RenderSettings>("{}").unwrap().reuse, Reuse::Paper);
    let clip = RenderSettings { light_removal: hemifarm_render::settings::LightRemoval::Clip, ..s.clone() };
    assert!(clip.validate().unwrap_err().contains("reuse control"));
}
