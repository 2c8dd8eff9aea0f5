use super::*;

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
    let rule = PassRule { max_passes: 100, target_error: Some(expected * 0.5), adaptive: true, time_limit: None, denoise: false };
    assert!(rule.bias_floor_reached(acc.estimated_bias(), 4));
    assert!(rule.next_pass(&acc, 2, 1, 16, 4, 0.0).is_none(), "a target below the bias is out of reach");
    assert!(!rule.bias_floor_reached(acc.estimated_bias(), 3), "not trusted before ADAPTIVE_MIN_PASSES");
    let reachable = PassRule { target_error: Some(expected * 2.0), ..rule };
    assert!(reachable.next_pass(&acc, 2, 1, 16, 4, 0.0).is_none(), "the estimate is below this target: done");
}

/// `time_limit` with and without `denoise`: a pass starts only if, at the mean duration of
/// the passes so far, it ends by the limit less the denoise reserve; so with passes of
/// equal length the frame (passes, then the denoise) ends within the limit unless pass 0
/// alone overruns it.
#[test]
fn a_time_limit_holds_back_the_next_pass_and_the_denoise_step() {
    let plain = PassRule::new(&RenderSettings { time_limit: Some(10.0), ..Default::default() });
    assert!(plain.time_allows(99.0, 0, 1), "pass 0 always renders");
    assert!(plain.time_allows(5.0, 1, 1) && !plain.time_allows(5.1, 1, 1));
    assert!(plain.time_allows(9.0, 9, 1) && !plain.time_allows(9.01, 9, 1));
    let px = 256 * 256;
    let reserve = crate::denoise::reserve_seconds(px);
    assert!((reserve - (0.1 + 3.2e-5 * px as f64)).abs() < 1e-12);
    let denoised = PassRule::new(&RenderSettings { time_limit: Some(10.0), denoise: true, ..Default::default() });
    let at = (10.0 - reserve) / 2.0;
    assert!(denoised.time_allows(at, 1, px) && !denoised.time_allows(at + 0.01, 1, px));
    assert!(plain.time_allows(at + 0.01, 1, px), "without --denoise nothing is held back");
    assert!(PassRule::new(&RenderSettings::default()).time_allows(1e9, 5, px), "no limit, no stop");
    for (rule, held) in [(plain, 0.0), (denoised, reserve)] {
        for d in [0.05, 0.3, 1.7, 2.9, 7.0] {
            let mut passes = 1u32;
            while rule.time_allows(passes as f64 * d, passes, px) {
                passes += 1;
            }
            let end = passes as f64 * d + held;
            assert!(end <= 10.0 + 1e-9 || passes == 1, "pass length {d}: {passes} passes end at {end}");
            assert!(end + d > 10.0 - 1e-9, "pass length {d}: one more pass would have fit ({passes} passes, end {end})");
        }
    }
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
