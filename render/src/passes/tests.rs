use super::*;
use crate::sampling::mix64;
use crate::settings::Method;

#[test]
fn pass_grids_cover_the_frame_once_and_pass_zero_is_the_plain_grid() {
    assert_eq!(plan_pass_tiles(100, 70, 32, 0), crate::plan_tiles(100, 70, 32));
    for pass in 0..20 {
        let tiles = plan_pass_tiles(100, 70, 32, pass);
        let mut hits = vec![0u8; 100 * 70];
        for t in &tiles {
            assert!(t.w >= 1 && t.w <= 32 && t.h >= 1 && t.h <= 32, "{t:?}");
            for y in t.y..t.y + t.h {
                for x in t.x..t.x + t.w {
                    hits[(y * 100 + x) as usize] += 1;
                }
            }
        }
        assert!(hits.iter().all(|&h| h == 1), "pass {pass}");
    }
    let offsets: std::collections::HashSet<_> = (1..20).map(|p| pass_offset(32, p)).collect();
    assert!(offsets.len() > 10, "offsets should vary between passes: {offsets:?}");
    assert_eq!(pass_seed(7, 0), 7);
    assert_ne!(pass_seed(7, 1), pass_seed(7, 2));
}

#[test]
fn accumulator_mean_and_variance_match_the_textbook_formulas() {
    let rect = Rect { x: 0, y: 0, w: 2, h: 1 };
    let mut acc = PassAccumulator::new(rect, &["R", "G", "B"]);
    let vals = [1.0f32, 2.0, 4.0, 9.0];
    for &v in &vals {
        let mut f = Film::new(rect, &["R", "G", "B"]);
        for c in &mut f.channels {
            c.data = vec![v, 3.0];
        }
        acc.add(&f);
    }
    let mean = 4.0f64;
    let s2 = vals.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 3.0;
    assert!((acc.var_of_mean(0, 0) - s2 / 4.0).abs() < 1e-12);
    assert_eq!(acc.var_of_mean(1, 1), 0.0);
    let film = acc.film();
    assert_eq!(film.channel("R").unwrap(), &[4.0, 3.0]);
    assert_eq!(film.channel("passes").unwrap(), &[4.0, 4.0]);
    let v = s2 / 4.0;
    let expected = (v / (16.0 + 0.01)) / 2.0;
    assert!((acc.estimated_relmse().unwrap() - expected).abs() < 1e-12);
}

/// The bias term: D̄² − s²_D/n per probe pixel and colour, normalised by mean² + 0.01,
/// averaged over the probes only, and clamped at zero; it is added to the variance term,
/// the film leaves the probes out, and a target the bias alone exceeds stops the passes.
#[test]
fn bias_term_matches_the_textbook_formula_and_stops_an_unreachable_target() {
    let rect = Rect { x: 0, y: 0, w: 2, h: 1 };
    let names: Vec<&str> = ["R", "G", "B"].into_iter().chain(BIAS_CHANNELS).collect();
    let mut acc = PassAccumulator::new(rect, &names);
    let d = [0.1f32, 0.3, 0.2, 0.2];
    for &dv in &d {
        let mut f = Film::new(rect, &names);
        for c in 0..3 {
            f.channels[c].data = vec![1.0, 1.0];
            f.channels[3 + c].data = vec![dv, 0.0];
        }
        f.channels[6].data = vec![1.0, 0.0];
        acc.add(&f);
    }
    let mean = 0.2f64;
    let s2 = d.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 3.0;
    let expected = (mean * mean - s2 / 4.0) / (1.0 + 0.01);
    assert!((acc.estimated_bias().unwrap() - expected).abs() < 1e-6, "{:?} vs {expected}", acc.estimated_bias());
    assert_eq!(acc.estimated_relmse(), Some(0.0 + acc.estimated_bias().unwrap()), "no variance here: R, G, B are constant");
    let film = acc.film();
    assert!(BIAS_CHANNELS.iter().all(|b| film.channel(b).is_none()), "the mean film leaves the probes out");
    let rule = PassRule { max_passes: 100, target_error: Some(expected * 0.5), adaptive: true, time_limit: None, denoise: None, spp: 1 };
    assert!(rule.bias_floor_reached(acc.estimated_bias(), 4));
    assert!(rule.next_pass(&acc, 2, 1, 16, 4, 0.0).is_none(), "a target below the bias is out of reach");
    assert!(!rule.bias_floor_reached(acc.estimated_bias(), 3), "not trusted before ADAPTIVE_MIN_PASSES");
    let reachable = PassRule { target_error: Some(expected * 2.0), ..rule };
    assert!(reachable.next_pass(&acc, 2, 1, 16, 4, 0.0).is_none(), "the estimate is below this target: done");
}

