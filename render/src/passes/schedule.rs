//! The samples of each pass, and what a time limit predicts from them.
//!
//! A frame without `time_limit` renders every pass at the settings' spp, as it always did. A
//! time-limited frame *ramps*: pass 0 at 1 spp, then 1, 2, 4, … doubling, capped at the
//! settings' spp (path's default 64: 1, 1, 2, 4, 8, 16, 32, 64, 64, …; the hemicache's 8:
//! 1, 1, 2, 4, 8, 8, …). Why this shape:
//!
//! - pass 0 always runs whole (nothing is measured before it), so for a limit to hold it
//!   must be the cheapest pass there is;
//! - with doubling, pass k ≥ 1 has as many samples as all passes before it, so the passes
//!   a limit refuses leave the frame with at least half the samples it had time for, in a
//!   number of passes (and of farm waves) that grows with log₂ of the cap, not the cap;
//! - the count is a function of (settings, pass) alone, never of measured time, so a farm
//!   worker that renders pass k's tiles gives the bits a local render does.
//!
//! Passes of unequal samples are averaged with weights proportional to their samples
//! ([`crate::passes::PassAccumulator::add_weighted`], weight = pass spp / full spp, so equal
//! passes weigh exactly 1 and their arithmetic is unchanged), and the next pass's duration is
//! predicted from the cost per sample so far ([`next_pass_seconds`]), not from the mean pass.

use crate::settings::RenderSettings;

/// Samples per pixel of pass `pass` of a frame whose full pass has `full` spp: `full`, or
/// with `time_limited` the ramp 1, 1, 2, 4, … capped at `full`.
pub fn ramp_spp(full: u32, time_limited: bool, pass: u32) -> u32 {
    let full = full.max(1);
    if !time_limited {
        return full;
    }
    let ramp = if pass == 0 { 1 } else { 1u32.checked_shl(pass - 1).unwrap_or(u32::MAX) };
    ramp.min(full)
}

/// Samples per pixel pass `pass` of `settings` renders with.
pub fn pass_spp(settings: &RenderSettings, pass: u32) -> u32 {
    ramp_spp(settings.spp(), settings.time_limit.is_some(), pass)
}

/// The weight of pass `pass` in the passes' mean: its samples over a full pass's (exactly 1
/// for every pass of a frame without a time limit).
pub fn pass_weight(full: u32, time_limited: bool, pass: u32) -> f64 {
    ramp_spp(full, time_limited, pass) as f64 / full.max(1) as f64
}

/// Samples per pixel of passes `0..pass` together.
pub fn spp_before(full: u32, time_limited: bool, pass: u32) -> u64 {
    let full = full.max(1);
    // The ramp reaches the cap within 33 passes; every pass after it is a full one.
    let mut sum = 0u64;
    let mut j = 0;
    while j < pass {
        let s = ramp_spp(full, time_limited, j);
        if s == full {
            return sum + (pass - j) as u64 * full as u64;
        }
        sum += s as u64;
        j += 1;
    }
    sum
}

/// Seconds pass `pass` (≥ 1) is predicted to take when passes `0..pass` took `elapsed`: at
/// the cost per sample so far (`elapsed` / their samples) times its samples. For equal passes
/// that is the mean pass; a ramp's first passes carry the most fixed cost per sample (a tile's
/// set-up, a pass's thread pool), so the prediction errs long, and the frame ends early.
pub fn next_pass_seconds(full: u32, time_limited: bool, elapsed: f64, pass: u32) -> f64 {
    let before = spp_before(full, time_limited, pass).max(1) as f64;
    elapsed * ramp_spp(full, time_limited, pass) as f64 / before
}
