//! Goal 3 (issue 20): the hemicache is consistent — the mean of N independent passes converges
//! to the image path tracing converges to, not to something nearby.
//!
//! Self-consistent, so it runs at a size no shipped reference resolves (the references' own
//! noise at 256² is larger than what N passes reach at 48²): the mean of N hemicache passes is
//! compared with a long path-traced mean of the same scene at the same size. For independent
//! estimates, E[relMSE(H_N, P)] ≈ var(H_N) + var(P) + bias², each variance estimated by the
//! passes themselves (`estimated_relmse` less its bias-probe term for the hemicache; the path
//! tracer's is variance only). The bound is twice the variances: an estimator whose bias² is
//! as large as the noise left fails it, which the depth-truncated path tracer below shows.
//!
//! Where it does not hold (the paper's reuse on the mirror and the thin wall, whose cache bias
//! stays above the noise) the measured values are in docs/bench/consistency.md
//! (`hemifarm bench --only-consistency`), and the unbiased control-variate reuse is tested there instead.

mod common;
use common::*;
use hemifarm_render::consistency;
use hemifarm_render::settings::Reuse;
use hemifarm_render::{FrameOptions, Method, RenderSettings};

const SIZE: u32 = 48;

/// (relMSE of the candidate's N-pass mean against the path mean, the bound 2 × (var + var)).
fn against_path_mean(name: &str, candidate: &RenderSettings) -> (f64, f64) {
    let scene = load(name);
    let opts = FrameOptions { threads: 0, tile_size: 16, reverse_order: false };
    let sized = |s: &RenderSettings| RenderSettings { width: Some(SIZE), height: Some(SIZE), seed: 7, ..s.clone() };
    // The path mean: 4 passes of 256 spp, a seed apart from the candidate's.
    let path = consistency::path_mean(&scene, &sized(&RenderSettings::default()), 256, &opts).unwrap();
    let c = consistency::against(&scene, &sized(candidate), &path, &opts).unwrap();
    let (e, bound) = (c.relmse, c.bound());
    let what = if candidate.method == Method::Path {
        format!("path, max depth {}", candidate.max_depth)
    } else {
        format!("{:?} reuse", candidate.reuse)
    };
    eprintln!(
        "{name:10} {what}: relMSE vs path mean {e:.6}, var(N-pass mean) {:.6}, var(path mean) {:.6}, bound {bound:.6}",
        c.var_candidate, c.var_path
    );
    (e, bound)
}

fn hemicache(reuse: Reuse, passes: u32) -> RenderSettings {
    RenderSettings { method: Method::Hemicache, reuse, passes: Some(passes), ..Default::default() }
}

fn assert_consistent(name: &str, s: &RenderSettings) {
    let (e, bound) = against_path_mean(name, s);
    assert!(e <= bound, "{name}: the {:?} hemicache's 16-pass mean is {e:.6} from the path mean, over the noise bound {bound:.6}", s.reuse);
}

#[test]
fn the_paper_reuse_converges_to_the_path_mean_on_the_room_and_the_cornell_box() {
    assert_consistent("room", &hemicache(Reuse::Paper, 16));
    assert_consistent("cornell", &hemicache(Reuse::Paper, 16));
}

#[test]
fn the_control_variate_reuse_converges_on_the_mirror_and_the_thin_wall() {
    assert_consistent("mirror", &hemicache(Reuse::Control, 16));
    assert_consistent("thin_wall", &hemicache(Reuse::Control, 16));
}

#[test]
fn a_biased_estimator_fails_the_bound() {
    // One bounce fewer than the scene needs: path tracing that stops after the first bounce
    // misses the room's indirect light, a bias far above the noise of 16 passes.
    let truncated = RenderSettings { method: Method::Path, spp: Some(16), max_depth: 2, passes: Some(16), ..Default::default() };
    let (e, bound) = against_path_mean("room", &truncated);
    assert!(e > 4.0 * bound, "depth-2 path tracing is {e:.6} from the path mean, within 4 × the bound {bound:.6}: the bound has no teeth");
}
