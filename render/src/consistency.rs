//! Issue 20's goal 3, consistency: the mean of N passes of a method against a long path-traced
//! mean of the same scene at the same size. For independent estimates,
//! E[relMSE(H_N, P)] ≈ var(H_N) + var(P) + bias², each variance estimated by the passes
//! themselves (`estimated_relmse`, less its bias-probe term for the hemicache; the path
//! tracer's is variance only), so relMSE ≤ 2 × (var + var) holds for a consistent method and
//! fails one whose bias² is as large as the noise left. One definition for the test
//! (`render/tests/consistency.rs`) and the bench (`hemifarm bench --only-consistency`).

use crate::image_metrics::compare;
use crate::render::{FrameOptions, RenderError, render_frame};
use crate::scene::Scene;
use crate::settings::{Method, RenderSettings};

/// The path mean's seed: a seed apart from any candidate's, so the two share no samples.
pub const PATH_SEED: u64 = 1_000_003;

/// The path mean's passes.
pub const PATH_PASSES: u32 = 4;

/// One candidate against the path mean.
#[derive(Clone, Copy, Debug)]
pub struct Consistency {
    /// relMSE of the candidate's N-pass mean against the path mean.
    pub relmse: f64,
    /// The candidate's own estimate of its mean's variance (bias-probe term removed).
    pub var_candidate: f64,
    /// The path mean's variance estimate.
    pub var_path: f64,
}

impl Consistency {
    /// The bound a consistent method stays under: 2 × (var(H_N) + var(P)).
    pub fn bound(&self) -> f64 {
        2.0 * (self.var_candidate + self.var_path)
    }
}

/// The path mean of `scene` at `base`'s size: [`PATH_PASSES`] passes of `path_spp`.
pub fn path_mean(scene: &Scene, base: &RenderSettings, path_spp: u32, opts: &FrameOptions) -> Result<crate::Frame, RenderError> {
    let p = RenderSettings { method: Method::Path, spp: Some(path_spp), passes: Some(PATH_PASSES), seed: PATH_SEED, ..base.clone() };
    render_frame(scene, &p, opts, &|_, _| {})
}

/// `candidate` (its size, seed and passes as given) against `path`, a [`path_mean`] of the
/// same scene and size.
pub fn against(scene: &Scene, candidate: &RenderSettings, path: &crate::Frame, opts: &FrameOptions) -> Result<Consistency, RenderError> {
    let h = render_frame(scene, candidate, opts, &|_, _| {})?;
    Ok(Consistency {
        relmse: compare(&h.film, &path.film).expect("the same size").relmse,
        var_candidate: h.estimated_relmse.unwrap_or(f64::NAN) - h.estimated_bias.unwrap_or(0.0),
        var_path: path.estimated_relmse.unwrap_or(f64::NAN),
    })
}
