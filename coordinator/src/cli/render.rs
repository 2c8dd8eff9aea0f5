//! `hemifarm render`: one frame on this machine, no server.

use hemifarm_render::RenderSettings;
use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use hemifarm_render::{FrameOptions, LoadOptions, Scene, render_frame};

#[derive(Args, Debug)]
pub struct RenderCmd {
    /// The scene (.gltf or .glb).
    pub scene: PathBuf,
    /// Output EXR (linear float32 R, G, B plus statistics channels).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    #[command(flatten)]
    pub render: RenderSettings,
    /// Render threads (default: all cores). The image does not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Tile edge in pixels. The path tracer's image does not depend on it; the hemicache's
    /// cache lives per tile, so its image does.
    #[arg(long, default_value_t = 32)]
    pub tile: u32,
    /// Write render statistics (rays by kind, cache behaviour, time split) as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Also write a tone-mapped sRGB PNG.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(cmd: RenderCmd) -> Result<()> {
    let settings = cmd.render.clone();
    settings.validate().map_err(|e| anyhow::anyhow!("invalid settings: {e}"))?;
    if !crate::http::types::TILE_SIZE_RANGE.contains(&cmd.tile) {
        bail!("--tile {} must be within {:?}", cmd.tile, crate::http::types::TILE_SIZE_RANGE);
    }
    let load_start = Instant::now();
    let opts = LoadOptions { camera: settings.camera.map(|c| c as usize), ..Default::default() };
    let scene = Scene::load(&cmd.scene, &opts).with_context(|| format!("cannot render {}", cmd.scene.display()))?;
    for w in &scene.warnings {
        eprintln!("warning: {}: {w}", cmd.scene.display());
    }
    let load_seconds = load_start.elapsed().as_secs_f64();

    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden());
    bar.set_style(
        ProgressStyle::with_template("{spinner} rendering [{bar:40}] {pos}/{len} tiles, {elapsed} elapsed, eta {eta}")
            .unwrap()
            .progress_chars("=> "),
    );
    let started = Instant::now();
    let quiet = cmd.quiet;
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        // Only renders longer than a second get a bar: short ones would just flicker.
        if !quiet && bar.is_hidden() && started.elapsed() > Duration::from_secs(1) {
            bar.set_draw_target(ProgressDrawTarget::stderr());
        }
    };
    let frame_opts = FrameOptions { threads: cmd.threads, tile_size: cmd.tile, reverse_order: false };
    let frame = render_frame(&scene, &settings, &frame_opts, &progress)?;
    bar.finish_and_clear();

    frame.film.write_exr(&cmd.output).with_context(|| format!("cannot write {}", cmd.output.display()))?;
    if let Some(p) = &cmd.preview {
        frame.film.write_preview_png(p).with_context(|| format!("cannot write {}", p.display()))?;
    }
    let (w, h) = (frame.film.rect.w, frame.film.rect.h);
    if let Some(p) = &cmd.stats {
        let mut j = frame.stats.to_json(frame.seconds, w, h, settings.spp(), settings.method.name());
        j["load_seconds"] = serde_json::json!(load_seconds);
        j["triangles"] = serde_json::json!(scene.triangle_count);
        j["threads"] = serde_json::json!(if cmd.threads == 0 { rayon::current_num_threads() } else { cmd.threads });
        j["tile"] = serde_json::json!(cmd.tile);
        j["settings"] = serde_json::to_value(&settings)?;
        std::fs::write(p, serde_json::to_string_pretty(&j)?).with_context(|| format!("cannot write {}", p.display()))?;
    }
    if !cmd.quiet {
        eprintln!(
            "{}: {}x{} {} spp={} in {:.2}s, {:.1} Mrays/s -> {}",
            cmd.scene.display(),
            w,
            h,
            settings.method.name(),
            settings.spp(),
            frame.seconds,
            frame.stats.rays.total() as f64 / frame.seconds.max(1e-9) / 1e6,
            cmd.output.display()
        );
    }
    Ok(())
}
