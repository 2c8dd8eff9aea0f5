//! The table in docs/DENOISE.md: path + OIDN and hemicache + OIDN at 256×256 against the
//! shipped Mitsuba references (relMSE at full resolution and after an 8×8 box downsample,
//! mean-luminance ratio), noisy and denoised, with render and denoise times.
//!
//!   cargo run --release -p hemifarm-render --example denoise_table [SCENE...]
//!
//! Needs OIDN (tools/oidn/install.sh or HEMIFARM_OIDN_LIB). Threads: all cores. Wall times
//! depend on the machine's load (printed with the table); the process CPU seconds (Linux
//! /proc/self/stat) much less so, and on an idle machine wall ≈ CPU / cores.

use hemifarm_render::denoise;
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{Metrics, box_downsample, compare};
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scenes: Vec<String> = if args.is_empty() { ["room", "cornell", "hall"].map(String::from).to_vec() } else { args };
    let lib = denoise::check_available()?;
    println!("OIDN {} from {}", lib.version()?, lib.path.display());
    if let Ok(l) = std::fs::read_to_string("/proc/loadavg") {
        println!("load average at start: {}", l.trim());
    }
    println!();
    println!(
        "| scene | method | spp | render s (CPU s) | denoise s (CPU s) | relMSE noisy | relMSE denoised | 8×8 noisy | 8×8 denoised | mean-lum ratio noisy | mean-lum ratio denoised |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for name in &scenes {
        let scene = Scene::load(&root.join(format!("tests/scenes/{name}.gltf")), &LoadOptions::default())?;
        let reference = Film::read_exr(&root.join(format!("tests/ref/{name}.exr")))?;
        let ref8 = box_downsample(&reference, 8);
        for (method, spps) in [(Method::Path, [1, 4, 16]), (Method::Hemicache, [1, 2, 8])] {
            for spp in spps {
                let s = RenderSettings { width: Some(256), height: Some(256), method, spp: Some(spp), ..Default::default() };
                let c0 = cpu_seconds();
                let frame = render_frame(&scene, &s, &FrameOptions::default(), &|_, _| {})?;
                let c1 = cpu_seconds();
                let mut den = frame.film.clone();
                let t = Instant::now();
                denoise::denoise_film(&mut den, 0)?;
                let dt = t.elapsed().as_secs_f64();
                let c2 = cpu_seconds();
                let m = |f: &Film| -> Result<(Metrics, Metrics), Box<dyn std::error::Error>> {
                    Ok((compare(f, &reference)?, compare(&box_downsample(f, 8), &ref8)?))
                };
                let ((n, n8), (d, d8)) = (m(&frame.film)?, m(&den)?);
                println!(
                    "| {name} | {} | {spp} | {:.2} ({:.2}) | {:.2} ({:.2}) | {:.5} | {:.5} | {:.6} | {:.6} | {:.4} | {:.4} |",
                    method.name(),
                    frame.seconds,
                    c1 - c0,
                    dt,
                    c2 - c1,
                    n.relmse,
                    d.relmse,
                    n8.relmse,
                    d8.relmse,
                    n.mean_lum_ratio,
                    d.mean_lum_ratio
                );
            }
        }
    }
    if let Ok(l) = std::fs::read_to_string("/proc/loadavg") {
        println!("\nload average at end: {}", l.trim());
    }
    Ok(())
}

/// User + system CPU seconds of this process so far (0 where /proc is missing).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // Linux reports in USER_HZ, 100 on every mainstream architecture.
    (ticks(11) + ticks(12)) / 100.0
}
