//! Metrics glue: one CSV row per run. relMSE, RMSE and the mean-luminance ratio are the
//! worker's ([`hemifarm_render::image_metrics::compare`], the eval kit's definitions); FLIP is NVIDIA's LDR-FLIP
//! (`nv-flip`) after the eval kit's fixed tone map; the seam split is ours: relMSE in 4-pixel
//! bands along interior tile edges (2 pixels each side) against the rest of the image.

use anyhow::{Result, bail};
use hemifarm_render::film::{Film, luminance};
use hemifarm_render::image_metrics::{box_downsample, relmse_term};
use std::path::Path;

/// Everything the bench records about one render. Field order is the CSV's column order.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Row {
    pub stage: String,
    pub scene: String,
    pub method: String,
    pub setting: String,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: u32,
    pub cells_z: u32,
    pub cells_phi: u32,
    pub cache_capacity: u32,
    pub seconds: f64,
    /// CPU seconds of this process during the render (all threads; less sensitive to other
    /// processes' load than wall time, so sweeps compare on it).
    pub cpu_seconds: f64,
    pub relmse: f64,
    pub rmse: f64,
    pub mean_lum_ratio: f64,
    pub flip: f64,
    pub seam_relmse: f64,
    pub interior_relmse: f64,
    pub rays_camera: u64,
    pub rays_hemisphere: u64,
    pub rays_path: u64,
    pub rays_shadow: u64,
    pub rays_total: u64,
    pub rays_per_pixel: f64,
    pub cells_traced_per_pixel: f64,
    pub cells_traced_fraction: f64,
    pub cache_hit_ratio: f64,
    pub points_projected_per_pixel: f64,
    pub projection_share: f64,
    pub tracing_share: f64,
    pub threads: usize,
    pub tile: u32,
    /// 1 when this row reuses an identical earlier render (same scene, settings and tile).
    pub shared: u32,
    /// `mitsuba:<file>` or `own-path:<spp>spp`.
    pub reference: String,
    /// relMSE after an 8×8 box downsample of both images: the structured (low-frequency) error
    /// a denoiser cannot tell from signal.
    pub relmse_8x8: f64,
    /// Of `seconds`, the time OIDN took (0 for runs that are not denoised).
    pub denoise_seconds: f64,
}

impl Row {
    /// The series a run belongs to in charts: method and setting.
    pub fn series(&self) -> String {
        if self.setting == self.method { self.method.clone() } else { self.setting.clone() }
    }
}

/// The runs as OUT/runs.csv (one column per [`Row`] field, in order).
pub fn write_csv(path: &Path, rows: &[Row]) -> Result<()> {
    crate::csvfile::write(path, rows)
}

/// The reference at the candidate's size: box-downsampled when the candidate is an integer
/// fraction of it (exact for box-filtered pixels), unchanged otherwise.
pub fn reference_for(candidate: &Film, reference: &Film) -> Result<Film> {
    let (cw, ch, rw, rh) = (candidate.rect.w, candidate.rect.h, reference.rect.w, reference.rect.h);
    if cw >= rw {
        return Ok(reference.clone());
    }
    if rw % cw != 0 || rh % ch != 0 || rw / cw != rh / ch {
        bail!("candidate {cw}x{ch} and reference {rw}x{rh} are not integer multiples");
    }
    Ok(box_downsample(reference, rw / cw))
}

/// The edge of the blocks averaged for the low-frequency error (`relmse_8x8`).
pub const BLOCK: u32 = 8;

/// relMSE after a `BLOCK`×`BLOCK` box downsample of both images (NaN when the size is not a
/// multiple of it).
pub fn relmse_blocks(candidate: &Film, reference: &Film) -> f64 {
    if candidate.rect.w % BLOCK != 0 || candidate.rect.h % BLOCK != 0 {
        return f64::NAN;
    }
    hemifarm_render::image_metrics::compare(&box_downsample(candidate, BLOCK), &box_downsample(reference, BLOCK))
        .map(|m| m.relmse)
        .unwrap_or(f64::NAN)
}

