//! Progressive passes: independent renders of the same frame, averaged, with a per-pixel
//! estimate of the error of their mean.
//!
//! Pass `p` is the frame rendered with its own seed ([`pass_seed`]) on its own tile grid
//! ([`plan_pass_tiles`], shifted by a pass-dependent offset), so the hemicache's per-tile
//! caches of different passes are independent and their tile edges never line up. A tile of
//! a pass depends only on (scene, settings, tile rectangle, pass) — [`render_tile_pass`] — and
//! pass 0 of a frame without a time limit is exactly what [`crate::render_tile`] renders (same
//! seed, same grid). A time-limited frame's passes ramp up in samples ([`schedule`]).
//!
//! [`PassAccumulator`] keeps a per-pixel running mean and variance (Welford; West 1979 for
//! weighted passes) of R, G, B over the passes that covered the pixel. Pass j weighs w_j ∝ its
//! samples, so its variance is σ²/w_j (σ² that of a full pass), and with W = Σ w_j over the
//! pixel's n passes and M2 = Σ w_j (x_j − mean)²:
//!
//!   E[M2] = (n − 1) σ²,  so the variance of the mean, σ²/W, is estimated by M2 / (n − 1) / W,
//!
//! which for equal passes (every w_j = 1, W = n) is the textbook s²/n. The estimated relMSE
//! of the mean is the same normalisation as [`crate::image_metrics`]' relMSE:
//!
//!   mean over pixels and channels of var_of_mean / (mean² + 0.01)
//!
//! No bias correction: mean² over-estimates the true value squared by var_of_mean on
//! average, but subtracting it lets a pixel whose few passes disagree wildly (one hits a
//! small emitter, one misses) divide by almost nothing (measured: 5× over the truth on the
//! Cornell box's light edge at 2 passes). Uncorrected, each term is below 1, since for
//! non-negative radiance var_of_mean ≤ mean².
//!
//! Variance alone cannot see a biased method's bias, which does not fall with passes: the
//! hemicache's reuse leaves one (docs/HEMICACHE.md "What the estimate does not see"). So its
//! films carry *bias probes* ([`BIAS_CHANNELS`]): at a fixed sparse set of pixels each pass
//! also shades the pixel without the cache (unbiased) and stores the difference D. The mean
//! of D over passes estimates the pixel's bias b, and D̄² − s²_D/n is an unbiased estimate of
//! b² (D̄ and s²_D/n weighted as above: the bias of the weighted mean); averaged over the
//! probes and normalised like the variance, it is the bias term
//!
//!   estimated relMSE = variance term + max(0, mean over probes of (D̄² − s²_D/n) / (mean² + 0.01))

use crate::film::Film;
use crate::integrator::TileOutput;
use crate::rect::Rect;
use crate::sampling::mix64;
use crate::scene::Scene;
use crate::settings::limits::MAX_PASSES;
use crate::settings::{DenoiseAux, RenderSettings};
use crate::tile::render_tile;

pub mod schedule;

/// The bias-probe channels of a film (the hemicache's; a film without them has no bias term):
/// D = cached − cache-free value per colour at probe pixels, and 1 there (0 elsewhere).
pub const BIAS_CHANNELS: [&str; 4] = ["bias.R", "bias.G", "bias.B", "bias_probe"];

/// The seed of pass `pass`: the settings' seed for pass 0, a hash of (seed, pass) after it.
pub fn pass_seed(seed: u64, pass: u32) -> u64 {
    if pass == 0 { seed } else { mix64(seed ^ mix64(0x7a5e_5eed_0000_0000 ^ pass as u64)) }
}

/// The settings a pass renders with: its own seed, and for a time-limited frame its samples
/// ([`schedule::pass_spp`]); everything else as given.
pub fn pass_settings(settings: &RenderSettings, pass: u32) -> RenderSettings {
    let spp = if settings.time_limit.is_some() { Some(schedule::pass_spp(settings, pass)) } else { settings.spp };
    RenderSettings { seed: pass_seed(settings.seed, pass), spp, ..settings.clone() }
}

/// Offset of pass `pass`'s tile grid, in pixels within one tile: (0, 0) for pass 0.
pub fn pass_offset(tile: u32, pass: u32) -> (u32, u32) {
    if pass == 0 || tile <= 1 {
        return (0, 0);
    }
    let h = mix64(0x0ff5_e7_0000 ^ pass as u64);
    ((h % tile as u64) as u32, ((h >> 32) % tile as u64) as u32)
}

