//! Image error metrics, as the eval kit defines them (`tools/eval/evalcommon.py`):
//! relMSE = mean((x − ref)² / (ref² + 0.01)) over pixels × channels, RMSE, and the
//! mean-luminance ratio (energy bias). A candidate whose size is an integer multiple of the
//! reference is box-downsampled first, which is exact for box-filtered pixels.

use crate::film::{Film, luminance};
use crate::rect::Rect;
use serde::Serialize;

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Metrics {
    pub rmse: f64,
    pub relmse: f64,
    pub mean_lum_ratio: f64,
    pub nonfinite_pixels: u64,
}

#[derive(Debug, thiserror::Error)]
#[error("candidate {cw}x{ch} is not an integer multiple of reference {rw}x{rh}")]
pub struct SizeMismatch {
    pub cw: u32,
    pub ch: u32,
    pub rw: u32,
    pub rh: u32,
}

/// RGB planes of a film as f64, row-major, non-finite values set to 0 (and counted).
fn rgb_planes(f: &Film) -> (Vec<[f64; 3]>, u64) {
    let mut bad = 0;
    let v = (0..f.rect.area())
        .map(|i| {
            let p = f.rgb(i);
            if p.iter().all(|c| c.is_finite()) {
                [p[0] as f64, p[1] as f64, p[2] as f64]
            } else {
                bad += 1;
                [0.0; 3]
            }
        })
        .collect();
    (v, bad)
}

/// One channel's relMSE term: (x − ref)² / (ref² + 0.01), the eval kit's normalisation (the
/// 0.01 keeps black reference pixels from dominating).
#[inline]
pub fn relmse_term(x: f64, reference: f64) -> f64 {
    let d = x - reference;
    d * d / (reference * reference + 0.01)
}

/// The one box filter of this module: calls `add(block, pixel)` for every pixel of the whole
/// `k`×`k` blocks of a `w`×`h` row-major grid, in row-major order, with the index of its block
/// in the (`w`/`k`)×(`h`/`k`) result (edge pixels beyond a multiple of `k` are dropped).
fn for_each_in_blocks(w: u32, h: u32, k: u32, mut add: impl FnMut(usize, usize)) {
    let (bw, bh) = (w / k, h / k);
    for y in 0..bh * k {
        for x in 0..bw * k {
            add(((y / k) * bw + x / k) as usize, (y * w + x) as usize);
        }
    }
}

/// Box-downsamples R, G, B by an integer factor `k` (edge pixels beyond a multiple of `k` are
/// dropped). Exact for box-filtered pixels; also the "8×8" view of structured error.
pub fn box_downsample(f: &Film, k: u32) -> Film {
    let k = k.max(1);
    let (w, h) = (f.rect.w / k, f.rect.h / k);
    let mut out = Film::new(Rect { x: 0, y: 0, w, h }, &["R", "G", "B"]);
    let norm = 1.0 / (k * k) as f32;
    for c in 0..3 {
        let (src, dst) = (&f.channels[c].data, &mut out.channels[c].data);
        for_each_in_blocks(f.rect.w, f.rect.h, k, |d, s| dst[d] += src[s] * norm);
    }
    out
}

pub fn compare(candidate: &Film, reference: &Film) -> Result<Metrics, SizeMismatch> {
    let (cw, ch, rw, rh) = (candidate.rect.w, candidate.rect.h, reference.rect.w, reference.rect.h);
    let mismatch = SizeMismatch { cw, ch, rw, rh };
    if cw % rw != 0 || ch % rh != 0 || cw / rw != ch / rh {
        return Err(mismatch);
    }
    let f = (cw / rw) as usize;
    let (c, bad) = rgb_planes(candidate);
    let (r, _) = rgb_planes(reference);
    let mut x = vec![[0.0f64; 3]; r.len()];
    for_each_in_blocks(cw, ch, f as u32, |d, s| {
        for k in 0..3 {
            x[d][k] += c[s][k] / (f * f) as f64;
        }
    });
    let n = (r.len() * 3) as f64;
    let (mut se, mut rel, mut lx, mut lr) = (0.0, 0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(&r) {
        for k in 0..3 {
            let d = a[k] - b[k];
            se += d * d;
            rel += relmse_term(a[k], b[k]);
        }
        lx += luminance([a[0] as f32, a[1] as f32, a[2] as f32]) as f64;
        lr += luminance([b[0] as f32, b[1] as f32, b[2] as f32]) as f64;
    }
    Ok(Metrics { rmse: (se / n).sqrt(), relmse: rel / n, mean_lum_ratio: lx / lr.max(1e-30), nonfinite_pixels: bad })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_images_score_zero_and_downsampling_is_exact() {
        let mut r = Film::new(Rect { x: 0, y: 0, w: 2, h: 2 }, &["R", "G", "B"]);
        for c in &mut r.channels {
            c.data = vec![1.0, 2.0, 3.0, 4.0];
        }
        let m = compare(&r, &r).unwrap();
        assert_eq!((m.rmse, m.relmse, m.mean_lum_ratio), (0.0, 0.0, 1.0));
        let mut big = Film::new(Rect { x: 0, y: 0, w: 4, h: 4 }, &["R", "G", "B"]);
        for c in &mut big.channels {
            for y in 0..4 {
                for x in 0..4 {
                    c.data[y * 4 + x] = [1.0, 2.0, 3.0, 4.0][(y / 2) * 2 + x / 2];
                }
            }
        }
        assert_eq!(compare(&big, &r).unwrap().relmse, 0.0);
        let mut off = r.clone();
        off.channels[0].data[0] = 2.0;
        let m = compare(&off, &r).unwrap();
        assert!((m.relmse - (1.0 / 1.01) / 12.0).abs() < 1e-12);
        assert!(compare(&Film::new(Rect { x: 0, y: 0, w: 3, h: 2 }, &["R", "G", "B"]), &r).is_err());
    }
}
