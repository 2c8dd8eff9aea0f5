//! Does the per-pixel variance of progressive passes help OIDN? The table in docs/DENOISE.md
//! ("Using the passes' variance"): at 256×256 against the shipped Mitsuba references, each
//! method rendered in one pass and in 4 passes of a quarter of the samples (same total spp,
//! so the same cost), then denoised by OIDN as `hemifarm render --denoise` does, and — with
//! passes — the denoised image with the denoiser's change per pixel limited to k standard
//! deviations of the pixel's estimated noise (σ² = the `variance` channel, the variance of the
//! passes' mean): where OIDN moves a pixel much further than its noise explains, it is
//! removing signal, not noise.
//!
//!   cargo run --release -p hemifarm-render --example denoise_variance [SCENE...]
//!
//! Needs OIDN (tools/oidn/install.sh or HEMIFARM_OIDN_LIB). Error columns are deterministic;
//! times depend on the machine's load.

use hemifarm_render::denoise;
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{Metrics, box_downsample, compare};
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scenes: Vec<String> = if args.is_empty() { ["room", "hall", "tiny_light"].map(String::from).to_vec() } else { args };
    let lib = denoise::check_available()?;
    println!("OIDN {} from {}", lib.version()?, lib.path.display());
    if let Ok(l) = std::fs::read_to_string("/proc/loadavg") {
        println!("load average at start: {}", l.trim());
    }
    println!();
    println!("| scene | method | spp × passes | render s | variant | relMSE | 8×8 relMSE | mean-lum ratio |");
    println!("|---|---|---|---|---|---|---|---|");
    for name in &scenes {
        let scene = Scene::load(&root.join(format!("tests/scenes/{name}.gltf")), &LoadOptions::default())?;
        let reference = Film::read_exr(&root.join(format!("tests/ref/{name}.exr")))?;
        let ref8 = box_downsample(&reference, 8);
        let m = |f: &Film| -> Result<(Metrics, Metrics), Box<dyn std::error::Error>> {
            Ok((compare(f, &reference)?, compare(&box_downsample(f, 8), &ref8)?))
        };
        for (method, spp, passes) in [(Method::Path, 4, 1), (Method::Path, 1, 4), (Method::Hemicache, 8, 1), (Method::Hemicache, 2, 4)] {
            let s = RenderSettings {
                width: Some(256),
                height: Some(256),
                method,
                spp: Some(spp),
                passes: (passes > 1).then_some(passes),
                ..Default::default()
            };
            let t = Instant::now();
            let frame = render_frame(&scene, &s, &FrameOptions::default(), &|_, _| {})?;
            let secs = t.elapsed().as_secs_f64();
            let mut den = frame.film.clone();
            denoise::denoise_film(&mut den, 0)?;
            let mut rows = vec![("noisy".to_string(), frame.film.clone()), ("OIDN".to_string(), den.clone())];
            if frame.film.channel("variance").is_some() {
                for k in [1.0f32, 2.0, 4.0] {
                    rows.push((format!("OIDN, change ≤ {k}σ"), clamp_change(&den, k)));
                }
            }
            for (variant, f) in rows {
                let (a, a8) = m(&f)?;
                println!(
                    "| {name} | {} | {spp} × {passes} | {secs:.2} | {variant} | {:.5} | {:.6} | {:.4} |",
                    method.name(),
                    a.relmse,
                    a8.relmse,
                    a.mean_lum_ratio
                );
            }
        }
    }
    if let Ok(l) = std::fs::read_to_string("/proc/loadavg") {
        println!("\nload average at end: {}", l.trim());
    }
    Ok(())
}

/// The denoised film with each channel's change from `noisy.*` limited to ±k·σ, σ² the
/// pixel's `variance` (the variance of the passes' mean, averaged over R, G, B).
fn clamp_change(den: &Film, k: f32) -> Film {
    let var = den.channel("variance").expect("a film with passes has a variance channel").to_vec();
    let mut out = den.clone();
    for (c, noisy) in ["R", "G", "B"].iter().zip(denoise::NOISY_CHANNELS) {
        let raw = den.channel(noisy).expect("a denoised film keeps noisy.*").to_vec();
        let ch = out.channels.iter_mut().find(|ch| ch.name == *c).expect("R, G, B");
        for ((v, &n), &s2) in ch.data.iter_mut().zip(&raw).zip(&var) {
            let lim = k * s2.max(0.0).sqrt();
            *v = n + (*v - n).clamp(-lim, lim);
        }
    }
    out
}