/// The tiles of pass `pass`: a `tile`-sized grid shifted by [`pass_offset`], clipped to the
/// frame (edge tiles are smaller), row by row. Pass 0 is [`crate::plan_tiles`].
pub fn plan_pass_tiles(width: u32, height: u32, tile: u32, pass: u32) -> Vec<Rect> {
    let tile = tile.max(1);
    let (ox, oy) = pass_offset(tile, pass);
    // Grid lines at −o + k·tile; the first tile of a row/column is the part of the shifted
    // tile that lies inside the frame.
    let edges = |len: u32, o: u32| {
        let mut v = vec![0u32];
        let mut e = if o == 0 { tile } else { tile - o };
        while e < len {
            v.push(e);
            e += tile;
        }
        v.push(len);
        v
    };
    let (xs, ys) = (edges(width, ox), edges(height, oy));
    let mut out = Vec::new();
    for yw in ys.windows(2) {
        for xw in xs.windows(2) {
            out.push(Rect { x: xw[0], y: yw[0], w: xw[1] - xw[0], h: yw[1] - yw[0] });
        }
    }
    out
}

/// Renders `rect` for pass `pass` (pass 0 of a frame without a time limit == [`render_tile`]
/// with `settings`).
pub fn render_tile_pass(scene: &Scene, settings: &RenderSettings, rect: Rect, pass: u32) -> TileOutput {
    render_tile(scene, &pass_settings(settings, pass), rect)
}

/// Per-pixel running mean and variance over passes.
#[derive(Clone, Debug)]
pub struct PassAccumulator {
    pub rect: Rect,
    /// Channel names of the passes' films (R, G, B first).
    names: Vec<String>,
    /// Passes that covered each pixel, and the sum of their weights (W; = the count when
    /// every pass weighs 1).
    count: Vec<u32>,
    weight: Vec<f64>,
    /// Running mean of every channel, and Σ (x − mean)² (Welford) of R, G, B and, when the
    /// films carry bias probes, of the probes' differences.
    mean: Vec<Vec<f64>>,
    m2: Vec<Vec<f64>>,
    /// Indices of [`BIAS_CHANNELS`] in `names`, when present.
    bias: Option<[usize; 4]>,
}

impl PassAccumulator {
    pub fn new(rect: Rect, names: &[&str]) -> Self {
        let n = rect.area();
        let bias = BIAS_CHANNELS.map(|b| names.iter().position(|n| *n == b));
        let bias = bias.iter().all(Option::is_some).then(|| bias.map(Option::unwrap));
        let tracked = if bias.is_some() { 6 } else { 3 };
        PassAccumulator {
            rect,
            names: names.iter().map(|s| s.to_string()).collect(),
            count: vec![0; n],
            weight: vec![0.0; n],
            mean: vec![vec![0.0; n]; names.len()],
            m2: vec![vec![0.0; n]; tracked],
            bias,
        }
    }

    /// Which Welford slot channel `c` has (R, G, B: 0..3; the probes' differences: 3..6).
    fn m2_slot(&self, c: usize) -> Option<usize> {
        if c < 3 {
            return Some(c);
        }
        self.bias.and_then(|b| b[..3].iter().position(|&i| i == c)).map(|k| 3 + k)
    }

    /// Adds one pass's film of a tile (any rectangle inside the frame; channels by name), the
    /// pass weighing 1: a frame's passes of equal samples.
    pub fn add(&mut self, tile: &Film) {
        self.add_weighted(tile, 1.0);
    }

    /// Adds one pass's film of a tile, the pass weighing `w` > 0 (its samples over a full
    /// pass's: [`PassRule::pass_weight`]). West's weighted Welford update; with `w` = 1 every
    /// operation is the unweighted one's (d·1 = d, W = n exactly), so equal passes give the
    /// same bits as [`Self::add`] always did.
    pub fn add_weighted(&mut self, tile: &Film, w: f64) {
        let r = self.rect.intersect(&tile.rect);
        let src: Vec<Option<&[f32]>> = self.names.iter().map(|n| tile.channel(n)).collect();
        let slots: Vec<Option<usize>> = (0..self.names.len()).map(|c| self.m2_slot(c)).collect();
        for y in r.y..r.y + r.h {
            for x in r.x..r.x + r.w {
                let i = ((y - self.rect.y) * self.rect.w + (x - self.rect.x)) as usize;
                let j = ((y - tile.rect.y) * tile.rect.w + (x - tile.rect.x)) as usize;
                self.count[i] += 1;
                self.weight[i] += w;
                let total = self.weight[i];
                for (c, s) in src.iter().enumerate() {
                    let Some(s) = s else { continue };
                    let v = s[j] as f64;
                    let v = if v.is_finite() { v } else { 0.0 };
                    let d = v - self.mean[c][i];
                    self.mean[c][i] += d * w / total;
                    if let Some(k) = slots[c] {
                        self.m2[k][i] += w * d * (v - self.mean[c][i]);
                    }
                }
            }
        }
    }

