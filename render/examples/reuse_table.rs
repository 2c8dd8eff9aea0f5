//! Issue 20's comparison in one run per scene: path + OIDN against the hemicache's reuse rules
//! (`--reuse paper` at its defaults, `--reuse control` and `--reuse restir` at several spp),
//! noisy and denoised,
//! against the shipped Mitsuba references. Per run: wall seconds of the render and of the
//! denoise, relMSE at full resolution and after an 8×8 box downsample, mean-luminance ratio.
//! Then, per target relMSE (denoised, full resolution), the cheapest run of each method that
//! reaches it (`>` when none does), its seconds (render + denoise) and its 8×8 relMSE. Last,
//! where each run's time went (issue 20 item 3): the renderer's own counters, summed over
//! threads — rays per sample by kind, hemispheres (first diffuse hits), cells traced, and the
//! seconds of tracing (paths, direct light), of projection (`paper`: cache points onto cells;
//! `restir`: the resampling phase with its shadow rays) and the rest.
//!
//!   cargo run --release -p hemifarm-render --example reuse_table -- [--size W,H] [--threads N] [--reps R]
//!       [--methods path,control,restir,restir-s1,own,paper,paper-8x16] SCENE...
//!
//! Needs OIDN (tools/oidn/install.sh or HEMIFARM_OIDN_LIB). Methods are run alternately
//! within a scene (all spp of one method follow each other, methods interleaved by spp rank)
//! and each run is timed R times (default 2), the best kept, so a loaded machine's noise
//! favours no method. The load average is printed at the start and the end.

use hemifarm_render::denoise;
use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::settings::Reuse;
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::path::PathBuf;
use std::time::Instant;

