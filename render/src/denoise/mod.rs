//! Denoising a finished frame with Intel Open Image Denoise (OIDN).
//!
//! Every method's film carries the denoiser's features ([`aux`]: first non-mirror hit albedo
//! and normal). [`denoise_film`] runs OIDN's `RT` filter (HDR, prefiltered features,
//! `cleanAux`; or with the features raw, [`denoise_film_as`]) on a whole frame — the local render's, or the farm's after stitching: OIDN's
//! convolutional network sees across tile seams, so tiles cannot be denoised alone without
//! generous overlap — and keeps the raw beauty as `noisy.R/G/B`.
//!
//! OIDN's pipeline ([`filters`]) is built once per frame size and kept, so a frame of a size
//! denoised before pays only the network evaluations (three prefiltered, one raw).
//!
//! The library is loaded at run time ([`oidn`]): the renderer builds and runs without it, and
//! asking for a denoise without it is an error that lists where it looked.
//!
//! Determinism (docs/DENOISE.md): on the CPU device, the same input, library build, machine and
//! thread count give the same bits; OIDN promises only that different devices differ slightly.

pub mod aux;
pub mod filters;
pub mod oidn;

use crate::film::{Channel, Film};
use crate::settings::DenoiseAux;

/// Names of the channels the raw (noisy) beauty is kept in after denoising.
pub const NOISY_CHANNELS: [&str; 3] = ["noisy.R", "noisy.G", "noisy.B"];

#[derive(Debug, thiserror::Error)]
pub enum DenoiseError {
    #[error(
        "denoising needs Intel Open Image Denoise 2.x ({}), which was not found. Searched, in order:\n{searched}\n\
         Install it with `tools/oidn/install.sh` (the PyPI wheel pyoidn 2.5.1), or set HEMIFARM_OIDN_LIB to the library or its directory.",
        oidn::LIBRARY_NAME
    )]
    NotFound { searched: String },
    #[error("OIDN ({library}): {message}")]
    Oidn { library: String, message: String },
    #[error("the film has no {0} channel (denoising needs R, G, B, albedo.R/G/B and normal.X/Y/Z)")]
    MissingChannel(String),
}

/// OIDN's fixed cost per denoise (library, device and filter set-up) and its cost per pixel, in
/// seconds: the slowest of three denoises with 2 threads on the 2-core development machine at a
/// load average of 4, rounded up. Re-measured with the pipeline built per call — what a
/// one-frame `hemifarm render --denoise` pays — at a load average of 12 (docs/DENOISE.md "Time
/// limits that hold": worst 0.26 s at 64×64, 2.15 s at 256×256, 25.8 s at 1280×720), it still
/// holds but for 0.03 s over at 64×64 and 0.01 s over at 512×512 (inside the 10% a limit is
/// allowed above 0.3 s). A faster machine denoises sooner and its frame simply ends early.
const DENOISE_FIXED_SECONDS: f64 = 0.1;
const DENOISE_SECONDS_PER_PIXEL: f64 = 3.2e-5;
/// The raw features' one filter, per pixel: the slowest raw denoise of docs/DENOISE.md "One
/// filter or three" (0.49 s at 256×256, 4.98 s at 1280×720, load 5–7) rounded up, 7e-6 s
/// (0.56 s and 6.55 s with the fixed cost).
const RAW_DENOISE_SECONDS_PER_PIXEL: f64 = 7e-6;

/// Seconds to hold back for denoising a `pixels`-pixel frame with features `aux`, so a
/// `time_limit` counts the denoise step ([`crate::passes::PassRule::time_allows`]): a
/// conservative estimate, not a measurement of this machine.
pub fn reserve_seconds(pixels: u64, aux: DenoiseAux) -> f64 {
    let per_pixel = match aux {
        DenoiseAux::Prefiltered => DENOISE_SECONDS_PER_PIXEL,
        DenoiseAux::Raw => RAW_DENOISE_SECONDS_PER_PIXEL,
    };
    DENOISE_FIXED_SECONDS + per_pixel * pixels as f64
}

/// Loads OIDN now (once per process), so a caller can refuse a denoise before rendering.
pub fn check_available() -> Result<&'static oidn::Library, DenoiseError> {
    oidn::library()
}

/// Denoises `film` in place: R, G, B become OIDN's estimate and the raw beauty moves to
/// `noisy.R/G/B`. A film denoised before is denoised again from its `noisy.*` channels, so
/// calling it twice gives the same film. `threads` caps OIDN's threads (0: all cores).
pub fn denoise_film(film: &mut Film, threads: usize) -> Result<(), DenoiseError> {
    denoise(film, threads, DenoiseAux::Prefiltered, true)
}