    /// Passes that covered pixel index `i`.
    pub fn count(&self, i: usize) -> u32 {
        self.count[i]
    }

    /// Fewest passes over the pixels of `r`.
    pub fn min_count(&self, r: Rect) -> u32 {
        let r = self.rect.intersect(&r);
        let mut m = u32::MAX;
        for y in r.y..r.y + r.h {
            let i0 = ((y - self.rect.y) * self.rect.w + (r.x - self.rect.x)) as usize;
            m = m.min(self.count[i0..i0 + r.w as usize].iter().copied().min().unwrap_or(u32::MAX));
        }
        m
    }

    /// Variance of the mean of Welford slot `c` (R, G, B: 0..3; the probes' differences:
    /// 3..6) at pixel `i`: M2 / (n − 1) / W (module doc; 0 below two passes).
    #[inline]
    fn slot_var_of_mean(&self, c: usize, i: usize) -> f64 {
        let n = self.count[i] as f64;
        if n < 2.0 { 0.0 } else { self.m2[c][i] / (n - 1.0) / self.weight[i] }
    }

    /// Variance of the mean of channel `c` (0..3) at pixel `i` (0 below two passes).
    #[inline]
    pub fn var_of_mean(&self, c: usize, i: usize) -> f64 {
        self.slot_var_of_mean(c, i)
    }

    /// One pixel-channel's term of the estimated relMSE (see the module doc).
    #[inline]
    fn relmse_term(&self, c: usize, i: usize) -> f64 {
        let v = self.var_of_mean(c, i);
        let m = self.mean[c][i];
        v / (m * m + 0.01)
    }

    /// The bias term of the estimated relMSE (see the module doc): None without probes or
    /// before every probe has two passes, else ≥ 0.
    pub fn estimated_bias(&self) -> Option<f64> {
        let b = self.bias?;
        let (mut sum, mut terms) = (0.0, 0usize);
        for i in 0..self.rect.area() {
            if self.mean[b[3]][i] <= 0.0 {
                continue;
            }
            if self.count[i] < 2 {
                return None;
            }
            for c in 0..3 {
                let d = self.mean[b[c]][i];
                let var_of_mean = self.slot_var_of_mean(3 + c, i);
                let m = self.mean[c][i];
                sum += (d * d - var_of_mean) / (m * m + 0.01);
                terms += 1;
            }
        }
        (terms > 0).then(|| (sum / terms as f64).max(0.0))
    }

    /// Estimated relMSE of the mean's variance over the pixels of `r` (None if a pixel has
    /// < 2 passes); the frame's bias term is [`Self::estimated_bias`].
    pub fn estimated_variance_in(&self, r: Rect) -> Option<f64> {
        let r = self.rect.intersect(&r);
        if r.area() == 0 || self.min_count(r) < 2 {
            return None;
        }
        let mut sum = 0.0;
        for y in r.y..r.y + r.h {
            for x in r.x..r.x + r.w {
                let i = ((y - self.rect.y) * self.rect.w + (x - self.rect.x)) as usize;
                sum += (0..3).map(|c| self.relmse_term(c, i)).sum::<f64>();
            }
        }
        Some(sum / (3 * r.area()) as f64)
    }

    /// Estimated relMSE of the mean over the whole frame: variance plus, with probes, bias.
    pub fn estimated_relmse(&self) -> Option<f64> {
        self.relmse_with(self.estimated_bias())
    }

    /// The frame's variance term plus `bias` (the bias term, computed once by the caller).
    pub fn relmse_with(&self, bias: Option<f64>) -> Option<f64> {
        Some(self.estimated_variance_in(self.rect)? + bias.unwrap_or(0.0))
    }

