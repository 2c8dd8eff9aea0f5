//! Light leaking through a thin wall (docs/ESTIMATOR.md "What a cache point holds and when it may
//! be reused": the paper's closest point per cell is never checked for visibility). `thin_wall_top` looks down on a lit room and a dark one
//! separated by a zero-thickness partition that runs through screen tiles; we measure the
//! luminance of the dark room in a band next to the wall for each reuse guard.

mod common;
use common::*;
use hemifarm_render::film::luminance;
use hemifarm_render::settings::ReuseGuard;
use hemifarm_render::{Method, RenderSettings};

/// Mean luminance of the dark room's band next to the wall, and the wall's column.
fn band_leak(film: &hemifarm_render::film::Film) -> (f64, usize) {
    let (w, h) = (film.rect.w as usize, film.rect.h as usize);
    let lum = |x: usize, y: usize| luminance(film.rgb(y * w + x)) as f64;
    let col: Vec<f64> = (0..w).map(|x| (0..h).map(|y| lum(x, y)).sum::<f64>() / h as f64).collect();
    let lit = col[..w / 4].iter().sum::<f64>() / (w / 4) as f64;
    let wall = col.iter().position(|&c| c < 0.01 * lit).expect("a dark room");
    let (x0, x1) = (wall + 3, wall + w / 16);
    let band = (x0..x1).map(|x| (0..h).map(|y| lum(x, y)).sum::<f64>()).sum::<f64>() / ((x1 - x0) * h) as f64;
    (band / lit, wall)
}

#[test]
fn visibility_guard_stops_most_of_the_leak() {
    let scene = load("thin_wall_top");
    let run = |reuse_guard| {
        let s = RenderSettings { width: Some(256), height: Some(256), method: Method::Hemicache, reuse_guard, ..Default::default() };
        band_leak(&render(&scene, &s, 0, 32))
    };
    let path =
        band_leak(&render(&scene, &RenderSettings { width: Some(256), height: Some(256), spp: Some(64), ..Default::default() }, 0, 32));
    let (none, wall) = run(ReuseGuard::None);
    let (vis, _) = run(ReuseGuard::Visibility);
    let (occ, _) = run(ReuseGuard::Occlusion);
    eprintln!(
        "band luminance / lit room (wall at column {wall}): path {:.2e}, none {none:.2e}, visibility {vis:.2e}, occlusion {occ:.2e}",
        path.0
    );
    assert!(wall % 32 != 0, "the wall must run through tiles, not along a tile edge");
    assert!(none > 20.0 * path.0.max(1e-5), "the paper's cache leaks (none {none}, path {})", path.0);
    assert!(vis < none / 5.0, "visibility guard {vis} vs none {none}");
    assert!(occ < 3.0 * path.0.max(1e-5), "occlusion guard {occ} vs path {}", path.0);
}
