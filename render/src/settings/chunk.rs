//! Validation of `temporal_chunk`, the hemicache carried across frames
//! (`crate::integrator::hemicache::temporal`).

use super::limits::MAX_TEMPORAL_CHUNK;
use super::{RenderSettings, Reuse};

/// Refuses `temporal_chunk` out of range, or with what it cannot carry: deferred refinement's
/// points are the tile's own (`refine_every`), `reuse control` and `reuse restir` are unbiased by their own rules (and carry nothing), and a
/// progressive frame's passes pick their tiles per frame.
pub(super) fn check(settings: &RenderSettings) -> Result<(), String> {
    let k = settings.temporal_chunk;
    if !(1..=MAX_TEMPORAL_CHUNK).contains(&k) {
        return Err(format!("temporal_chunk {k} must be within 1..={MAX_TEMPORAL_CHUNK}"));
    }
    if k > 1 {
        if settings.refine_every > 0 {
            return Err(format!("temporal_chunk {k} needs refine_every 0 (refined points belong to one frame's tile)"));
        }
        if settings.reuse != Reuse::Paper {
            let reuse = format!("{:?}", settings.reuse).to_lowercase();
            return Err(format!("temporal_chunk {k} needs reuse paper (reuse {reuse} keeps no cache across pixels to carry)"));
        }
        if settings.progressive() {
            return Err(format!("temporal_chunk {k} needs a single pass (no passes, target_error or time_limit)"));
        }
    }
    Ok(())
}