struct Run {
    label: String,
    spp: u32,
    render: f64,
    denoise: f64,
    /// relMSE full / 8×8 / mean-luminance ratio, noisy then denoised.
    noisy: (f64, f64, f64),
    denoised: (f64, f64, f64),
    stats: hemifarm_render::stats::RenderStats,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut take = |flag: &str| -> Option<String> {
        let i = args.iter().position(|a| a == flag)?;
        let v = args.get(i + 1).cloned();
        args.drain(i..(i + 2).min(args.len()));
        v
    };
    let size: Vec<u32> = take("--size").unwrap_or("256,256".into()).split(',').map(|v| v.parse().expect("--size W,H")).collect();
    let threads: usize = take("--threads").map(|v| v.parse().expect("--threads N")).unwrap_or(2);
    let reps: u32 = take("--reps").map(|v| v.parse().expect("--reps R")).unwrap_or(2);
    let only: Option<Vec<String>> = take("--methods").map(|v| v.split(',').map(|m| m.replace('-', " ")).collect());
    let lib = denoise::check_available()?;
    println!("OIDN {} from {}, {threads} threads, {}x{}, best of {reps}", lib.version()?, lib.path.display(), size[0], size[1]);
    let load = || std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string();
    println!("load average at start: {}", load());
    let methods: Vec<(&str, Vec<RenderSettings>)> = {
        let base = RenderSettings { width: Some(size[0]), height: Some(size[1]), ..Default::default() };
        let path = |spp| RenderSettings { method: Method::Path, spp: Some(spp), ..base.clone() };
        let control = |spp| RenderSettings { method: Method::Hemicache, reuse: Reuse::Control, spp: Some(spp), ..base.clone() };
        let restir = |spp| RenderSettings { method: Method::Hemicache, reuse: Reuse::Restir, spp: Some(spp), ..base.clone() };
        let paper = |spp| RenderSettings { method: Method::Hemicache, spp: Some(spp), ..base.clone() };
        // The paper's rule at its cheapest useful pass: 1 spp on an 8×16 hemisphere.
        let coarse = |spp| RenderSettings { cells_z: 8, cells_phi: 16, ..paper(spp) };
        vec![
            ("path", [1, 2, 4, 8, 16].map(path).to_vec()),
            ("control", [1, 2, 4, 8, 16].map(control).to_vec()),
            ("restir", [1, 2, 4, 8, 16].map(restir).to_vec()),
            // restir with one shadow ray per light and sample (`--shadow-rays 1`), the path
            // tracer's direct-light budget instead of the hemicache's ten per pixel.
            ("restir s1", [1, 2, 4, 8, 16].map(|spp| RenderSettings { shadow_rays: 1, ..restir(spp) }).to_vec()),
            // restir with no neighbours, draw for draw (control with an empty cache: g = H = 0,
            // α = 0): what the resampling adds over the same direct light and own bounce.
            ("own", [4, 16].map(|spp| RenderSettings { cache_capacity: Some(0), ..control(spp) }).to_vec()),
            ("paper", [1, 8].map(paper).to_vec()),
            ("paper 8x16", [1, 2].map(coarse).to_vec()),
        ]
    };
    let methods: Vec<_> = methods.into_iter().filter(|(m, _)| only.as_ref().is_none_or(|o| o.iter().any(|n| n == m))).collect();
    if methods.is_empty() {
        return Err("--methods names none of path, control, restir, restir-s1, own, paper, paper-8x16".into());
    }
    for name in &args {
        let scene = Scene::load(&root.join(format!("tests/scenes/{name}.gltf")), &LoadOptions::default())?;
        let reference = Film::read_exr(&root.join(format!("tests/ref/{name}.exr")))?;
        let reference = if reference.rect.w == size[0] { reference } else { box_downsample(&reference, reference.rect.w / size[0]) };
        let ref8 = box_downsample(&reference, 8);
        let score = |f: &Film| -> (f64, f64, f64) {
            let m = compare(f, &reference).expect("same size");
            (m.relmse, compare(&box_downsample(f, 8), &ref8).expect("same size").relmse, m.mean_lum_ratio)
        };
        let mut runs: Vec<Run> = Vec::new();
        let rank = methods.iter().map(|m| m.1.len()).max().unwrap_or(0);
        for i in 0..rank {
            for (label, list) in &methods {
                let Some(s) = list.get(i) else { continue };
                let (mut best, mut best_dn, mut film, mut stats) = (f64::MAX, f64::MAX, None, Default::default());
                for _ in 0..reps {
                    let t = Instant::now();
                    let frame = render_frame(&scene, s, &FrameOptions { threads, tile_size: 32, reverse_order: false }, &|_, _| {})?;
                    best = best.min(t.elapsed().as_secs_f64());
                    let mut den = frame.film.clone();
                    let t = Instant::now();
                    denoise::denoise_film(&mut den, threads)?;
                    best_dn = best_dn.min(t.elapsed().as_secs_f64());
                    film = Some((frame.film, den));
                    stats = frame.stats;
                }
                let (noisy, den) = film.expect("reps >= 1");
                runs.push(Run {
                    label: label.to_string(),
                    spp: s.spp(),
                    render: best,
                    denoise: best_dn,
                    noisy: score(&noisy),
                    denoised: score(&den),
                    stats,
                });
            }
        }
        println!("\n### {name}\n");
        println!(
            "| method | spp | render s | denoise s | relMSE noisy | relMSE denoised | 8×8 noisy | 8×8 denoised | lum noisy | lum denoised |"
        );
        println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for r in &runs {
            println!(
                "| {} | {} | {:.3} | {:.3} | {:.5} | {:.5} | {:.6} | {:.6} | {:.4} | {:.4} |",
                r.label, r.spp, r.render, r.denoise, r.noisy.0, r.denoised.0, r.noisy.1, r.denoised.1, r.noisy.2, r.denoised.2
            );
        }
        println!("\n| target (denoised) | method | cheapest run reaching it | seconds (render + denoise) | 8×8 relMSE there | lum there |");
        println!("|---:|---|---|---:|---:|---:|");
        for target in [0.01, 0.003, 0.001] {
            for (label, _) in &methods {
                let hit = runs
                    .iter()
                    .filter(|r| r.label == *label && r.denoised.0 <= target)
                    .min_by(|a, b| (a.render + a.denoise).total_cmp(&(b.render + b.denoise)));
                match hit {
                    Some(r) => println!(
                        "| {target} | {label} | {} spp | {:.3} | {:.6} | {:.4} |",
                        r.spp,
                        r.render + r.denoise,
                        r.denoised.1,
                        r.denoised.2
                    ),
                    None => println!("| {target} | {label} | > largest run | — | — | — |"),
                }
            }
        }
        print_breakdown(&runs);
    }
    println!("\nload average at end: {}", load());
    Ok(())
}

/// Where each run's time went: the renderer's counters (CPU seconds summed over threads).
fn print_breakdown(runs: &[Run]) {
    println!(
        "\n| method | spp | rays/sample camera | bounce | path | shadow | hemispheres | cells traced | tracing s | projection s | other s |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in runs {
        let (st, n) = (&r.stats, r.stats.samples.max(1) as f64);
        println!(
            "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {:.3} | {:.3} | {:.3} |",
            r.label,
            r.spp,
            st.rays.camera as f64 / n,
            st.rays.hemisphere as f64 / n,
            st.rays.path as f64 / n,
            st.rays.shadow as f64 / n,
            st.hemispheres,
            st.cells_traced,
            st.tracing_seconds,
            st.projection_seconds,
            st.other_seconds
        );
    }
}
