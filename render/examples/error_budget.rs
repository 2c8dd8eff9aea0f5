//! Error budget of a render setting: relMSE against `tests/ref` at full resolution and after an
//! 8×8 box downsample (the scale of tile-sized blotches), per seed and for the mean of the
//! seeds, with the wall time, the CPU time and the work per pixel (rays, cache points
//! projected). `docs/HEMICACHE.md` quotes its output.
//!
//!     cargo run --release -p hemifarm-render --example error_budget -- SCENES SEEDS VARIANT...
//!
//! SCENES is comma-separated (room,hall,...), SEEDS the number of independent seeds, and each
//! VARIANT a comma-separated list of key=value over the defaults of `--method hemicache` at
//! 256×256: method=path|hemicache, spp, shadow (shadow rays), cellpaths, cap (cache capacity),
//! tile, cz, cphi, interleave, refresh, refine (refine_every), strat=0|1 (stratify_interleave),
//! guard=none|plane|visibility|occlusion, supercell, share=0|1 (shared hemispheres),
//! reuse=paper|control|restir (anything else is refused), pass (a pass
//! index instead of seeds: the seeds then become passes 0..SEEDS of seed 0). `default` is the
//! defaults. The last column, `var_of_mean`, is the variance of the seeds' mean from their
//! scatter, normalised like relMSE: `relmse_of_mean` minus it minus the reference's own noise
//! (`tests/ref/meta.json`, halves_relmse / 4) is the method's squared bias.

use hemifarm_render::film::Film;
use hemifarm_render::image_metrics::{box_downsample, compare};
use hemifarm_render::settings::ReuseGuard;
use hemifarm_render::{LoadOptions, Method, RenderSettings, Scene};
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: error_budget SCENES SEEDS VARIANT...");
        std::process::exit(2);
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let seeds: u32 = args[1].parse().expect("SEEDS must be a number");
    println!(
        "scene,variant,seconds_per_render,cpu_seconds_per_render,rays_per_px,points_per_px,relmse_mean_of_renders,relmse8_mean_of_renders,lum_ratio_min,lum_ratio_max,relmse_of_mean,relmse8_of_mean,var_of_mean"
    );
    for name in args[0].split(',') {
        let scene = Scene::load(&root.join(format!("tests/scenes/{name}.gltf")), &LoadOptions::default()).expect("scene");
        let reference = Film::read_exr(&root.join(format!("tests/ref/{name}.exr"))).expect("reference");
        let ref8 = box_downsample(&reference, 8);
        for variant in &args[2..] {
            let (settings, tile, by_pass) = parse(variant);
            let mut sum: Option<Film> = None;
            let mut sum_sq: Vec<Vec<f64>> = vec![Vec::new(); 3];
            let (mut cpu, mut rays, mut points) = (0.0, 0.0, 0.0);
            let (mut secs, mut rel, mut rel8, mut lmin, mut lmax) = (0.0, 0.0, 0.0, f64::MAX, f64::MIN);
            for k in 0..seeds {
                let (s, pass) = if by_pass { (settings.clone(), k) } else { (RenderSettings { seed: k as u64, ..settings.clone() }, 0) };
                let (t, c0) = (Instant::now(), cpu_seconds());
                let frame = hemifarm_render::render_pass(
                    &scene,
                    &s,
                    &hemifarm_render::FrameOptions { threads: 0, tile_size: tile, reverse_order: false },
                    pass,
                    &|_, _| {},
                )
                .expect("render");
                secs += t.elapsed().as_secs_f64();
                cpu += cpu_seconds() - c0;
                rays += frame.stats.rays.total() as f64 / frame.stats.pixels as f64;
                points += frame.stats.points_projected_per_pixel();
                let m = compare(&frame.film, &reference).unwrap();
                let m8 = compare(&box_downsample(&frame.film, 8), &ref8).unwrap();
                rel += m.relmse;
                rel8 += m8.relmse;
                lmin = lmin.min(m.mean_lum_ratio);
                lmax = lmax.max(m.mean_lum_ratio);
                let rgb = box_downsample(&frame.film, 1);
                for c in 0..3 {
                    let d = &rgb.channels[c].data;
                    if sum_sq[c].is_empty() {
                        sum_sq[c] = vec![0.0; d.len()];
                    }
                    for (a, b) in sum_sq[c].iter_mut().zip(d) {
                        *a += (*b as f64) * (*b as f64);
                    }
                }
                match &mut sum {
                    None => sum = Some(rgb),
                    Some(acc) => {
                        for c in 0..3 {
                            for (a, b) in acc.channels[c].data.iter_mut().zip(&rgb.channels[c].data) {
                                *a += b;
                            }
                        }
                    }
                }
            }
            let mut mean = sum.unwrap();
            for c in &mut mean.channels {
                c.data.iter_mut().for_each(|v| *v /= seeds as f32);
            }
            let mm = compare(&mean, &reference).unwrap();
            // The variance of the mean, normalised as relMSE is, from the seeds' scatter: what
            // relmse_of_mean would be without bias (and without the reference's own noise).
            let n_seeds = seeds as f64;
            let mut var_norm = 0.0;
            for c in 0..3 {
                for (i, m) in mean.channels[c].data.iter().enumerate() {
                    let m = *m as f64;
                    let var = ((sum_sq[c][i] / n_seeds - m * m) * n_seeds / (n_seeds - 1.0).max(1.0)).max(0.0);
                    let r = reference.channels[c].data[i] as f64;
                    var_norm += var / n_seeds / (r * r + 0.01);
                }
            }
            let var_norm = var_norm / (3 * mean.channels[0].data.len()) as f64;
            let mm8 = compare(&box_downsample(&mean, 8), &ref8).unwrap();
            let n = seeds as f64;
            println!(
                "{name},{variant},{:.3},{:.3},{:.1},{:.0},{:.5},{:.6},{lmin:.4},{lmax:.4},{:.5},{:.6},{var_norm:.6}",
                secs / n,
                cpu / n,
                rays / n,
                points / n,
                rel / n,
                rel8 / n,
                mm.relmse,
                mm8.relmse
            );
        }
    }
}

