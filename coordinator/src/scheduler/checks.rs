//! A result's values, checked on arrival: a worker may send bytes of the right shape that no
//! renderer could have produced. Each check names itself, so the failed attempt's one log line
//! says which worker, which tile and which check.
//!
//! - every channel finite (NaN and ±Inf poison every mean and every stitched pixel they touch);
//! - radiance (R, G, B) not negative (the estimator sums non-negative terms: emission times
//!   non-negative throughput, docs/ESTIMATOR.md);
//! - statistics below [`MAX_STAT`] each, their sums representable, and times finite and not
//!   negative, so no job statistic can overflow (the job's sums also saturate).
//!
//! What no check can catch: wrong but plausible pixels (docs/RELIABILITY.md, "The worker trust
//! model").

use hemifarm_render::stats::RenderStats;

/// The largest count one tile may report (2^48 ≈ 2.8e14: a 4096² tile at 65,536 spp tracing up
/// to 256 rays a sample stays below it). It bounds what one tile can claim; the job's sums stay
/// finite because they saturate (`RenderStats`' sums), not because of this bound.
pub const MAX_STAT: u64 = 1 << 48;

/// The radiance channels, which must not be negative.
const RADIANCE: [&str; 3] = ["R", "G", "B"];

/// The first impossible value of `pixels` (planar little-endian f32 in `channels` order,
/// `area` pixels each), as "check: what, where". Shape is checked elsewhere; a length that does
/// not fit is left to that check.
pub fn check_pixels(channels: &[String], pixels: &[u8], area: usize) -> Result<(), String> {
    if area == 0 || pixels.len() != channels.len() * area * 4 {
        return Ok(());
    }
    PixelCheck::new(channels, area).feed(0, pixels)
}

/// The value checks of one tile's pixels fed piece by piece, as its chunks arrive: planar
/// little-endian f32 in `channels` order, `area` pixels a channel.
pub struct PixelCheck<'a> {
    channels: &'a [String],
    plane: usize,
}

impl<'a> PixelCheck<'a> {
    pub fn new(channels: &'a [String], area: usize) -> Self {
        PixelCheck { channels, plane: area * 4 }
    }

    /// Checks `data`, the bytes from `offset` on (a multiple of 4); bytes past the last channel
    /// are left to the shape check.
    pub fn feed(&self, offset: usize, data: &[u8]) -> Result<(), String> {
        if self.plane == 0 {
            return Ok(());
        }
        let mut at = offset;
        let mut rest = data;
        while !rest.is_empty() {
            let c = at / self.plane;
            let Some(name) = self.channels.get(c) else {
                return Ok(());
            };
            let take = ((c + 1) * self.plane - at).min(rest.len());
            let radiance = RADIANCE.contains(&name.as_str());
            for (i, b) in rest[..take].chunks_exact(4).enumerate() {
                let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                let pixel = (at - c * self.plane) / 4 + i;
                if !v.is_finite() {
                    return Err(format!("check finite pixels: channel {} pixel {pixel} is {v}", crate::logsafe::Short(name)));
                }
                if radiance && v < 0.0 {
                    return Err(format!("check non-negative radiance: channel {name} pixel {pixel} is {v}"));
                }
            }
            at += take;
            rest = &rest[take..];
        }
        Ok(())
    }
}

/// Whether a tile's statistics are possible (see [`MAX_STAT`]).
pub fn check_stats(s: &RenderStats, seconds: f64) -> Result<(), String> {
    let r = &s.rays;
    let counts = [
        ("rays.camera", r.camera),
        ("rays.hemisphere", r.hemisphere),
        ("rays.path", r.path),
        ("rays.shadow", r.shadow),
        ("pixels", s.pixels),
        ("samples", s.samples),
        ("hemispheres", s.hemispheres),
        ("probe_hemispheres", s.probe_hemispheres),
        ("cells_total", s.cells_total),
        ("cells_traced", s.cells_traced),
        ("supercells_total", s.supercells_total),
        ("supercells_from_cache", s.supercells_from_cache),
        ("points_projected", s.points_projected),
    ];
    if let Some((name, v)) = counts.iter().find(|(_, v)| *v > MAX_STAT) {
        return Err(format!("check statistics: {name} = {v} is more than one tile can hold (at most {MAX_STAT})"));
    }
    let times = [
        ("projection_seconds", s.projection_seconds),
        ("tracing_seconds", s.tracing_seconds),
        ("other_seconds", s.other_seconds),
        ("seconds", seconds),
    ];
    if let Some((name, v)) = times.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
        return Err(format!("check statistics: {name} = {v} is not a time"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planes(values: &[&[f32]]) -> Vec<u8> {
        values.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect()
    }

    #[test]
    fn impossible_pixels_are_named() {
        let names: Vec<String> = ["R", "G", "B", "normal.X"].iter().map(|s| s.to_string()).collect();
        let ok = planes(&[&[0.0, 1.0], &[0.5, 2.0], &[0.0, 0.0], &[-1.0, 1.0]]);
        assert_eq!(check_pixels(&names, &ok, 2), Ok(()), "a negative normal is fine");
        let nan = planes(&[&[0.0, 1.0], &[0.5, f32::NAN], &[0.0, 0.0], &[0.0, 0.0]]);
        let e = check_pixels(&names, &nan, 2).unwrap_err();
        assert!(e.contains("finite") && e.contains("channel G pixel 1"), "{e}");
        let inf = planes(&[&[0.0, 1.0], &[0.5, 0.0], &[0.0, 0.0], &[f32::INFINITY, 0.0]]);
        assert!(check_pixels(&names, &inf, 2).unwrap_err().contains("normal.X"));
        let neg = planes(&[&[0.0, -0.5], &[0.5, 0.0], &[0.0, 0.0], &[0.0, 0.0]]);
        assert!(check_pixels(&names, &neg, 2).unwrap_err().contains("non-negative radiance"));
        let negzero = planes(&[&[-0.0, 0.0], &[0.5, 0.0], &[0.0, 0.0], &[0.0, 0.0]]);
        assert_eq!(check_pixels(&names, &negzero, 2), Ok(()));
    }

    #[test]
    fn chunks_are_checked_as_the_whole_is() {
        let names: Vec<String> = ["R", "G", "B"].iter().map(|s| s.to_string()).collect();
        let mut px = planes(&[&[0.0; 5], &[1.0; 5], &[2.0; 5]]);
        px[4 * 12..4 * 13].copy_from_slice(&(-3.0f32).to_le_bytes()); // B pixel 2
        let whole = check_pixels(&names, &px, 5).unwrap_err();
        assert!(whole.contains("channel B pixel 2"), "{whole}");
        // In chunks of 8 bytes (two floats, some across a channel's end): the same first error.
        let check = PixelCheck::new(&names, 5);
        let first = px.chunks(8).enumerate().find_map(|(i, c)| check.feed(i * 8, c).err());
        assert_eq!(first.as_deref(), Some(whole.as_str()));
    }

    #[test]
    fn impossible_statistics_are_named() {
        assert_eq!(check_stats(&RenderStats::default(), 0.5), Ok(()));
        let mut s = RenderStats::default();
        s.rays.shadow = u64::MAX;
        assert!(check_stats(&s, 0.5).unwrap_err().contains("rays.shadow"));
        assert!(check_stats(&RenderStats::default(), f64::NAN).unwrap_err().contains("seconds"));
        let s = RenderStats { tracing_seconds: -1.0, ..Default::default() };
        assert!(check_stats(&s, 1.0).unwrap_err().contains("tracing_seconds"));
    }
}