    /// The mean as a film: the passes' channels but the bias probes (they are in
    /// [`Self::estimated_bias`]), then `variance` (the variance of the mean, averaged over R,
    /// G, B) and `passes` (passes that covered the pixel).
    pub fn film(&self) -> Film {
        let kept: Vec<usize> = (0..self.names.len()).filter(|c| !BIAS_CHANNELS.contains(&self.names[*c].as_str())).collect();
        let mut names: Vec<&str> = kept.iter().map(|&c| self.names[c].as_str()).collect();
        names.extend(["variance", "passes"]);
        let mut f = Film::new(self.rect, &names);
        let k = kept.len();
        for (j, &c) in kept.iter().enumerate() {
            f.channels[j].data = self.mean[c].iter().map(|&v| v as f32).collect();
        }
        f.channels[k].data = (0..self.rect.area()).map(|i| ((0..3).map(|c| self.var_of_mean(c, i)).sum::<f64>() / 3.0) as f32).collect();
        f.channels[k + 1].data = self.count.iter().map(|&n| n as f32).collect();
        f
    }
}

/// Passes rendered on every tile before adaptive passes start skipping tiles whose estimate
/// is already below the target (a few passes, so a tile's estimate is not itself too noisy to
/// trust, the role of Cycles' minimum sample count).
pub const ADAPTIVE_MIN_PASSES: u32 = 4;

/// Which passes a frame gets: the one rule `render_frame` and the farm's waves both apply, so
/// a farm render stops where a local one does and renders the same tiles in every pass.
///
/// - `passes` N alone: passes 0..N, every tile.
/// - `target_error` E: passes until the estimated relMSE of the mean (variance + bias) is ≤ E
///   (at most `passes` if given, else [`MAX_PASSES`]); with `adaptive`, passes from
///   [`ADAPTIVE_MIN_PASSES`] on render only the tiles whose own variance is above E minus the
///   bias term, and the frame stops when none is. From [`ADAPTIVE_MIN_PASSES`] on, a bias term
///   ≥ E also stops it: passes do not reduce bias, so E is out of reach
///   ([`PassRule::bias_floor_reached`]).
/// - `time_limit` S: the passes ramp up in samples from 1 spp ([`schedule`]), and no pass
///   starts that would end after S seconds since the first one started, less the denoise
///   step's reserve with `denoise` ([`crate::denoise::reserve_seconds`]): a pass is predicted
///   to take the cost per sample of the passes so far times its samples, so the frame ends
///   within S even though the pass under way always finishes — unless pass 0 (1 spp) and the
///   reserve alone exceed S ([`PassRule::below_minimum`]). At most `passes` if given, else
///   [`MAX_PASSES`]. The only input that is not deterministic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassRule {
    pub max_passes: u32,
    pub target_error: Option<f64>,
    pub adaptive: bool,
    pub time_limit: Option<f64>,
    /// The frame is denoised after its last pass (with these features): `time_limit` holds
    /// that step's time back.
    pub denoise: Option<DenoiseAux>,
    /// Samples per pixel of a full pass (the settings' spp): a time-limited frame's passes
    /// ramp up to it ([`schedule::ramp_spp`]).
    pub spp: u32,
}

impl PassRule {
    pub fn new(settings: &RenderSettings) -> PassRule {
        let open = settings.target_error.is_some() || settings.time_limit.is_some();
        PassRule {
            max_passes: settings.passes.unwrap_or(if open { MAX_PASSES } else { 1 }),
            target_error: settings.target_error,
            adaptive: settings.adaptive,
            time_limit: settings.time_limit,
            denoise: settings.denoise.then_some(settings.denoise_aux),
            spp: settings.spp(),
        }
    }

    /// Samples per pixel of pass `pass` ([`schedule::pass_spp`]).
    pub fn pass_spp(&self, pass: u32) -> u32 {
        schedule::ramp_spp(self.spp, self.time_limit.is_some(), pass)
    }

    /// The weight of pass `pass`'s tiles in the passes' mean ([`PassAccumulator::add_weighted`]):
    /// 1 for every pass of a frame without a time limit.
    pub fn pass_weight(&self, pass: u32) -> f64 {
        schedule::pass_weight(self.spp, self.time_limit.is_some(), pass)
    }

    /// Seconds held back after the last pass for the denoise of a `pixels`-pixel frame.
    fn reserve(&self, pixels: u64) -> f64 {
        self.denoise.map_or(0.0, |aux| crate::denoise::reserve_seconds(pixels, aux))
    }