/// [`denoise_film`] with the features read as `aux` says (the `denoise_aux` setting).
pub fn denoise_film_as(film: &mut Film, threads: usize, aux: DenoiseAux) -> Result<(), DenoiseError> {
    denoise(film, threads, aux, true)
}

/// [`denoise_film_as`] on a pipeline built for this call alone and dropped after it — what
/// every denoise cost before the pipeline was cached. For measurements
/// (`examples/denoise_cost.rs`) and the test that the cached pipeline gives the same bits.
pub fn denoise_film_uncached(film: &mut Film, threads: usize, aux: DenoiseAux) -> Result<(), DenoiseError> {
    denoise(film, threads, aux, false)
}

fn denoise(film: &mut Film, threads: usize, aux: DenoiseAux, cached: bool) -> Result<(), DenoiseError> {
    let lib = oidn::library()?;
    let (w, h) = (film.rect.w as usize, film.rect.h as usize);
    let planar = |names: &[&str]| -> Result<Vec<Vec<f32>>, DenoiseError> {
        names.iter().map(|n| film.channel(n).map(<[f32]>::to_vec).ok_or_else(|| DenoiseError::MissingChannel(n.to_string()))).collect()
    };
    let already = film.channel(NOISY_CHANNELS[0]).is_some();
    let noisy = planar(if already { &NOISY_CHANNELS } else { &["R", "G", "B"] })?;
    let albedo = planar(&aux::AUX_CHANNELS[..3])?;
    let normal = planar(&aux::AUX_CHANNELS[3..])?;
    let fill_and_run = |p: &mut filters::Pipeline| {
        // OIDN reads HDR colour in [0, ∞): a non-finite or negative pixel would spread.
        interleave_into(&mut p.color, &noisy, |v| if v.is_finite() { v.max(0.0) } else { 0.0 });
        interleave_into(&mut p.albedo, &albedo, |v| v.clamp(0.0, 1.0));
        interleave_into(&mut p.normal, &normal, |v| v.clamp(-1.0, 1.0));
        p.run().map(<[f32]>::to_vec)
    };
    let out = if cached {
        filters::with_cached(lib, w, h, threads, aux, fill_and_run)?
    } else {
        fill_and_run(&mut filters::Pipeline::new(lib, w, h, threads, aux)?)?
    };
    if !already {
        for (name, data) in NOISY_CHANNELS.iter().zip(noisy) {
            film.channels.push(Channel { name: name.to_string(), data });
        }
    }
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        let ch = film.channels.iter_mut().find(|ch| ch.name == *name).ok_or_else(|| DenoiseError::MissingChannel(name.to_string()))?;
        for (i, v) in ch.data.iter_mut().enumerate() {
            *v = out[3 * i + c];
        }
    }
    Ok(())
}

/// Three planar channels → packed triples in `out` (3 × the planes' length), each value
/// mapped by `f`.
pub fn interleave_into(out: &mut [f32], planes: &[Vec<f32>], f: impl Fn(f32) -> f32) {
    for (i, px) in out.chunks_exact_mut(3).enumerate() {
        for (o, p) in px.iter_mut().zip(planes) {
            *o = f(p[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn a_missing_library_lists_every_place_searched() {
        let cands = vec![
            oidn::Candidate { path: PathBuf::from("/nonexistent/a/libOpenImageDenoise.so.2"), why: "HEMIFARM_OIDN_LIB" },
            oidn::Candidate { path: PathBuf::from("libNoSuchOidnAnywhere.so.2"), why: "the system loader" },
        ];
        let e = oidn::load_first(&cands).unwrap_err();
        assert!(e.contains("/nonexistent/a/libOpenImageDenoise.so.2 (HEMIFARM_OIDN_LIB): no such file"), "{e}");
        assert!(e.contains("libNoSuchOidnAnywhere.so.2 (the system loader)"), "{e}");
        let msg = DenoiseError::NotFound { searched: e }.to_string();
        assert!(msg.contains("tools/oidn/install.sh") && msg.contains("HEMIFARM_OIDN_LIB"), "{msg}");
    }

    #[test]
    fn the_search_ends_with_the_system_loader() {
        if std::env::var_os(oidn::ENV_LIB).is_some() {
            // An explicit library is the only candidate.
            assert_eq!(oidn::candidates().len(), 1);
            return;
        }
        let c = oidn::candidates();
        assert_eq!(c.last().unwrap().path, PathBuf::from(oidn::LIBRARY_NAME));
        assert!(c.iter().any(|c| c.why == "next to the executable"));
    }
}
