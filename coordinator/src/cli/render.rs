//! `hemifarm render`: one frame, or a frame range of the scene's animation, on this machine, no
//! server.

use anyhow::{Context, Result, bail};
use clap::Args;
use hemifarm_render::RenderSettings;
use hemifarm_render::frames::{FrameList, frame_path, has_frame_pattern};
use hemifarm_render::integrator::hemicache::temporal::{FrameCarry, carries};
use hemifarm_render::render::{render_frame_carried, repose};
use hemifarm_render::render_to_exr::{render_frame_to_exr, streamable};
use hemifarm_render::{FrameOptions, FrameTime, LoadOptions, Scene, render_frame};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct RenderCmd {
    /// The scene (.gltf or .glb).
    pub scene: PathBuf,
    /// Output EXR (linear float32 R, G, B, statistics channels, and the denoiser's features
    /// albedo.R/G/B and normal.X/Y/Z). With --frames, the last run of `#` in its name becomes the
    /// zero-padded frame number (out_####.exr).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Frames of the scene's animation to render, one EXR each: "1-48", "1-48:2", "1,5,9".
    #[arg(long, conflicts_with = "frame")]
    pub frames: Option<String>,
    /// With --frames: load the scene once per chunk of this many frames of the list and pose
    /// the chunk's other frames from it, rebuilding only what moves (the static geometry's BVH
    /// and each moving mesh's are reused). Changes only the work, never the pixels; 1 loads
    /// every frame (the default 16 is measured in docs/ANIMATION.md).
    #[arg(long = "frame-chunk", default_value_t = 16)]
    pub frame_chunk: u32,
    #[command(flatten)]
    pub render: RenderSettings,
    /// Render threads (default: all cores). The image does not depend on it.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Tile edge in pixels. The path tracer's image does not depend on it; the hemicache's
    /// cache lives per tile, so its image does.
    #[arg(long, default_value_t = crate::limits::DEFAULT_TILE_SIZE)]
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
    cmd.render.validate().map_err(|e| anyhow::anyhow!("invalid settings: {e}"))?;
    if !crate::limits::TILE_SIZE_RANGE.contains(&cmd.tile) {
        bail!("--tile {} must be within {:?}", cmd.tile, crate::limits::TILE_SIZE_RANGE);
    }
    // --denoise: find OIDN before rendering, so a missing library costs no render time.
    if cmd.render.denoise {
        hemifarm_render::denoise::check_available().context("--denoise")?;
    }
    let opts = LoadOptions { camera: cmd.render.camera.map(|c| c as usize), ..Default::default() };
    let Some(list) = &cmd.frames else {
        // One frame (--frame N, or the rest pose) writes exactly -o.
        let (scene, load_seconds) = timed(&cmd.scene, || Scene::load_frame(&cmd.scene, &opts, FrameTime::from_settings(&cmd.render)))?;
        return render_one(&cmd, &scene, load_seconds, &cmd.render, &cmd.output, cmd.preview.as_deref(), cmd.stats.as_deref(), true, None);
    };
    if cmd.frame_chunk == 0 {
        bail!("--frame-chunk must be at least 1");
    }
    let list = FrameList::parse(list).map_err(|e| anyhow::anyhow!("--frames: {e}"))?;
    let outputs = [Some(&cmd.output), cmd.preview.as_ref(), cmd.stats.as_ref()];
    if list.len() > 1 {
        if let Some(p) = outputs.into_iter().flatten().find(|p| !has_frame_pattern(p)) {
            bail!("--frames renders {} frames: {} needs a # run for the frame number (e.g. out_####.exr)", list.len(), p.display());
        }
    }
    // Check every frame against the animation before rendering any; the first frame's scene
    // is then the first one rendered.
    let first = FrameTime { frame: Some(list.frames()[0]), fps: cmd.render.fps };
    let (probe, probe_seconds) = timed(&cmd.scene, || Scene::load_frame(&cmd.scene, &opts, first))?;
    list.check_animation(probe.animation.as_ref()).map_err(|e| anyhow::anyhow!("--frames {}: {e}", cmd.frames.as_deref().unwrap_or("")))?;
    let mut scene = probe;
    // With temporal_chunk, each tile's hemicache is carried from one frame of the list to the next.
    let mut carry = FrameCarry::default();
    for (i, &f) in list.frames().iter().enumerate() {
        // Each frame is rendered exactly as `--frame f` would render it.
        let settings = hemifarm_render::RenderSettings { frame: Some(f), ..cmd.render.clone() };
        let at = FrameTime::from_settings(&settings);
        let load_seconds = if i == 0 {
            probe_seconds
        } else {
            // A chunk's first frame is loaded from the file, the others posed from the frame before.
            let in_chunk = i % cmd.frame_chunk as usize != 0;
            let (next, seconds) = timed(&cmd.scene, || match in_chunk.then(|| scene.repose(at)).flatten() {
                Some(posed) => posed,
                None => Scene::load_frame(&cmd.scene, &opts, at),
            })?;
            scene = next;
            seconds
        };
        let preview = cmd.preview.as_ref().map(|p| frame_path(p, f));
        let stats = cmd.stats.as_ref().map(|p| frame_path(p, f));
        let out = frame_path(&cmd.output, f);
        render_one(&cmd, &scene, load_seconds, &settings, &out, preview.as_deref(), stats.as_deref(), i == 0, Some(&mut carry))?;
    }
    Ok(())
}

