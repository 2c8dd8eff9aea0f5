//! Denoising in the farm: a job whose settings ask for `denoise` is denoised on the coordinator,
//! once, after its tiles are stitched — OIDN's network sees across tile seams, so it needs the
//! whole frame — with the same function and the same channel layout as
//! `hemifarm render --denoise` (R, G, B denoised; the raw beauty in `noisy.R/G/B`), so the
//! farm's EXR is bit-identical to the local one.
//!
//! Submission asks [`check_available`] first: a coordinator without the OIDN runtime refuses a
//! `denoise` job with a 422 saying how to install it, rather than rendering it and failing at
//! the end.

use hemifarm_render::RenderSettings;
use hemifarm_render::denoise::{self, DenoiseError};
use hemifarm_render::film::Film;

/// OIDN's thread count on the coordinator: 0 lets OIDN use every core, like the default of
/// `hemifarm render --threads`. The bits do not depend on it: OIDN's CPU device gives the
/// same output for 1, 2 and 4 threads (tested in `render/tests/denoise.rs`, measured in
/// docs/DENOISE.md), so the farm matches a local render whatever `--threads` that used.
pub const DENOISE_THREADS: usize = 0;

/// The refusal a `denoise` submission gets when this coordinator cannot denoise, or None.
/// The library is loaded once per process, so this costs nothing after the first call.
pub fn check_available(settings: &RenderSettings) -> Option<String> {
    if !settings.denoise {
        return None;
    }
    denoise::check_available().err().map(|e| {
        format!("settings: denoise: this coordinator cannot denoise (install OIDN where `hemifarm serve` runs, then restart it): {e}")
    })
}

/// The last step before a stitched frame is written: denoise it when `settings` ask for it.
/// A failure fails the job with OIDN's error (the stitcher's `StitchError::Denoise`).
pub fn finish_film(film: &mut Film, settings: &RenderSettings) -> Result<(), DenoiseError> {
    if !settings.denoise {
        return Ok(());
    }
    let t = std::time::Instant::now();
    denoise::denoise_film_as(film, DENOISE_THREADS, settings.denoise_aux)?;
    if let Ok(lib) = denoise::check_available() {
        // The library and its version decide the last bits (docs/DENOISE.md): keep them in the log.
        let version = lib.version().map(|v| v.to_string()).unwrap_or_else(|e| e.to_string());
        tracing::info!(library = %lib.path.display(), version = %version, seconds = t.elapsed().as_secs_f64(), "denoised");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemifarm_render::Rect;

    #[test]
    fn a_film_without_denoise_is_left_alone() {
        let mut f = Film::new(Rect { x: 0, y: 0, w: 4, h: 4 }, &["R", "G", "B"]);
        f.channels[0].data[3] = 2.5;
        let before = f.clone();
        finish_film(&mut f, &RenderSettings::default()).unwrap();
        assert_eq!(f, before);
        assert_eq!(check_available(&RenderSettings::default()), None);
    }

    #[test]
    fn a_denoise_failure_is_a_stitch_error_naming_the_problem() {
        // Fails on the missing features whether or not OIDN is installed: without OIDN with
        // the search list, with it with the missing channel.
        let mut f = Film::new(Rect { x: 0, y: 0, w: 4, h: 4 }, &["R", "G", "B"]);
        let s = RenderSettings { denoise: true, ..RenderSettings::default() };
        let e = crate::stitch::StitchError::from(finish_film(&mut f, &s).unwrap_err()).to_string();
        assert!(e.starts_with("denoise: "), "{e}");
        assert!(e.contains("albedo.R") || e.contains("tools/oidn/install.sh"), "{e}");
    }
}