fn parse(variant: &str) -> (RenderSettings, u32, bool) {
    let mut s = RenderSettings { width: Some(256), height: Some(256), method: Method::Hemicache, ..Default::default() };
    let mut tile = 32;
    let mut by_pass = false;
    for kv in variant.split(',').filter(|kv| *kv != "default") {
        let (k, v) = kv.split_once('=').unwrap_or_else(|| panic!("{kv}: want key=value"));
        let n = || v.parse::<u32>().unwrap_or_else(|_| panic!("{kv}: not a number"));
        match k {
            "method" => s.method = if v == "path" { Method::Path } else { Method::Hemicache },
            "spp" => s.spp = Some(n()),
            "shadow" => s.shadow_rays = n(),
            "cellpaths" => s.cell_paths = n(),
            "cap" => s.cache_capacity = Some(n()),
            "tile" => tile = n(),
            "cz" => s.cells_z = n(),
            "cphi" => s.cells_phi = n(),
            "interleave" => s.interleave = n(),
            "refresh" => s.refresh = v.parse().unwrap(),
            "refine" => s.refine_every = n(),
            "strat" => s.stratify_interleave = v == "1",
            "guard" => {
                s.reuse_guard = match v {
                    "none" => ReuseGuard::None,
                    "plane" => ReuseGuard::Plane,
                    "occlusion" => ReuseGuard::Occlusion,
                    _ => ReuseGuard::Visibility,
                }
            }
            "supercell" => s.supercell = n(),
            "share" => s.share_hemispheres = v == "1",
            "pass" => by_pass = v == "1",
            "reuse" => s.reuse = serde_json::from_value(serde_json::json!(v)).unwrap_or_else(|_| panic!("unknown reuse={v}")),
            _ => panic!("unknown key {k}"),
        }
    }
    (s, tile, by_pass)
}

/// CPU seconds (user + system) this process has used, from /proc/self/stat: on a shared
/// machine wall time measures the other processes' load as much as this one's work.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}