/// `load()` and the seconds it took; a failed load names the scene at `path`.
fn timed(path: &std::path::Path, load: impl FnOnce() -> Result<Scene, hemifarm_render::scene::SceneError>) -> Result<(Scene, f64)> {
    let t = Instant::now();
    let scene = load().with_context(|| format!("cannot render {}", path.display()))?;
    Ok((scene, t.elapsed().as_secs_f64()))
}

/// Renders one frame of `settings` to `output` (and the optional preview and statistics).
#[allow(clippy::too_many_arguments)]
fn render_one(
    cmd: &RenderCmd,
    scene: &Scene,
    load_seconds: f64,
    settings: &hemifarm_render::RenderSettings,
    output: &std::path::Path,
    preview: Option<&std::path::Path>,
    stats: Option<&std::path::Path>,
    show_warnings: bool,
    carry: Option<&mut FrameCarry>,
) -> Result<()> {
    if show_warnings {
        for w in &scene.warnings {
            eprintln!("warning: {}: {w}", cmd.scene.display());
        }
    }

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
    let mut denoise_seconds = None;
    let frame = if streamable(settings, &frame_opts) {
        // One pass goes straight into the file a row of tiles at a time (bounded memory), the
        // same bytes; the frame's film keeps only its size.
        let (w, h) = settings.resolve_size(scene);
        let k = preview.map(|_| hemifarm_render::film::preview_factor(w, h));
        let written = render_frame_to_exr(scene, settings, &frame_opts, output, k, &progress)
            .with_context(|| format!("cannot write {}", output.display()))?;
        bar.finish_and_clear();
        if let (Some(p), Some(film)) = (preview, &written.preview) {
            film.write_preview_png(p).with_context(|| format!("cannot write {}", p.display()))?;
        }
        let film = hemifarm_render::film::Film::new(hemifarm_render::Rect { x: 0, y: 0, w, h }, &[]);
        hemifarm_render::Frame::one_pass(film, written.stats, written.seconds)
    } else {
        let mut frame = match carry.filter(|_| carries(settings)) {
            // The chunk's earlier frames, when the carry does not hold them, are posed from this one.
            Some(carry) => render_frame_carried(scene, settings, &frame_opts, carry, &|at| repose(scene, at), &progress)?,
            None => render_frame(scene, settings, &frame_opts, &progress)?,
        };
        bar.finish_and_clear();
        if settings.denoise {
            let t = Instant::now();
            hemifarm_render::denoise::denoise_film_as(&mut frame.film, cmd.threads, settings.denoise_aux).context("--denoise")?;
            denoise_seconds = Some(t.elapsed().as_secs_f64());
        }
        frame.film.write_exr(output).with_context(|| format!("cannot write {}", output.display()))?;
        if let Some(p) = preview {
            frame.film.write_preview_png(p).with_context(|| format!("cannot write {}", p.display()))?;
        }
        frame
    };
    let (w, h) = (frame.film.rect.w, frame.film.rect.h);
    if let Some(p) = stats {
        let mut j = frame.stats.to_json(frame.seconds, w, h, settings.spp(), settings.method.name());
        j["load_seconds"] = serde_json::json!(load_seconds);
        if let Some(d) = denoise_seconds {
            j["denoise_seconds"] = serde_json::json!(d);
        }
        j["triangles"] = serde_json::json!(scene.triangle_count);
        j["threads"] = serde_json::json!(if cmd.threads == 0 { rayon::current_num_threads() } else { cmd.threads });
        j["tile"] = serde_json::json!(cmd.tile);
        j["settings"] = serde_json::to_value(settings)?;
        j["passes"] = serde_json::json!(frame.passes);
        j["estimated_relmse"] = serde_json::json!(frame.estimated_relmse);
        j["estimated_bias"] = serde_json::json!(frame.estimated_bias);
        if let Some(w) = &frame.warning {
            j["warning"] = serde_json::json!(w);
        }
        std::fs::write(p, serde_json::to_string_pretty(&j)?).with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(w) = &frame.warning {
        eprintln!("warning: {w}");
    }
    if let (Some(target), Some(bias)) = (settings.target_error, frame.estimated_bias) {
        if bias >= target {
            eprintln!(
                "warning: the hemicache's estimated bias {bias:.5} is at or above --target-error {target}; more passes \
                 cannot reach it, so the render stopped at {} passes (--method path has no bias)",
                frame.passes
            );
        }
    }
    if !cmd.quiet {
        eprintln!(
            "{}: {}x{} {} spp={}{} in {:.2}s, {:.1} Mrays/s{} -> {}",
            cmd.scene.display(),
            w,
            h,
            settings.method.name(),
            settings.spp(),
            match (frame.estimated_relmse, frame.estimated_bias) {
                (Some(e), Some(b)) => format!(" passes={} estimated relMSE {e:.5} (bias {b:.5})", frame.passes),
                (Some(e), None) => format!(" passes={} estimated relMSE {e:.5}", frame.passes),
                (None, _) => String::new(),
            },
            frame.seconds,
            frame.stats.rays.total() as f64 / frame.seconds.max(1e-9) / 1e6,
            denoise_seconds.map(|d| format!(", denoised in {d:.2}s")).unwrap_or_default(),
            output.display()
        );
    }
    Ok(())
}
