//! Progressive passes (issue 10): the estimate the passes give (variance plus the bias
//! probes' term) must be an honest estimate of the error of their mean, and `render_frame`'s pass loop (fixed count, target
//! error, adaptive tiles) must be the accumulation of independent, deterministic passes.

mod common;
use common::*;
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::passes::{BIAS_CHANNELS, PassAccumulator, PassRule, plan_pass_tiles};
use hemifarm_render::tile::channel_names;
use hemifarm_render::{FrameOptions, Method, Rect, RenderSettings, render_frame, render_pass, render_tile, render_tile_pass};

/// Scene `name`, its reference box-downsampled to about `size` wide (and the factor), and the
/// floor no estimate can see: the relMSE of a converged path render (4 passes of 256 spp)
/// against that reference less the render's own estimated variance.
fn reference_and_floor(name: &str, size: u32) -> (hemifarm_render::Scene, Film, u32, f64) {
    let scene = load(name);
    let reference = Film::read_exr(&ref_dir().join(format!("{name}.exr"))).unwrap();
    let factor = (reference.rect.w / size).max(1);
    let reference = box_downsample(&reference, factor);
    let (w, h) = (reference.rect.w, reference.rect.h);
    let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
    let path =
        RenderSettings { width: Some(w), height: Some(h), method: Method::Path, spp: Some(256), passes: Some(4), ..Default::default() };
    let converged = render_frame(&scene, &path, &opts, &|_, _| {}).unwrap();
    let floor = compare(&converged.film, &reference).unwrap().relmse - converged.estimated_relmse.unwrap();
    (scene, reference, factor, floor)
}

/// Every scene with a reference: the estimated relMSE of the mean of 2, 4 and 16 default
/// hemicache passes is within a factor 1.5 of its true relMSE against the reference (the
/// normal suite runs a reduced case: [`the_estimate_is_honest_on_a_small_room`]).
///
/// The truth is the relMSE against the Mitsuba reference less what hemifarm's path tracer,
/// converged, still differs from that reference by: the reference's own noise and any
/// difference in how the two renderers read the scene (the textured scene's is measurable), a
/// floor no hemicache estimate can see. The floor is measured here, as the relMSE of a
/// 1024-spp path render against the reference less that render's own estimated variance. The
/// truth includes the hemicache's bias, which the estimate sees through its bias probes. Truth and estimate are
/// averaged over the disjoint groups of `total` passes (with 32: 16 groups of 2 passes, 8 of 4, 2 of 16): a
/// single group's truth is noisy where a few pixels carry the error (the Cornell box's light
/// edge). Rendered at `size` (128: half the reference's), the reference box-downsampled to it.
/// Returns the scenes and pass counts whose ratio is outside [1/1.5, 1.5].
fn honesty_failures(only: Option<&[&str]>, size: u32, total: usize, counts: &[usize]) -> Vec<String> {
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(ref_dir().join("meta.json")).unwrap()).unwrap();
    let mut failures = Vec::new();
    let mut names: Vec<&str> = meta.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    names.sort();
    let mut tested = 0;
    for name in names {
        if !scenes_dir().join(format!("{name}.gltf")).exists() || only.is_some_and(|o| !o.contains(&name)) {
            continue;
        }
        tested += 1;
        let (scene, reference, factor, floor) = reference_and_floor(name, size);
        let (w, h) = (reference.rect.w, reference.rect.h);
        let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
        // Progressive settings (so the passes carry bias probes), rendered pass by pass.
        let s =
            RenderSettings { width: Some(w), height: Some(h), method: Method::Hemicache, passes: Some(total as u32), ..Default::default() };
        let passes: Vec<Film> = (0..total as u32).map(|p| render_pass(&scene, &s, &opts, p, &|_, _| {}).unwrap().film).collect();
        for &n in counts {
            let groups = passes.len() / n;
            let (mut est, mut bias, mut truth) = (0.0, 0.0, 0.0);
            for g in 0..groups {
                let mut acc = PassAccumulator::new(Rect { x: 0, y: 0, w, h }, &channel_names(s.method));
                passes[g * n..(g + 1) * n].iter().for_each(|f| acc.add(f));
                est += acc.estimated_relmse().unwrap() / groups as f64;
                bias += acc.estimated_bias().unwrap() / groups as f64;
                truth += (compare(&acc.film(), &reference).unwrap().relmse - floor) / groups as f64;
            }
            let ratio = est / truth;
            eprintln!(
                "{name:14} {n:2} passes ({groups} groups): estimated {est:.6} (bias term {bias:.6}) true {truth:.6} ratio {ratio:.3} (floor {floor:.6}; reference noise {:.6})",
                meta[name]["halves_relmse"].as_f64().unwrap() / 4.0 / (factor * factor) as f64
            );
            if !(1.0 / 1.5..=1.5).contains(&ratio) {
                failures.push(format!("{name} at {n} passes: estimate {est:.6} vs true {truth:.6} (ratio {ratio:.3})"));
            }
        }
    }
    if tested == 0 {
        failures.push(format!("no scene with a reference was tested (asked for {only:?})"));
    }
    failures
}

