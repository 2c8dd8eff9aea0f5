//! `hemifarm bench --only-flicker`: how much each integrator flickers on the animated scenes
//! (docs/ANIMATION.md): frames 12–15 of `room_camera_move` and `room_moving_cube` at 32² (one
//! tile) and 128² (16 tiles), the hemicache at its default against path tracing at equal time,
//! each against a 1024-spp path reference with its own seed. Reported per run: seconds per
//! frame, the relMSE of the frame-to-frame difference against the reference's, the share of
//! static pixels and their temporal variance, and the error on what moves: relMSE against the
//! reference over the pixels whose first hit changed from the frame before (the moving node's
//! pixels, where it is and where it was — where ghosting shows), found from the reference's
//! albedo and normal features, so they follow the geometry, not the light. `room_moving_light`
//! moves only a light: no pixel's geometry changes, and its whole image is lit anew each frame.
//! A measurement, so it lives in the bench (it was an ignored test that asserted nothing).

use anyhow::{Context, Result};
use hemifarm_render::denoise::aux::AUX_CHANNELS;
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::relmse_term;
use hemifarm_render::{FrameOptions, FrameTime, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// relMSE of the candidate's frame-to-frame difference against the reference's, over
/// pixels × channels and consecutive pairs: mean((ΔF − ΔR)² / (ΔR² + 0.01)).
fn difference_relmse(cand: &[Film], reference: &[Film]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for k in 1..cand.len() {
        for c in 0..3 {
            let (f0, f1) = (&cand[k - 1].channels[c].data, &cand[k].channels[c].data);
            let (r0, r1) = (&reference[k - 1].channels[c].data, &reference[k].channels[c].data);
            for i in 0..f0.len() {
                sum += relmse_term((f1[i] - f0[i]) as f64, (r1[i] - r0[i]) as f64);
                n += 1;
            }
        }
    }
    sum / n as f64
}

/// Pixels whose reference value stays within 2% (+0.002 absolute) of its mean over the frames:
/// nothing moves in them, so any change there is noise.
fn static_pixels(reference: &[Film]) -> Vec<usize> {
    let px = reference[0].rect.area();
    (0..px)
        .filter(|&i| {
            (0..3).all(|c| {
                let v: Vec<f64> = reference.iter().map(|f| f.channels[c].data[i] as f64).collect();
                let m = v.iter().sum::<f64>() / v.len() as f64;
                v.iter().all(|x| (x - m).abs() <= 0.02 * m + 0.002)
            })
        })
        .collect()
}

/// Temporal variance of the static pixels relative to the reference's mean there:
/// mean over pixels × channels of var_k(F) / (mean_k(R)² + 0.01).
fn static_temporal_variance(cand: &[Film], reference: &[Film], pixels: &[usize]) -> f64 {
    let mut sum = 0.0;
    for &i in pixels {
        for c in 0..3 {
            let v: Vec<f64> = cand.iter().map(|f| f.channels[c].data[i] as f64).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64;
            let r = reference.iter().map(|f| f.channels[c].data[i] as f64).sum::<f64>() / reference.len() as f64;
            sum += var / (r * r + 0.01);
        }
    }
    sum / (3 * pixels.len()).max(1) as f64
}

/// Per frame k ≥ 1, the pixels whose first-hit features (albedo, normal) changed from frame
/// k − 1 by more than 0.02: where a moving node is or was.
fn moving_pixels(reference: &[Film]) -> Vec<Vec<usize>> {
    let feats: Vec<Vec<&[f32]>> = reference.iter().map(|f| AUX_CHANNELS.iter().map(|n| f.channel(n).unwrap_or(&[])).collect()).collect();
    (1..reference.len())
        .map(|k| {
            (0..reference[k].rect.area())
                .filter(|&i| feats[k].iter().zip(&feats[k - 1]).any(|(a, b)| a.len() > i && b.len() > i && (a[i] - b[i]).abs() > 0.02))
                .collect()
        })
        .collect()
}

/// relMSE against the reference over each frame's moving pixels (frames 1..), pooled; NaN
/// when nothing moved.
fn moving_relmse(cand: &[Film], reference: &[Film], moving: &[Vec<usize>]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (k, px) in moving.iter().enumerate() {
        for &i in px {
            for c in 0..3 {
                sum += relmse_term(cand[k + 1].channels[c].data[i] as f64, reference[k + 1].channels[c].data[i] as f64);
                n += 1;
            }
        }
    }
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

fn render_frames(dir: &Path, name: &str, frames: &[u32], s: &RenderSettings) -> Result<(Vec<Film>, f64)> {
    let t0 = Instant::now();
    let opts = FrameOptions::default();
    let mut films = Vec::with_capacity(frames.len());
    for &f in frames {
        let path = dir.join(name);
        let scene = Scene::load_frame(&path, &LoadOptions::default(), FrameTime::frame(f))
            .with_context(|| format!("{} frame {f}", path.display()))?;
        films.push(render_frame(&scene, s, &opts, &|_, _| {})?.film);
    }
    Ok((films, t0.elapsed().as_secs_f64() / frames.len() as f64))
}

/// The flicker table (Markdown) for the animated scenes in `dir`.
pub fn table(dir: &Path) -> Result<String> {
    let mut out = String::new();
    let frames: Vec<u32> = (12..16).collect();
    let ref_spp = 1024;
    let _ = writeln!(
        out,
        "| scene | size | method | spp | s/frame | difference relMSE | static pixels | static temporal variance | moving pixels | relMSE on moving pixels |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|");
    // 32² is one tile (the hemicache's worst case: any change reshuffles the whole frame's
    // walk); 128² is 16 tiles, where a frame's still tiles are walked as before.
    for size in [32, 128] {
        for name in ["room_camera_move.gltf", "room_moving_cube.gltf", "room_moving_light.gltf"] {
            let base = RenderSettings { width: Some(size), height: Some(size), ..Default::default() };
            // The reference's own seed: with the candidates' seed 0 its first samples would be
            // path's own, which would flatter path's error against it.
            let reference_settings = RenderSettings { spp: Some(ref_spp), seed: 1_000_003, ..base.clone() };
            let (reference, _) = render_frames(dir, name, &frames, &reference_settings)?;
            let stat = static_pixels(&reference);
            let moving = moving_pixels(&reference);
            let moving_pct = 100.0 * moving.iter().map(Vec::len).sum::<usize>() as f64 / (moving.len() * (size * size) as usize) as f64;
            let hemi = RenderSettings { method: Method::Hemicache, ..base.clone() };
            let (h, h_time) = render_frames(dir, name, &frames, &hemi)?;
            // Equal time: path's spp from a calibration run at 16 spp, scaled to hemicache's time.
            let (_, t16) = render_frames(dir, name, &frames[..2], &RenderSettings { spp: Some(16), ..base.clone() })?;
            let path_spp = ((16.0 * h_time / t16).round() as u32).max(1);
            let (p, p_time) = render_frames(dir, name, &frames, &RenderSettings { spp: Some(path_spp), ..base.clone() })?;
            let scene = name.trim_end_matches(".gltf");
            let pct = 100.0 * stat.len() as f64 / (size * size) as f64;
            for (label, films, spp, t) in [("path", &p, path_spp, p_time), ("hemicache", &h, hemi.spp(), h_time)] {
                let _ = writeln!(
                    out,
                    "| {scene} | {size}² | {label} | {spp} | {t:.2} | {:.4} | {pct:.0}% | {:.2e} | {moving_pct:.0}% | {} |",
                    difference_relmse(films, &reference),
                    static_temporal_variance(films, &reference, &stat),
                    crate::readings::sig(moving_relmse(films, &reference, &moving), 3)
                );
            }
            let _ = writeln!(
                out,
                "| {scene} | {size}² | reference path | {ref_spp} | | 0 | {pct:.0}% | {:.2e} | {moving_pct:.0}% | 0 |",
                static_temporal_variance(&reference, &reference, &stat)
            );
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemifarm_render::Rect;

    /// A 2×1 film: R, G, B all `rgb[i]` and albedo.R `albedo[i]` at pixel i, other features 0.
    fn film(rgb: [f32; 2], albedo: [f32; 2]) -> Film {
        let mut names = vec!["R", "G", "B"];
        names.extend(AUX_CHANNELS);
        let mut f = Film::new(Rect { x: 0, y: 0, w: 2, h: 1 }, &names);
        for x in 0..2 {
            for c in 0..3 {
                f.set(c, x, 0, rgb[x as usize]);
            }
            f.set(3, x, 0, albedo[x as usize]);
        }
        f
    }

    #[test]
    fn moving_pixels_follow_the_features_and_their_error_is_scored_there_alone() {
        // Pixel 1's first hit changes between the frames (its albedo); pixel 0's only brightens
        // (a light moved): only pixel 1 is moving.
        let reference = [film([1.0, 1.0], [0.5, 0.5]), film([2.0, 1.0], [0.5, 0.9])];
        let moving = moving_pixels(&reference);
        assert_eq!(moving, vec![vec![1]]);
        // A candidate wrong by 0.5 on pixel 1 of frame 1 and by 3 on pixel 0 (not moving).
        let cand = [film([1.0, 1.0], [0.5, 0.5]), film([5.0, 1.5], [0.5, 0.9])];
        let e = moving_relmse(&cand, &reference, &moving);
        assert!((e - 0.25 / 1.01).abs() < 1e-6, "{e}");
        assert!(moving_relmse(&cand, &reference, &[vec![]]).is_nan(), "nothing moved: no score");
    }
}
