//! OIDN's final-frame pipeline as committed filters, built once per frame size, thread count
//! and [`DenoiseAux`] and kept for the life of the process.
//!
//! The prefiltered pipeline (OIDN's API manual, "Denoising with prefiltered auxiliary
//! features", its advice for noisy features): the albedo and the normal are each denoised by
//! their own `RT` filter, then the HDR beauty by an `RT` filter with the cleaned features and
//! `cleanAux`. The raw one is the beauty filter alone, given the features as rendered (no
//! `cleanAux`): one network evaluation instead of three. Building it — a CPU device (its TBB
//! arena), three filters, each commit building its network, reordering its weights and
//! allocating scratch memory — costs on top of the three network evaluations; an animation, a
//! bench sweep or a farm coordinator denoises many frames of one size, so [`with_cached`] keeps
//! the last pipeline and its shared image buffers and only copies the next frame in.
//!
//! Bits: executing a committed filter again on new image contents is what OIDN's shared
//! images are for; the tests (`render/tests/denoise.rs`) check that the cached pipeline gives
//! the same bits as a fresh one, size after size.

// Binding shared images hands OIDN raw pointers into this module's buffers (see `oidn.rs` for
// why unsafe code is allowed in the denoiser alone).
#![allow(unsafe_code)]

use super::DenoiseError;
use super::oidn::{Device, Filter, Library};
use crate::settings::DenoiseAux;
use std::sync::Mutex;

/// One pipeline: its filters (declared first, so dropped before the device), the device, and
/// the packed float-triple images the filters were bound to. The buffers are never resized,
/// so their heap storage — what OIDN holds pointers to — stays put while the struct moves.
pub struct Pipeline {
    /// The albedo's and the normal's own filters (prefiltered features only).
    prefilters: Option<(Filter, Filter)>,
    beauty_filter: Filter,
    _device: Device,
    /// Inputs, written by the caller before [`Pipeline::run`].
    pub color: Vec<f32>,
    pub albedo: Vec<f32>,
    pub normal: Vec<f32>,
    albedo_clean: Vec<f32>,
    normal_clean: Vec<f32>,
    output: Vec<f32>,
    key: Key,
}

// SAFETY: the handles and buffers are owned by the pipeline alone; OIDN objects may be used
// from any thread as long as calls on one object are not concurrent, which `CACHE`'s mutex and
// `&mut self` on `run` ensure.
unsafe impl Send for Pipeline {}

/// What a pipeline was built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Key {
    w: usize,
    h: usize,
    threads: usize,
    aux: DenoiseAux,
}

impl Pipeline {
    /// A new device and its committed filters for `w`×`h` frames (three with prefiltered
    /// features, one with raw); `threads` caps OIDN's threads (0: all cores).
    pub fn new(lib: &'static Library, w: usize, h: usize, threads: usize, aux: DenoiseAux) -> Result<Pipeline, DenoiseError> {
        let n = 3 * w * h;
        let device = lib.device(threads)?;
        let prefilters = match aux {
            DenoiseAux::Prefiltered => Some((Filter::new(&device)?, Filter::new(&device)?)),
            DenoiseAux::Raw => None,
        };
        let beauty_filter = Filter::new(&device)?;
        let mut p = Pipeline {
            prefilters,
            beauty_filter,
            _device: device,
            color: vec![0.0; n],
            albedo: vec![0.0; n],
            normal: vec![0.0; n],
            albedo_clean: vec![0.0; n],
            normal_clean: vec![0.0; n],
            output: vec![0.0; n],
            key: Key { w, h, threads, aux },
        };
        // SAFETY: every buffer bound here is a field of `p`, never resized, and dropped after
        // the filters (field order), so OIDN's pointers stay valid while a filter can run.
        unsafe {
            p.beauty_filter.image("color", &mut p.color, w, h);
            p.beauty_filter.image("output", &mut p.output, w, h);
            match &mut p.prefilters {
                Some((albedo_filter, normal_filter)) => {
                    albedo_filter.image("albedo", &mut p.albedo, w, h);
                    albedo_filter.image("output", &mut p.albedo_clean, w, h);
                    normal_filter.image("normal", &mut p.normal, w, h);
                    normal_filter.image("output", &mut p.normal_clean, w, h);
                    p.beauty_filter.image("albedo", &mut p.albedo_clean, w, h);
                    p.beauty_filter.image("normal", &mut p.normal_clean, w, h);
                }
                None => {
                    p.beauty_filter.image("albedo", &mut p.albedo, w, h);
                    p.beauty_filter.image("normal", &mut p.normal, w, h);
                }
            }
        }
        p.beauty_filter.flag("hdr", true);
        p.beauty_filter.flag("cleanAux", p.prefilters.is_some());
        if let Some((albedo_filter, normal_filter)) = &mut p.prefilters {
            albedo_filter.commit("albedo prefilter")?;
            normal_filter.commit("normal prefilter")?;
        }
        p.beauty_filter.commit("beauty")?;
        Ok(p)
    }

    /// Denoises the current inputs: the denoised beauty, packed RGB triples.
    pub fn run(&mut self) -> Result<&[f32], DenoiseError> {
        if let Some((albedo_filter, normal_filter)) = &mut self.prefilters {
            albedo_filter.execute("albedo prefilter")?;
            normal_filter.execute("normal prefilter")?;
        }
        self.beauty_filter.execute("beauty")?;
        Ok(&self.output)
    }
}

/// The process's last pipeline. One entry: a coordinator denoising frames of many sizes keeps
/// the memory of one pipeline (how much that is has not been measured), not one per size ever
/// seen; denoises of the same size in a row — the common case — reuse it.
static CACHE: Mutex<Option<Pipeline>> = Mutex::new(None);

/// Runs `f` on the cached pipeline for `w`×`h` frames, `threads` and `aux`, building it (and
/// dropping the previous one) when any of them changed. Concurrent denoises wait for each
/// other: each already uses all the threads it was given. A pipeline whose run failed is
/// dropped, so the next call starts afresh.
pub fn with_cached<R>(
    lib: &'static Library,
    w: usize,
    h: usize,
    threads: usize,
    aux: DenoiseAux,
    f: impl FnOnce(&mut Pipeline) -> Result<R, DenoiseError>,
) -> Result<R, DenoiseError> {
    // A panic while the lock was held leaves a pipeline in an unknown state: rebuild it.
    let mut slot = CACHE.lock().unwrap_or_else(|poisoned| {
        let mut g = poisoned.into_inner();
        *g = None;
        g
    });
    let key = Key { w, h, threads, aux };
    if slot.as_ref().is_none_or(|p| p.key != key) {
        *slot = None;
        *slot = Some(Pipeline::new(lib, w, h, threads, aux)?);
    }
    let result = f(slot.as_mut().expect("built above"));
    if result.is_err() {
        *slot = None;
    }
    result
}