#[test]
#[ignore = "about 6 minutes on a quiet 2-core machine (32 passes of 10 scenes at 128x128): run with --ignored; see docs/HEMICACHE.md"]
fn estimated_relmse_is_within_a_factor_1_5_of_the_true_relmse_at_2_4_and_16_passes() {
    let only = std::env::var("HEMIFARM_HONESTY_SCENES").ok();
    let only: Option<Vec<&str>> = only.as_deref().map(|o| o.split(',').collect());
    let failures = honesty_failures(only.as_deref(), 128, 32, &[2, 4, 16]);
    assert!(failures.is_empty(), "estimates off by more than 1.5x:\n{}", failures.join("\n"));
}

/// The same check, reduced so the normal suite runs it (seconds, not minutes): the room at
/// 64×64, 8 passes in groups of 2 and 4.
#[test]
fn the_estimate_is_honest_on_a_small_room() {
    let failures = honesty_failures(Some(&["room"]), 64, 8, &[2, 4]);
    assert!(failures.is_empty(), "estimates off by more than 1.5x:\n{}", failures.join("\n"));
}

/// A time-limited frame's passes ramp up in samples (1, 1, 2, 4, 8 of the hemicache's 8 spp)
/// and weigh by them: the estimate of their weighted mean (variance and bias terms) is still
/// within a factor 1.5 of its true relMSE, on the room at 64×64, averaged over 6 frames of 5
/// ramped passes (own seeds; a limit of 10⁶ s lets all 5 through, so nothing here is timed).
#[test]
fn ramped_time_limited_passes_keep_the_estimate_honest_on_a_small_room() {
    let (scene, reference, _, floor) = reference_and_floor("room", 64);
    let (w, h) = (reference.rect.w, reference.rect.h);
    let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
    let base = RenderSettings {
        width: Some(w),
        height: Some(h),
        method: Method::Hemicache,
        passes: Some(5),
        time_limit: Some(1e6),
        ..Default::default()
    };
    let groups = 6;
    let (mut est, mut truth) = (0.0, 0.0);
    for g in 0..groups {
        let frame = render_frame(&scene, &RenderSettings { seed: 1000 + g, ..base.clone() }, &opts, &|_, _| {}).unwrap();
        assert_eq!(frame.passes, 5);
        assert_eq!(frame.stats.samples, (w * h) as u64 * (1 + 1 + 2 + 4 + 8), "the ramp's samples");
        est += frame.estimated_relmse.unwrap() / groups as f64;
        truth += (compare(&frame.film, &reference).unwrap().relmse - floor) / groups as f64;
    }
    let ratio = est / truth;
    eprintln!("room, 5 ramped passes ({groups} frames): estimated {est:.6} true {truth:.6} ratio {ratio:.3} (floor {floor:.6})");
    assert!((1.0 / 1.5..=1.5).contains(&ratio), "estimate {est:.6} vs true {truth:.6} (ratio {ratio:.3})");
}

