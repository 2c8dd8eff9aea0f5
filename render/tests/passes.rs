//! Progressive passes (issue 10): the per-pixel variance the passes give must be an honest
//! estimate of the error of their mean, and `render_frame`'s pass loop (fixed count, target
//! error, adaptive tiles) must be the accumulation of independent, deterministic passes.

mod common;
use common::*;
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::passes::{PassAccumulator, PassRule, plan_pass_tiles};
use hemifarm_render::tile::channel_names;
use hemifarm_render::{FrameOptions, Method, Rect, RenderSettings, render_frame, render_pass, render_tile, render_tile_pass};

/// relMSE-normalised squared difference of two films' R, G, B, over `reference`'s pixels.
fn relmse_between(a: &Film, b: &Film, reference: &Film) -> f64 {
    let mut sum = 0.0;
    for c in 0..3 {
        for ((x, y), r) in a.channels[c].data.iter().zip(&b.channels[c].data).zip(&reference.channels[c].data) {
            let (d, r) = (*x as f64 - *y as f64, *r as f64);
            sum += d * d / (r * r + 0.01);
        }
    }
    sum / (3 * a.rect.area()) as f64
}

/// Every scene with a reference: the estimated relMSE of the mean of 2, 4 and 16 default
/// hemicache passes is within a factor 1.5 of the true variance part of its relMSE.
///
/// The truth is measured without the method's bias (which no estimate from the passes can
/// see, see docs/HEMICACHE.md): two independent N-pass means A (passes 2iN..(2i+1)N) and B
/// (the next N) differ by E|A − B|² = 2 Var(mean of N), so half their relMSE-normalised
/// squared difference is the true relMSE of an N-pass mean less its bias². One pair is a
/// noisy truth where a few pixels carry the error (the Cornell box's light edge: a single pair
/// at 16 passes came out at 0.61 of the estimate, the next pair at 1.00), so truth and
/// estimate are both averaged over every disjoint pair of the 64 passes (16 pairs at 2
/// passes, 8 at 4, 2 at 16). The relMSE against the reference is printed beside it. Rendered
/// at a quarter of the reference's size (64×64).
#[test]
#[ignore = "about 30 minutes on a loaded 2-core machine (64 passes of 10 scenes): run with --ignored; see docs/HEMICACHE.md"]
fn estimated_relmse_is_within_a_factor_1_5_of_the_true_variance_at_2_4_and_16_passes() {
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(ref_dir().join("meta.json")).unwrap()).unwrap();
    let mut failures = Vec::new();
    let mut names: Vec<&str> = meta.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    names.sort();
    for name in names {
        if !scenes_dir().join(format!("{name}.gltf")).exists() {
            continue;
        }
        let scene = load(name);
        let reference = Film::read_exr(&ref_dir().join(format!("{name}.exr"))).unwrap();
        let factor = (reference.rect.w / 64).max(1);
        let reference = box_downsample(&reference, factor);
        let (w, h) = (reference.rect.w, reference.rect.h);
        let s = RenderSettings { width: Some(w), height: Some(h), method: Method::Hemicache, ..Default::default() };
        let opts = FrameOptions { threads: 0, tile_size: 32, reverse_order: false };
        let passes: Vec<Film> = (0..64).map(|p| render_pass(&scene, &s, &opts, p, &|_, _| {}).unwrap().film).collect();
        for n in [2usize, 4, 16] {
            let mean = |range: std::ops::Range<usize>| {
                let mut acc = PassAccumulator::new(Rect { x: 0, y: 0, w, h }, &channel_names(s.method));
                passes[range].iter().for_each(|f| acc.add(f));
                acc
            };
            let pairs = passes.len() / (2 * n);
            let (mut est, mut truth, mut against_reference) = (0.0, 0.0, 0.0);
            for i in 0..pairs {
                let (a, b) = (mean(2 * i * n..(2 * i + 1) * n), mean((2 * i + 1) * n..(2 * i + 2) * n));
                est += (a.estimated_relmse().unwrap() + b.estimated_relmse().unwrap()) / (2 * pairs) as f64;
                truth += relmse_between(&a.film(), &b.film(), &reference) / (2 * pairs) as f64;
                against_reference += compare(&a.film(), &reference).unwrap().relmse / pairs as f64;
            }
            let ratio = est / truth;
            eprintln!(
                "{name:14} {n:2} passes ({pairs} pairs): estimated {est:.6} true variance {truth:.6} ratio {ratio:.3} (relMSE against the reference {against_reference:.6})"
            );
            if !(1.0 / 1.5..=1.5).contains(&ratio) {
                failures.push(format!("{name} at {n} passes: estimate {est:.6} vs true {truth:.6} (ratio {ratio:.3})"));
            }
        }
    }
    assert!(failures.is_empty(), "estimates off by more than 1.5x:\n{}", failures.join("\n"));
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
    assert_eq!(single.film, render_pass(&scene, &s, &one(2), 0, &|_, _| {}).unwrap().film);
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
/// accumulator of R, G, B only (all the rule reads), the next pass decided from it. The same
/// passes, tiles and film as `render_frame`, adaptive on and off.
#[test]
fn the_pass_rule_applied_tile_by_tile_from_rgb_alone_is_render_frame() {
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
        let mut rgb = PassAccumulator::new(full, &["R", "G", "B"]);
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
