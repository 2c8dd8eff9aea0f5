//! Reuse-driven refinement (`refine_every`) and stratified interleaved caches
//! (`stratify_interleave`): deterministic per (scene, settings, tile), unbiased on the
//! analytic scenes, and refinement lowers the error of the same cache positions.

mod common;
use common::*;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::{FrameOptions, Method, RenderSettings, render_frame};

fn hemi(w: u32) -> RenderSettings {
    RenderSettings { width: Some(w), height: Some(w), method: Method::Hemicache, ..Default::default() }
}

#[test]
fn refined_and_stratified_images_are_bit_identical_for_any_threads_and_tile_order() {
    let scene = load("room");
    let s = RenderSettings { cells_z: 8, cells_phi: 16, refine_every: 3, stratify_interleave: true, ..hemi(48) };
    let run = |s: &RenderSettings, threads, reverse_order| {
        render_frame(&scene, s, &FrameOptions { threads, tile_size: 16, reverse_order }, &|_, _| {}).unwrap()
    };
    let (a, b) = (run(&s, 1, false), run(&s, 2, true));
    assert_eq!(a.film, b.film);
    let plain = run(&RenderSettings { refine_every: 0, ..s.clone() }, 2, false);
    assert!(a.stats.rays.total() > plain.stats.rays.total(), "refinement traces more paths");
    assert_ne!(a.film.channels[0].data, plain.film.channels[0].data, "refinement changes the values");
    // Stratification moves only the traced rays' jitter: same settings without it differ.
    let unstratified = run(&RenderSettings { stratify_interleave: false, ..s.clone() }, 2, false);
    assert_ne!(a.film.channels[0].data, unstratified.film.channels[0].data);
}

/// More paths per heavily reused point, same points (same seed): the error falls.
#[test]
fn refinement_lowers_the_error_of_the_same_cache() {
    let scene = load("room");
    let reference = hemifarm_render::film::Film::read_exr(&ref_dir().join("room.exr")).unwrap();
    let reference = box_downsample(&reference, reference.rect.w / 64);
    let err = |refine_every| {
        let film = render(&scene, &RenderSettings { refine_every, ..hemi(64) }, 0, 32);
        compare(&film, &reference).unwrap().relmse
    };
    let (plain, refined) = (err(0), err(4));
    assert!(refined < 0.9 * plain, "relMSE refined {refined:.5} vs plain {plain:.5}");
}

#[test]
fn refined_and_stratified_means_match_the_analytic_scenes() {
    for (name, w, tol) in [("test_area", 64, 0.01), ("test_furnace", 128, 0.015)] {
        let scene = load(name);
        let s = RenderSettings { refine_every: 4, stratify_interleave: true, ..hemi(w) };
        let got = render(&scene, &s, 0, 32).mean_radiance();
        let exp = expected_mean(name);
        assert!((got / exp - 1.0).abs() < tol, "{name}: mean {got:.5}, expected {exp:.5}");
    }
}
