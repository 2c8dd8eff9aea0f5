//! What OIDN costs per frame size, for `--time-limit` with `--denoise`
//! ([`hemifarm_render::denoise::reserve_seconds`] holds this much back): the room rendered by
//! path tracing at 1 spp at each size, denoised R times by the cached pipeline
//! (`denoise_film`) and R times by a pipeline built for each call (`denoise_film_uncached`,
//! what every denoise cost before the cache), alternating, best and worst wall seconds and
//! the mean CPU seconds of each kept; the reserve the renderer would hold back beside them.
//!
//!   cargo run --release -p hemifarm-render --example denoise_cost -- [THREADS] [R]
//!
//! Needs OIDN (tools/oidn/install.sh or HEMIFARM_OIDN_LIB). Prints the load average: OIDN's
//! time on a shared machine varies with the other processes.

use hemifarm_render::denoise;
use hemifarm_render::{FrameOptions, LoadOptions, Method, RenderSettings, Scene, render_frame};
use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let threads: usize = args.first().map(|v| v.parse().expect("THREADS")).unwrap_or(2);
    let reps: u32 = args.get(1).map(|v| v.parse().expect("R")).unwrap_or(3);
    denoise::check_available()?;
    let load = || std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string();
    println!("{threads} threads, {reps} denoises per size; load average at start: {}", load());
    println!(
        "| size | pixels | cached s best | cached s worst | cached CPU s | uncached s best | uncached s worst | uncached CPU s | reserve s |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let scene = Scene::load(&root.join("tests/scenes/room.gltf"), &LoadOptions::default())?;
    for (w, h) in [(64, 64), (256, 256), (512, 512), (1280, 720)] {
        let s = RenderSettings { width: Some(w), height: Some(h), method: Method::Path, spp: Some(1), ..Default::default() };
        let frame = render_frame(&scene, &s, &FrameOptions { threads, tile_size: 32, reverse_order: false }, &|_, _| {})?;
        // Build the cached pipeline for this size first: its one-off cost is what caching saves.
        denoise::denoise_film(&mut frame.film.clone(), threads)?;
        let mut cached = Timing::default();
        let mut uncached = Timing::default();
        for _ in 0..reps {
            uncached.time(|| denoise::denoise_film_uncached(&mut frame.film.clone(), threads, Default::default()))?;
            cached.time(|| denoise::denoise_film(&mut frame.film.clone(), threads))?;
        }
        let px = w as u64 * h as u64;
        println!(
            "| {w}×{h} | {px} | {} | {} | {:.3} |",
            cached.cells(reps),
            uncached.cells(reps),
            denoise::reserve_seconds(px, Default::default())
        );
    }
    println!("load average at end: {}", load());
    Ok(())
}

/// Best and worst wall seconds and total CPU seconds of the process over repeated denoises.
struct Timing {
    best: f64,
    worst: f64,
    cpu: f64,
}

impl Default for Timing {
    fn default() -> Timing {
        Timing { best: f64::MAX, worst: 0.0, cpu: 0.0 }
    }
}

impl Timing {
    fn time(&mut self, f: impl FnOnce() -> Result<(), denoise::DenoiseError>) -> Result<(), denoise::DenoiseError> {
        let (c, t) = (cpu_seconds(), Instant::now());
        f()?;
        let dt = t.elapsed().as_secs_f64();
        self.cpu += cpu_seconds() - c;
        self.best = self.best.min(dt);
        self.worst = self.worst.max(dt);
        Ok(())
    }

    fn cells(&self, reps: u32) -> String {
        format!("{:.3} | {:.3} | {:.3}", self.best, self.worst, self.cpu / reps.max(1) as f64)
    }
}

/// User + system CPU seconds of this process (/proc/self/stat fields 14 and 15, in clock
/// ticks of 1/100 s on Linux); 0 where /proc is missing.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<f64> = after.split_whitespace().filter_map(|v| v.parse().ok()).collect();
    // After the ")" field 3 (state) is not numeric, so utime and stime are at 10 and 11.
    f.get(10).zip(f.get(11)).map(|(u, s)| (u + s) / 100.0).unwrap_or(0.0)
}