/// relMSE in the bands along interior tile edges and in the tile interiors, at the reference's
/// resolution (a candidate k× larger is downsampled and its tile edge scaled by 1/k).
pub fn seam_split(candidate: &Film, reference: &Film, tile: u32) -> (f64, f64) {
    let k = (candidate.rect.w / reference.rect.w).max(1);
    let c = if k > 1 { box_downsample(candidate, k) } else { candidate.clone() };
    let (w, h) = (reference.rect.w, reference.rect.h);
    if c.rect.w != w || c.rect.h != h || tile % k != 0 {
        return (f64::NAN, f64::NAN);
    }
    let t = tile / k;
    // A pixel is in a seam band if an interior tile edge lies within 2 pixels of it.
    let near = |p: u32, n: u32| {
        let m = p % t;
        (m < 2 && p >= t) || (t - 1 - m < 2 && p + (t - m) < n)
    };
    let (mut s, mut ns, mut i, mut ni) = (0.0, 0u64, 0.0, 0u64);
    for y in 0..h {
        for x in 0..w {
            let idx = (y * w + x) as usize;
            let (a, b) = (c.rgb(idx), reference.rgb(idx));
            let mut e = 0.0;
            for ch in 0..3 {
                let (a, b) = (a[ch] as f64, b[ch] as f64);
                e += relmse_term(if a.is_finite() { a } else { 0.0 }, b);
            }
            if near(x, w) || near(y, h) {
                s += e;
                ns += 3;
            } else {
                i += e;
                ni += 3;
            }
        }
    }
    (if ns > 0 { s / ns as f64 } else { f64::NAN }, if ni > 0 { i / ni as f64 } else { f64::NAN })
}

/// Mean LDR-FLIP of the candidate (downsampled to the reference's size) against the reference.
pub fn flip(candidate: &Film, reference: &Film) -> f64 {
    let k = (candidate.rect.w / reference.rect.w).max(1);
    let c = if k > 1 { box_downsample(candidate, k) } else { candidate.clone() };
    if c.rect.w != reference.rect.w || c.rect.h != reference.rect.h {
        return f64::NAN;
    }
    let n = reference.rect.area().max(1);
    let mean_lum: f64 = (0..reference.rect.area()).map(|i| luminance(reference.rgb(i)) as f64).sum::<f64>() / n as f64;
    let k = (0.18 / mean_lum.max(1e-12)) as f32;
    let (w, h) = (reference.rect.w, reference.rect.h);
    let r = nv_flip::FlipImageRgb8::with_data(w, h, &reference.tonemap_srgb8(k));
    let t = nv_flip::FlipImageRgb8::with_data(w, h, &c.tonemap_srgb8(k));
    let err = nv_flip::flip(r, t, nv_flip::DEFAULT_PIXELS_PER_DEGREE);
    nv_flip::FlipPool::from_image(&err).mean() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemifarm_render::Rect;

    #[test]
    fn seam_bands_cover_two_pixels_each_side_of_interior_edges() {
        let mut r = Film::new(Rect { x: 0, y: 0, w: 16, h: 16 }, &["R", "G", "B"]);
        for c in &mut r.channels {
            c.data.fill(1.0);
        }
        let mut c = r.clone();
        // error only at column 8 (an interior edge of 8-pixel tiles)
        for y in 0..16 {
            c.channels[0].data[y * 16 + 8] = 2.0;
        }
        let (s, i) = seam_split(&c, &r, 8);
        assert!(s > 0.0 && i == 0.0, "{s} {i}");
        // the same error at column 4, rows 0..4, is interior (rows 6..10 would be a horizontal seam)
        let mut c = r.clone();
        for y in 0..4 {
            c.channels[0].data[y * 16 + 4] = 2.0;
        }
        let (s, i) = seam_split(&c, &r, 8);
        assert!(s == 0.0 && i > 0.0, "{s} {i}");
        assert!(flip(&r, &r) < 1e-6);
    }
}