/// `render_frame` with `passes: N` is the mean of passes 0..N; its variance channel is the
/// accumulator's; pass 0 is the single-pass frame; and a tile of a pass depends only on
/// (scene, settings, tile, pass), whatever the threads.
#[test]
fn passes_are_deterministic_and_render_frame_is_their_mean() {
    let scene = load("room");
    let s = RenderSettings {
        width: Some(48),
        height: Some(40),
        method: Method::Hemicache,
        cells_z: 8,
        cells_phi: 16,
        spp: Some(2),
        ..Default::default()
    };
    let one = |threads| FrameOptions { threads, tile_size: 16, reverse_order: threads == 2 };
    let single = render_frame(&scene, &s, &one(1), &|_, _| {}).unwrap();
    assert_eq!(single.passes, 1);
    assert_eq!(single.estimated_relmse, None);
    assert_eq!(single.film, render_pass(&scene, &s, &one(2), 0, &|_, _| {}).unwrap().film.without(&BIAS_CHANNELS));
    let rect = Rect { x: 16, y: 16, w: 16, h: 16 };
    assert_eq!(render_tile_pass(&scene, &s, rect, 0).film, render_tile(&scene, &s, rect).film);
    assert_ne!(render_tile_pass(&scene, &s, rect, 1).film, render_tile_pass(&scene, &s, rect, 2).film);

    let three = RenderSettings { passes: Some(3), ..s.clone() };
    let a = render_frame(&scene, &three, &one(1), &|_, _| {}).unwrap();
    let b = render_frame(&scene, &three, &one(2), &|_, _| {}).unwrap();
    assert_eq!(a.film, b.film, "passes must not depend on threads or tile order");
    assert_eq!(a.passes, 3);
    let mut acc = PassAccumulator::new(Rect { x: 0, y: 0, w: 48, h: 40 }, &channel_names(s.method));
    for pass in 0..3 {
        // Each pass's own grid (shifted after pass 0), tile by tile, as a farm would render it.
        for r in plan_pass_tiles(48, 40, 16, pass) {
            acc.add(&render_tile_pass(&scene, &s, r, pass).film);
        }
    }
    assert_eq!(a.film, acc.film());
    assert_eq!(a.estimated_relmse, acc.estimated_relmse());
    assert!(a.film.channel("variance").unwrap().iter().any(|&v| v > 0.0));
    assert!(a.film.channel("passes").unwrap().iter().all(|&v| v == 3.0));
}

/// Bias probes read the frame without changing it: with and without them the film is the same
/// bits; their term is positive where the cache is biased (corners at 64×64, where reuse spans
/// far more of the scene per pixel than at full size) and there is none for the path tracer,
/// which has no probes.
#[test]
fn bias_probes_leave_the_image_alone_and_see_the_cache_bias() {
    let scene = load("corners");
    let s = RenderSettings { width: Some(64), height: Some(64), method: Method::Hemicache, passes: Some(4), ..Default::default() };
    let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
    let probed = render_frame(&scene, &s, &opts, &|_, _| {}).unwrap();
    let plain = render_frame(&scene, &RenderSettings { bias_probes: 0, ..s.clone() }, &opts, &|_, _| {}).unwrap();
    assert_eq!(probed.film, plain.film, "probes must not change the image");
    assert!(probed.stats.probe_hemispheres > 0 && plain.stats.probe_hemispheres == 0);
    let bias = probed.estimated_bias.expect("a bias term");
    assert!(bias > 0.0, "corners at 64x64 has a bias the probes should see: {bias}");
    assert_eq!(plain.estimated_bias, None);
    assert!((probed.estimated_relmse.unwrap() - plain.estimated_relmse.unwrap() - bias).abs() < 1e-12);
    let path = render_frame(&scene, &RenderSettings { method: Method::Path, spp: Some(4), ..s }, &opts, &|_, _| {}).unwrap();
    assert_eq!(path.estimated_bias, None);
}

