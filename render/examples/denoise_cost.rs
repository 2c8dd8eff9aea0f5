//! What OIDN costs per frame size, for `--time-limit` with `--denoise`
//! ([`hemifarm_render::denoise::reserve_seconds`] holds this much back): the room rendered by
//! path tracing at 1 spp at each size, denoised R times (best and worst kept), and the
//! reserve the renderer would hold back for that size beside it.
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
    println!("| size | pixels | denoise s best | denoise s worst | reserve s |");
    println!("|---|---:|---:|---:|---:|");
    let scene = Scene::load(&root.join("tests/scenes/room.gltf"), &LoadOptions::default())?;
    for (w, h) in [(64, 64), (256, 256), (512, 512), (1280, 720)] {
        let s = RenderSettings { width: Some(w), height: Some(h), method: Method::Path, spp: Some(1), ..Default::default() };
        let frame = render_frame(&scene, &s, &FrameOptions { threads, tile_size: 32, reverse_order: false }, &|_, _| {})?;
        let (mut best, mut worst) = (f64::MAX, 0.0f64);
        for _ in 0..reps {
            let mut film = frame.film.clone();
            let t = Instant::now();
            denoise::denoise_film(&mut film, threads)?;
            let dt = t.elapsed().as_secs_f64();
            best = best.min(dt);
            worst = worst.max(dt);
        }
        let px = w as u64 * h as u64;
        println!("| {w}×{h} | {px} | {best:.3} | {worst:.3} | {:.3} |", denoise::reserve_seconds(px));
    }
    println!("load average at end: {}", load());
    Ok(())
}