/// `time_limit` with and without `denoise`: a pass starts only if, at the cost per sample of
/// the passes so far, it ends by the limit less the denoise reserve. Simulated frames whose
/// passes cost a fixed part plus a part per sample end (passes, then the denoise) within the
/// limit whenever the first pass and the reserve fit, and otherwise say so.
#[test]
fn a_time_limit_holds_back_the_next_pass_and_the_denoise_step() {
    let plain = PassRule::new(&RenderSettings { time_limit: Some(10.0), ..Default::default() });
    assert_eq!(plain.spp, 64, "path's full pass");
    assert!(plain.time_allows(99.0, 0, 1), "pass 0 always renders");
    // Pass 1 (1 spp) after pass 0 (1 spp): predicted to take as long again.
    assert!(plain.time_allows(5.0, 1, 1) && !plain.time_allows(5.1, 1, 1));
    // Pass 3 (4 spp) after 1 + 1 + 2 spp: as long again; pass 8 (64) after 128 spp: half again.
    assert!(plain.time_allows(5.0, 3, 1) && !plain.time_allows(5.01, 3, 1));
    assert!(plain.time_allows(6.66, 8, 1) && !plain.time_allows(6.67, 8, 1));
    let px = 256 * 256;
    let reserve = crate::denoise::reserve_seconds(px, DenoiseAux::Prefiltered);
    assert!((reserve - (0.1 + 3.2e-5 * px as f64)).abs() < 1e-12);
    let raw = crate::denoise::reserve_seconds(px, DenoiseAux::Raw);
    assert!((raw - (0.1 + 7e-6 * px as f64)).abs() < 1e-12);
    let raw_rule =
        PassRule::new(&RenderSettings { time_limit: Some(10.0), denoise: true, denoise_aux: DenoiseAux::Raw, ..Default::default() });
    let at_raw = (10.0 - raw) / 2.0;
    assert!(raw_rule.time_allows(at_raw, 1, px) && !raw_rule.time_allows(at_raw + 0.01, 1, px), "raw features hold back less");
    let denoised = PassRule::new(&RenderSettings { time_limit: Some(10.0), denoise: true, ..Default::default() });
    let at = (10.0 - reserve) / 2.0;
    assert!(denoised.time_allows(at, 1, px) && !denoised.time_allows(at + 0.01, 1, px));
    assert!(plain.time_allows(at + 0.01, 1, px), "without --denoise nothing is held back");
    assert!(PassRule::new(&RenderSettings::default()).time_allows(1e9, 5, px), "no limit, no stop");

    for (method, denoise) in [(Method::Path, false), (Method::Path, true), (Method::Hemicache, false), (Method::Hemicache, true)] {
        for limit in [3.0, 10.0, 40.0] {
            let rule = PassRule::new(&RenderSettings { method, time_limit: Some(limit), denoise, ..Default::default() });
            let held = if denoise { reserve } else { 0.0 };
            // Seconds per spp of the whole frame, and a fixed cost per pass.
            for (per_spp, fixed) in [(0.01, 0.0), (0.156, 0.0), (0.156, 0.2), (0.4, 0.05), (2.0, 0.0), (9.0, 0.0)] {
                let cost = |k: u32| fixed + per_spp * rule.pass_spp(k) as f64;
                let (mut elapsed, mut passes) = (cost(0), 1u32);
                let warning = rule.below_minimum(elapsed, px);
                while rule.time_allows(elapsed, passes, px) {
                    elapsed += cost(passes);
                    passes += 1;
                }
                let end = elapsed + held;
                let case = format!("{method:?} denoise {denoise} limit {limit} ({per_spp}, {fixed}): {passes} passes end at {end}");
                match warning {
                    None => assert!(end <= limit + 1e-9, "{case}"),
                    Some(w) => {
                        assert_eq!(passes, 1, "{case}");
                        assert!(end > limit, "{case}");
                        assert!(w.contains(&format!("time_limit {limit} s")) && w.contains(&format!("{end:.2} s")), "{case}: {w}");
                    }
                }
                if fixed == 0.0 && passes > 1 {
                    // The prediction is exact without a fixed cost: the next pass would not fit.
                    assert!(end + cost(passes) > limit - 1e-9, "{case}: one more pass would have fit");
                }
            }
        }
    }
}

