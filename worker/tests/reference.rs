//! Against the independent (Mitsuba 3) references: the path tracer has no bias (mean-luminance
//! ratio within 1% of 1) and the same noise per sample (relMSE at most 1.3× Mitsuba's at the
//! same spp, from the shipped peer curve).

mod common;
use common::*;
use worker::RenderSettings;
use worker::film::Film;
use worker::metrics::compare;

fn against_mitsuba(name: &str) {
    let scene = load(name);
    let s = RenderSettings { width: Some(256), height: Some(256), spp: Some(64), ..Default::default() };
    let film = render(&scene, &s, 0, 32);
    let reference = Film::read_exr(&ref_dir().join(format!("{name}.exr"))).unwrap();
    let m = compare(&film, &reference).unwrap();
    let peer = mitsuba_relmse(name, 64);
    eprintln!("{name}: relMSE {:.5} (Mitsuba {peer:.5}, ratio {:.3}), mean-lum ratio {:.4}", m.relmse, m.relmse / peer, m.mean_lum_ratio);
    assert!((m.mean_lum_ratio - 1.0).abs() < 0.01, "{name}: mean-luminance ratio {}", m.mean_lum_ratio);
    assert!(m.relmse <= 1.3 * peer, "{name}: relMSE {} > 1.3 × Mitsuba's {peer}", m.relmse);
    assert_eq!(m.nonfinite_pixels, 0);
}

#[test]
fn room_matches_mitsuba() {
    against_mitsuba("room");
}

#[test]
fn cornell_matches_mitsuba() {
    against_mitsuba("cornell");
}
