//! Against the independent (Mitsuba 3) references: the path tracer has no bias (mean-luminance
//! ratio within 1% of 1) and the same noise per sample (relMSE at most 1.3× Mitsuba's at the
//! same spp, from the shipped peer curves).

mod common;
use common::*;
use hemifarm_render::RenderSettings;

fn against_mitsuba(name: &str, peers: &str, spp: u32) {
    let scene = load(name);
    let s = RenderSettings { width: Some(256), height: Some(256), spp: Some(spp), ..Default::default() };
    let m = score(&scene, name, &s);
    let peer = mitsuba_relmse(peers, name, spp);
    eprintln!("{name}: relMSE {:.5} (Mitsuba {peer:.5}, ratio {:.3}), mean-lum ratio {:.4}", m.relmse, m.relmse / peer, m.mean_lum_ratio);
    assert!((m.mean_lum_ratio - 1.0).abs() < 0.01, "{name}: mean-luminance ratio {}", m.mean_lum_ratio);
    assert!(m.relmse <= 1.3 * peer, "{name}: relMSE {} > 1.3 × Mitsuba's {peer}", m.relmse);
}

#[test]
fn room_matches_mitsuba() {
    against_mitsuba("room", "peer_curve_mitsuba.csv", 64);
}

#[test]
fn cornell_matches_mitsuba() {
    against_mitsuba("cornell", "peer_curve_mitsuba.csv", 64);
}

// Our own failure scenes, against Mitsuba at 16 spp (tests/ref/peers/peer_failure_mitsuba.csv,
// made with tools/eval/peer_mitsuba.py and scored with tools/eval/evalcommon.py).

#[test]
fn hall_matches_mitsuba() {
    against_mitsuba("hall", "peer_failure_mitsuba.csv", 16);
}

#[test]
fn mirror_matches_mitsuba() {
    against_mitsuba("mirror", "peer_failure_mitsuba.csv", 16);
}

#[test]
fn tiny_light_matches_mitsuba() {
    against_mitsuba("tiny_light", "peer_failure_mitsuba.csv", 16);
}

#[test]
fn thin_wall_matches_mitsuba() {
    against_mitsuba("thin_wall", "peer_failure_mitsuba.csv", 16);
}

#[test]
fn thin_wall_top_matches_mitsuba() {
    against_mitsuba("thin_wall_top", "peer_failure_mitsuba.csv", 16);
}

#[test]
fn corners_match_mitsuba() {
    against_mitsuba("corners", "peer_failure_mitsuba.csv", 16);
}

#[test]
fn point_light_matches_mitsuba() {
    against_mitsuba("point_light", "peer_failure_mitsuba.csv", 16);
}
