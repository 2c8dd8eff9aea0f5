//! `--reuse restir` (issue 20): spatial resampling of neighbouring pixels' bounces with pairwise
//! MIS. It must be deterministic per tile (a farm's stitched tiles are the local render), leave
//! the other reuse rules selectable, and be unbiased: the mean of many passes converges to our
//! own converged path tracer, closely enough that the paper's biased rule fails the same bound.

mod common;
use common::*;
use hemifarm_render::settings::Reuse;
use hemifarm_render::{Method, Rect, RenderSettings, render_tile, render_tile_pass};

fn restir(w: u32, h: u32) -> RenderSettings {
    RenderSettings { width: Some(w), height: Some(h), method: Method::Hemicache, reuse: Reuse::Restir, ..Default::default() }
}

/// A tile depends only on (scene, settings, tile, pass); passes rendered tile by tile on each
/// pass's own grid, as the farm's waves render them, accumulate to `render_frame`'s film; the
/// setting reaches the renderer and travels in JSON.
#[test]
fn restir_reuse_is_deterministic_per_tile_and_stitches_to_the_local_render() {
    let scene = load("room");
    let s = RenderSettings { spp: Some(2), ..restir(48, 40) };
    let rect = Rect { x: 16, y: 16, w: 16, h: 16 };
    assert_eq!(render_tile(&scene, &s, rect).film, render_tile(&scene, &s, rect).film);
    assert_eq!(render_tile_pass(&scene, &s, rect, 0).film, render_tile(&scene, &s, rect).film);
    for other in [Reuse::Paper, Reuse::Control] {
        let o = RenderSettings { reuse: other, ..s.clone() };
        assert_ne!(render_tile(&scene, &o, rect).film, render_tile(&scene, &s, rect).film, "{other:?}");
    }
    let (a, _) = three_passes_stitched(&scene, &s);
    assert_eq!(a.estimated_bias, None);
    // Reuse happened: most samples had neighbour domains, and the reuse rays were traced.
    assert!(a.stats.supercells_from_cache * 8 > a.stats.supercells_total, "{:?}", a.stats);

    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains(r#""reuse":"restir""#), "{json}");
    assert_eq!(serde_json::from_str::<RenderSettings>(&json).unwrap(), s);
    let clip = RenderSettings { light_removal: hemifarm_render::settings::LightRemoval::Clip, ..s.clone() };
    assert!(clip.validate().unwrap_err().contains("reuse restir"));
}

/// Unbiased: on the thin walls (light through a doorway, walls seen from both sides) and the
/// wall mirror, where the paper's rule is known biased, the mean luminance of 16 restir passes
/// of 16 spp at 64×64 matches our own path tracer's (same scene reading, so no floor to allow
/// for) within four combined standard errors. The paper's rule (12 passes of 4 spp; measured
/// thin_wall 0.980 of the path tracer) must be farther off than that bound on at least one of
/// them: a bias of its size cannot pass.
#[test]
fn the_mean_of_restir_passes_matches_the_path_tracer() {
    let mut report = Vec::new();
    let mut paper_missed = false;
    for name in ["thin_wall", "mirror"] {
        let s = RenderSettings { spp: Some(16), ..restir(64, 64) };
        let path = RenderSettings { method: Method::Path, reuse: Reuse::Paper, spp: Some(64), ..s.clone() };
        let (target, target_se, _) = pass_means(name, &path, 8);
        let (lum, se, _) = pass_means(name, &s, 16);
        let paper = RenderSettings { reuse: Reuse::Paper, spp: Some(4), ..s.clone() };
        let (paper, paper_se, _) = pass_means(name, &paper, 12);
        let bound = |se: f64| 4.0 * (se * se + target_se * target_se).sqrt();
        report.push(format!(
            "{name}: path {target:.5} ± {target_se:.5}; restir {:.4} ± {:.4}, paper {:.4} ± {:.4} (of path)",
            lum / target,
            se / target,
            paper / target,
            paper_se / target
        ));
        assert!((lum - target).abs() <= bound(se), "{}", report.join("\n"));
        paper_missed |= (paper - target).abs() > bound(se);
    }
    eprintln!("{}", report.join("\n"));
    assert!(paper_missed, "the bound is too loose to catch the paper's bias:\n{}", report.join("\n"));
}