/// A time-limited frame's passes ramp 1, 1, 2, 4, … up to the settings' spp; any other frame's
/// passes are all full and weigh exactly 1; the rule and the pass settings agree.
#[test]
fn a_time_limited_frame_ramps_its_samples_and_no_other_frame_changes() {
    let ramp = |full, n| (0..n).map(|k| schedule::ramp_spp(full, true, k)).collect::<Vec<_>>();
    assert_eq!(ramp(64, 10), [1, 1, 2, 4, 8, 16, 32, 64, 64, 64]);
    assert_eq!(ramp(8, 6), [1, 1, 2, 4, 8, 8]);
    assert_eq!(ramp(1, 3), [1, 1, 1]);
    assert_eq!(ramp(10, 6), [1, 1, 2, 4, 8, 10]);
    for full in [1, 8, 10, 64, crate::settings::limits::MAX_SPP] {
        let mut sum = 0u64;
        for k in 0..80 {
            assert_eq!(schedule::spp_before(full, true, k), sum, "full {full} pass {k}");
            assert_eq!(schedule::spp_before(full, false, k), k as u64 * full as u64);
            assert_eq!(schedule::pass_weight(full, false, k), 1.0);
            sum += schedule::ramp_spp(full, true, k) as u64;
        }
        let last = MAX_PASSES;
        let tail = (last as u64 - 80) * full as u64;
        assert_eq!(schedule::spp_before(full, true, last), sum + tail, "the ramp has ended by pass 80");
    }
    let limited = RenderSettings { method: Method::Hemicache, time_limit: Some(3.0), ..Default::default() };
    let rule = PassRule::new(&limited);
    for k in 0..12 {
        let s = pass_settings(&limited, k);
        assert_eq!(s.spp(), rule.pass_spp(k));
        assert_eq!(s.spp(), schedule::pass_spp(&limited, k));
        assert_eq!(rule.pass_weight(k), s.spp() as f64 / 8.0);
        assert_eq!(s.seed, pass_seed(limited.seed, k));
    }
    for plain in [RenderSettings::default(), RenderSettings { spp: Some(10), passes: Some(4), ..Default::default() }] {
        let rule = PassRule::new(&plain);
        for k in 0..6 {
            assert_eq!(pass_settings(&plain, k).spp, plain.spp, "untouched without a time limit");
            assert_eq!(rule.pass_weight(k), 1.0);
        }
    }
}

/// Deterministic uniform in [0, 1) from a key (no RNG crate in the render crate's tests).
fn unit(key: u64) -> f64 {
    (mix64(key) >> 11) as f64 / (1u64 << 53) as f64
}