    /// Whether pass `pass` (≥ 1) may start `elapsed` seconds after pass 0 started without the
    /// frame overrunning `time_limit`: at the cost per sample so far, the next pass is
    /// predicted to end at `elapsed` + [`schedule::next_pass_seconds`] (for equal passes,
    /// `elapsed · (pass + 1) / pass`), and a denoised frame of `pixels` pixels still needs
    /// [`crate::denoise::reserve_seconds`] after it.
    pub fn time_allows(&self, elapsed: f64, pass: u32, pixels: u64) -> bool {
        let Some(limit) = self.time_limit else {
            return true;
        };
        let next = schedule::next_pass_seconds(self.spp, true, elapsed, pass);
        pass == 0 || elapsed + next <= limit - self.reserve(pixels)
    }

    /// The warning for a `time_limit` below what the frame can do: its first pass (the
    /// cheapest there is, 1 spp) took `first_pass_seconds` and the denoise reserve still
    /// follows, so the frame (that one pass) is predicted to end after their sum, past the
    /// limit (the reserve is an upper estimate: the denoise may end sooner).
    /// `None` when the limit holds that, or there is no limit.
    pub fn below_minimum(&self, first_pass_seconds: f64, pixels: u64) -> Option<String> {
        let limit = self.time_limit?;
        let reserve = self.reserve(pixels);
        let minimum = first_pass_seconds + reserve;
        (minimum > limit).then(|| {
            let with = if self.denoise.is_some() { format!(" + the denoise reserve {reserve:.2} s") } else { String::new() };
            format!(
                "time_limit {limit} s is below this frame's predicted minimum of {minimum:.2} s: its first pass ({} spp) \
                 took {first_pass_seconds:.2} s{with}, so only that pass was rendered",
                self.pass_spp(0)
            )
        })
    }

    /// Whether the frame is the passes' mean with `variance` and `passes` channels rather than
    /// one pass as it always was.
    pub fn progressive(&self) -> bool {
        self.max_passes > 1 || self.is_open()
    }

    /// Whether the passes are decided as they go (`target_error`, `time_limit`) rather than
    /// known before the first one.
    pub fn is_open(&self) -> bool {
        self.target_error.is_some() || self.time_limit.is_some()
    }

    /// The tiles pass `pass` renders, as (position in [`plan_pass_tiles`]' grid, rectangle),
    /// given `acc` holding passes `0..pass` and `elapsed` seconds since pass 0 started; `None`
    /// when the frame is finished.
    pub fn next_pass(
        &self,
        acc: &PassAccumulator,
        width: u32,
        height: u32,
        tile: u32,
        pass: u32,
        elapsed: f64,
    ) -> Option<Vec<(u32, Rect)>> {
        if pass >= self.max_passes {
            return None;
        }
        // One scan of the probes serves the stopping test and the tiles' threshold.
        let bias = acc.estimated_bias();
        if pass > 0 {
            if !self.time_allows(elapsed, pass, width as u64 * height as u64) {
                return None;
            }
            if let (Some(target), Some(est)) = (self.target_error, acc.relmse_with(bias)) {
                if est <= target || self.bias_floor_reached(bias, pass) {
                    return None;
                }
            }
        }
        let grid = plan_pass_tiles(width, height, tile, pass);
        let bias = bias.unwrap_or(0.0);
        let select = self.target_error.filter(|_| self.adaptive && pass >= ADAPTIVE_MIN_PASSES).map(|t| t - bias);
        let tiles: Vec<(u32, Rect)> = grid
            .into_iter()
            .enumerate()
            .map(|(i, r)| (i as u32, r))
            .filter(|&(_, r)| select.is_none_or(|target| acc.estimated_variance_in(r).is_none_or(|e| e > target)))
            .collect();
        (!tiles.is_empty()).then_some(tiles)
    }

    /// Whether `target_error` is out of reach because the bias term (an accumulator's
    /// [`PassAccumulator::estimated_bias`]) alone is at or above it, after `passes` passes
    /// (trusted from [`ADAPTIVE_MIN_PASSES`] on, as the tiles' estimates).
    pub fn bias_floor_reached(&self, bias: Option<f64>, passes: u32) -> bool {
        match (self.target_error, bias) {
            (Some(target), Some(bias)) => passes >= ADAPTIVE_MIN_PASSES && bias >= target,
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests;