/// `target_error` stops as soon as the estimate reaches the target; adaptive passes then leave
/// the quiet tiles at fewer passes than the noisy ones; `time_limit` stops early.
#[test]
fn target_error_stops_at_the_target_and_adaptive_passes_skip_quiet_tiles() {
    let scene = load("cornell");
    let s = RenderSettings {
        width: Some(64),
        height: Some(64),
        method: Method::Hemicache,
        cells_z: 8,
        cells_phi: 16,
        spp: Some(1),
        ..Default::default()
    };
    let opts = FrameOptions { threads: 0, tile_size: 16, reverse_order: false };
    let fixed = |n| render_frame(&scene, &RenderSettings { passes: Some(n), ..s.clone() }, &opts, &|_, _| {}).unwrap();
    let e4 = fixed(4).estimated_relmse.unwrap();
    let e8 = fixed(8).estimated_relmse.unwrap();
    assert!(e8 < e4, "more passes must lower the estimate: 4 → {e4}, 8 → {e8}");

    // Uniform passes: stops at the first pass count whose estimate is at most the target.
    let target = e8 * 1.0001;
    let uniform =
        render_frame(&scene, &RenderSettings { target_error: Some(target), adaptive: false, ..s.clone() }, &opts, &|_, _| {}).unwrap();
    assert!(uniform.estimated_relmse.unwrap() <= target);
    assert!(uniform.passes <= 8, "uniform passes: {} for a target 8 passes reach", uniform.passes);
    assert!(uniform.film.channel("passes").unwrap().iter().all(|&v| v == uniform.passes as f32));

    let adaptive = render_frame(&scene, &RenderSettings { target_error: Some(target), ..s.clone() }, &opts, &|_, _| {}).unwrap();
    assert!(adaptive.estimated_relmse.unwrap() <= target, "adaptive stopped above the target: {:?}", adaptive.estimated_relmse);
    let counts = adaptive.film.channel("passes").unwrap();
    let (lo, hi) = counts.iter().fold((f32::MAX, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(lo >= 4.0 && hi > lo, "adaptive passes should differ between tiles: {lo}..{hi}");
    assert!(
        adaptive.stats.pixels < uniform.stats.pixels * 2,
        "adaptive rendered {} pixels vs {}",
        adaptive.stats.pixels,
        uniform.stats.pixels
    );

    let limited =
        render_frame(&scene, &RenderSettings { target_error: Some(1e-12), time_limit: Some(1e-6), ..s.clone() }, &opts, &|_, _| {})
            .unwrap();
    assert_eq!(limited.passes, 1, "a time limit already passed after the first pass stops there");
}

/// The farm's way of applying [`PassRule`]: a pass's tiles rendered one by one, fed into an
/// accumulator of R, G, B and the bias probes only (all the rule reads), the next pass decided
/// from it. The same passes, tiles and film as `render_frame`, adaptive on and off.
#[test]
fn the_pass_rule_applied_tile_by_tile_from_rgb_and_probes_alone_is_render_frame() {
    let scene = load("cornell");
    let base = RenderSettings {
        width: Some(48),
        height: Some(48),
        method: Method::Hemicache,
        cells_z: 8,
        cells_phi: 16,
        spp: Some(1),
        ..Default::default()
    };
    let opts = FrameOptions { threads: 0, tile_size: 16, reverse_order: false };
    let e6 =
        render_frame(&scene, &RenderSettings { passes: Some(6), ..base.clone() }, &opts, &|_, _| {}).unwrap().estimated_relmse.unwrap();
    for adaptive in [true, false] {
        let s = RenderSettings { target_error: Some(e6), adaptive, ..base.clone() };
        let local = render_frame(&scene, &s, &opts, &|_, _| {}).unwrap();
        let rule = PassRule::new(&s);
        let full = Rect { x: 0, y: 0, w: 48, h: 48 };
        let rule_channels: Vec<&str> = ["R", "G", "B"].into_iter().chain(BIAS_CHANNELS).collect();
        let mut rgb = PassAccumulator::new(full, &rule_channels);
        let mut all = PassAccumulator::new(full, &channel_names(s.method));
        let mut pass = 0;
        while let Some(tiles) = rule.next_pass(&rgb, 48, 48, 16, pass, 0.0) {
            let grid = plan_pass_tiles(48, 48, 16, pass);
            for (i, r) in tiles {
                assert_eq!(grid[i as usize], r);
                let out = render_tile_pass(&scene, &s, r, pass);
                rgb.add(&out.film);
                all.add(&out.film);
            }
            pass += 1;
        }
        assert_eq!(pass, local.passes, "adaptive {adaptive}");
        assert!(pass > 4, "the target should need the adaptive passes: {pass}");
        assert_eq!(rgb.estimated_relmse(), local.estimated_relmse, "adaptive {adaptive}");
        assert_eq!(all.film(), local.film, "adaptive {adaptive}");
    }
    // A time limit stops before pass 1, never before pass 0; the pass cap stops at the cap.
    let timed = PassRule::new(&RenderSettings { time_limit: Some(1.0), ..base.clone() });
    let empty = PassAccumulator::new(Rect { x: 0, y: 0, w: 48, h: 48 }, &["R", "G", "B"]);
    assert!(timed.next_pass(&empty, 48, 48, 16, 0, 5.0).is_some());
    assert!(timed.next_pass(&empty, 48, 48, 16, 1, 5.0).is_none());
    assert!(timed.next_pass(&empty, 48, 48, 16, 1, 0.5).is_some());
    assert_eq!(timed.max_passes, hemifarm_render::settings::limits::MAX_PASSES, "a time limit alone renders as many passes as fit");
    let capped = PassRule::new(&RenderSettings { passes: Some(3), time_limit: Some(1.0), ..base });
    assert!(capped.next_pass(&empty, 48, 48, 16, 3, 0.0).is_none());
}