/// Passes of 1, 1, 2, 4 and 8 samples (σ² = 1/3 per sample, μ = 1): weighted by samples, the
/// mean's squared error is what a 16-sample mean has, the variance term estimates it, and the
/// bias term still finds a constant bias b of the probes' differences (D̄² − s²/n ≈ b²).
#[test]
fn weighted_passes_give_the_sample_weighted_mean_an_honest_variance_and_bias() {
    let rect = Rect { x: 0, y: 0, w: 200, h: 100 };
    let n = rect.area();
    let names: Vec<&str> = ["R", "G", "B"].into_iter().chain(BIAS_CHANNELS).collect();
    let mut weighted = PassAccumulator::new(rect, &names);
    let mut equal = PassAccumulator::new(rect, &names);
    let spps = [1u32, 1, 2, 4, 8];
    let b = 0.1;
    for (k, &spp) in spps.iter().enumerate() {
        let mut f = Film::new(rect, &names);
        let mean_of = |i: usize, c: usize| {
            let sum: f64 = (0..spp).map(|s| 2.0 * unit(((k as u64) << 40) ^ ((c as u64) << 32) ^ ((s as u64) << 24) ^ i as u64)).sum();
            sum / spp as f64
        };
        for i in 0..n {
            for c in 0..3 {
                f.channels[c].data[i] = mean_of(i, c) as f32;
                // D: the bias b plus zero-mean noise of the same per-sample variance.
                f.channels[3 + c].data[i] = (b + mean_of(i, 3 + c) - 1.0) as f32;
            }
            f.channels[6].data[i] = 1.0;
        }
        weighted.add_weighted(&f, spp as f64 / 8.0);
        equal.add(&f);
    }
    let sq_err =
        |acc: &PassAccumulator| (0..n).map(|i| (0..3).map(|c| (acc.mean[c][i] - 1.0).powi(2)).sum::<f64>()).sum::<f64>() / (3 * n) as f64;
    let truth = (1.0 / 3.0) / 16.0;
    let (w_err, e_err) = (sq_err(&weighted), sq_err(&equal));
    assert!((w_err / truth - 1.0).abs() < 0.05, "the weighted mean's error {w_err} vs σ²/16 = {truth}");
    assert!(w_err < 0.6 * e_err, "weighting by samples must beat the plain mean of passes: {w_err} vs {e_err}");
    let estimated: f64 = (0..n).map(|i| (0..3).map(|c| weighted.var_of_mean(c, i)).sum::<f64>()).sum::<f64>() / (3 * n) as f64;
    assert!((estimated / w_err - 1.0).abs() < 0.05, "estimated variance of the mean {estimated} vs its error {w_err}");
    let bias = weighted.estimated_bias().unwrap();
    // Normalised by each pixel's own (noisy) mean, as the estimate is.
    let expected = (0..n).map(|i| (0..3).map(|c| b * b / (weighted.mean[c][i].powi(2) + 0.01)).sum::<f64>()).sum::<f64>() / (3 * n) as f64;
    assert!((bias / expected - 1.0).abs() < 0.05, "bias term {bias} vs mean of b²/(mean² + 0.01) = {expected}");
    // The textbook weighted formulas at one pixel: Σwx/W and Σw(x − x̄)²/(n − 1)/W.
    let w: Vec<f64> = spps.iter().map(|&s| s as f64 / 8.0).collect();
    let xs: Vec<f64> = (0..spps.len())
        .map(|k| {
            let sum: f64 = (0..spps[k]).map(|s| 2.0 * unit(((k as u64) << 40) ^ ((s as u64) << 24) ^ 7)).sum();
            (sum / spps[k] as f64) as f32 as f64
        })
        .collect();
    let big_w: f64 = w.iter().sum();
    let mean = w.iter().zip(&xs).map(|(w, x)| w * x).sum::<f64>() / big_w;
    let m2: f64 = w.iter().zip(&xs).map(|(w, x)| w * (x - mean).powi(2)).sum();
    assert!((weighted.mean[0][7] - mean).abs() < 1e-12);
    assert!((weighted.var_of_mean(0, 7) - m2 / 4.0 / big_w).abs() < 1e-12);
}

#[test]
fn settings_and_rule_agree_on_progressive() {
    for s in [
        RenderSettings::default(),
        RenderSettings { passes: Some(1), ..Default::default() },
        RenderSettings { passes: Some(2), ..Default::default() },
        RenderSettings { passes: Some(1), target_error: Some(0.1), ..Default::default() },
        RenderSettings { time_limit: Some(1.0), ..Default::default() },
    ] {
        assert_eq!(s.progressive(), PassRule::new(&s).progressive(), "{s:?}");
    }
}
