//! The analytic scenes render within 1% of `scenes[0].extras.expected_mean_radiance`.

mod common;
use common::*;
use hemifarm_render::{Method, RenderSettings};

fn check(name: &str, method: Method, spp: u32, tol: f64) {
    let scene = load(name);
    let s = RenderSettings { method, spp: Some(spp), ..Default::default() };
    let film = render(&scene, &s, 0, 16);
    let got = film.mean_radiance();
    let exp = expected_mean(name);
    let err = got / exp - 1.0;
    assert!(err.abs() < tol, "{name} {method:?}: mean {got:.5}, expected {exp:.5} ({:+.3}%)", err * 100.0);
}

#[test]
fn furnace_path() {
    check("test_furnace", Method::Path, 256, 0.01);
}

#[test]
fn area_light_path() {
    check("test_area", Method::Path, 1024, 0.01);
}

#[test]
fn spot_light_path() {
    check("test_spot", Method::Path, 64, 0.01);
}

/// The furnace is the hemicache's hardest analytic case: every cell value is a long random path
/// (albedo 0.8) and the cache reuses it across its tile, so the image mean of a 32×32 render
/// scatters by ±2% between seeds. At 128×128 with 4 paths per traced cell it stays within 1%
/// (seeds 0, 1, 2 gave 4.972, 4.993, 4.998).
#[test]
fn furnace_hemicache() {
    let scene = load("test_furnace");
    let s = RenderSettings { method: Method::Hemicache, width: Some(128), height: Some(128), cell_paths: 4, ..Default::default() };
    let got = render(&scene, &s, 0, 32).mean_radiance();
    assert!((got / 5.0 - 1.0).abs() < 0.01, "furnace hemicache mean {got}, expected 5");
}

#[test]
fn area_light_hemicache() {
    check("test_area", Method::Hemicache, 16, 0.01);
}

#[test]
fn spot_light_hemicache() {
    check("test_spot", Method::Hemicache, 4, 0.01);
}

/// max_depth counts segments as Mitsuba does: 1 sees only emitters, 2 adds direct light.
#[test]
fn max_depth_counts_segments() {
    let scene = load("test_furnace");
    let mean = |d| render(&scene, &RenderSettings { spp: Some(64), max_depth: d, ..Default::default() }, 0, 16).mean_radiance();
    // Furnace: L = Le Σ_{k<d} a^k with a = 0.8, Le = 1.
    for (d, exp) in [(1u32, 1.0f64), (2, 1.8), (3, 2.44)] {
        let got = mean(d);
        assert!((got / exp - 1.0).abs() < 0.01, "max_depth {d}: {got} vs {exp}");
    }
}
