//! ARCHITECTURE.md invariant 1: pixels depend only on (scene, settings, tile) — never on threads or order.

mod common;
use common::*;
use hemifarm_render::settings::Walk;
use hemifarm_render::{FrameOptions, Method, RenderSettings, render_frame};

#[test]
fn path_image_is_bit_identical_for_any_threads_and_tile_size() {
    let scene = load("room");
    let s = RenderSettings { width: Some(48), height: Some(40), spp: Some(4), ..Default::default() };
    let a = render(&scene, &s, 1, 8);
    let b = render(&scene, &s, 2, 13);
    let c = render(&scene, &s, 3, 64);
    assert_eq!(a, b);
    assert_eq!(a, c);
    let other_seed = render(&scene, &RenderSettings { seed: 1, ..s.clone() }, 2, 8);
    assert_ne!(a.channels[0].data, other_seed.channels[0].data, "the seed must matter");
}

#[test]
fn hemicache_image_is_bit_identical_for_any_threads_and_tile_order() {
    let scene = load("room");
    for walk in [Walk::Serpentine, Walk::Hilbert] {
        let s = RenderSettings {
            width: Some(48),
            height: Some(48),
            method: Method::Hemicache,
            cells_z: 8,
            cells_phi: 16,
            walk,
            ..Default::default()
        };
        let run = |threads, reverse_order| {
            render_frame(&scene, &s, &FrameOptions { threads, tile_size: 16, reverse_order }, &|_, _| {}).unwrap().film
        };
        let a = run(1, false);
        let b = run(2, true);
        assert_eq!(a, b, "{walk:?}");
        assert!(a.channel("cache_hit").unwrap().iter().any(|&h| h > 0.0), "the cache was used");
    }
}

#[test]
fn exr_files_are_bit_identical() {
    let scene = load("cornell");
    let s = RenderSettings { width: Some(32), height: Some(32), spp: Some(2), ..Default::default() };
    let dir = std::env::temp_dir().join(format!("hemifarm-det-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    render(&scene, &s, 1, 7).write_exr(&dir.join("a.exr")).unwrap();
    render(&scene, &s, 2, 32).write_exr(&dir.join("b.exr")).unwrap();
    assert_eq!(std::fs::read(dir.join("a.exr")).unwrap(), std::fs::read(dir.join("b.exr")).unwrap());
}
