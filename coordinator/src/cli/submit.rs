//! `hemifarm submit`: send a scene and settings to a farm; with `--wait`, follow its events
//! with a progress bar and download the EXR (with `--frames`, one EXR per frame into `-o DIR`,
//! unpacked from the result's tar).

use crate::cli::client::Client;
use anyhow::{Context, Result, bail};
use clap::Args;
use hemifarm_render::RenderSettings;
use hemifarm_render::frames::frame_path;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct SubmitCmd {
    /// The scene (.gltf with embedded buffers, or .glb).
    pub scene: PathBuf,
    /// The coordinator's HTTP address.
    #[arg(long, env = "HEMIFARM_SERVER", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// Frames of the scene's animation to render, one EXR each: "1-48", "1-48:2", "1,5,9".
    /// With --wait, -o is a directory that receives frame_####.exr.
    #[arg(long, conflicts_with = "frame")]
    pub frames: Option<String>,
    #[command(flatten)]
    pub render: RenderSettings,
    /// Tile edge in pixels (the hemicache's image depends on it; match `hemifarm render --tile`).
    #[arg(long, default_value_t = 32)]
    pub tile: u32,
    /// Higher runs first; FIFO within a priority.
    #[arg(long, default_value_t = 0)]
    pub priority: i64,
    /// Wait for the job to finish (implied by -o).
    #[arg(long)]
    pub wait: bool,
    /// Where to download the EXR once done (default with --wait: JOB_ID.exr).
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
    #[arg(long, env = "HEMIFARM_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// PEM CA that signed an https:// farm's certificate (default: the public web roots).
    #[arg(long, env = "HEMIFARM_TLS_CA")]
    pub tls_ca: Option<PathBuf>,
}

pub fn run(cmd: SubmitCmd) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(submit(cmd))
}

async fn submit(cmd: SubmitCmd) -> Result<()> {
    // Checked here too: a NaN would reach the farm as `null` (JSON has no NaN), i.e. unset.
    cmd.render.validate().map_err(|e| anyhow::anyhow!("invalid settings: {e}"))?;
    let bytes = std::fs::read(&cmd.scene).with_context(|| format!("cannot read {}", cmd.scene.display()))?;
    let mut settings = serde_json::to_value(cmd.render.clone())?;
    settings["tile_size"] = cmd.tile.into();
    settings["priority"] = cmd.priority.into();
    if let Some(f) = &cmd.frames {
        settings["frames"] = f.clone().into();
    }
    let client = Client::with_tls(&cmd.server, cmd.token.clone(), cmd.tls_ca.as_deref())?;
    let name = cmd.scene.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "scene.gltf".into());
    let job = client.submit(bytes, name, &settings).await?;
    let id = job["id"].as_str().context("the farm returned no job id")?.to_string();
    for w in job["scene"]["warnings"].as_array().into_iter().flatten() {
        eprintln!("warning: {}: {}", cmd.scene.display(), w.as_str().unwrap_or(""));
    }
    if !(cmd.wait || cmd.output.is_some()) {
        println!("{id}");
        return Ok(());
    }
    eprintln!("submitted {id} ({} tiles)", job["tiles"]["total"]);
    let bar = if cmd.quiet { ProgressBar::hidden() } else { ProgressBar::new(job["tiles"]["total"].as_u64().unwrap_or(0)) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{bar:40}] {pos}/{len} tiles, {elapsed} elapsed, eta {eta}")?.progress_chars("=> "),
    );
    bar.set_message(id.clone());
    let last = client
        .follow(&id, |_, s| {
            // A target_error/time_limit job's total grows by a wave per pass.
            bar.set_length(s["tiles"]["total"].as_u64().unwrap_or(0));
            bar.set_position(s["tiles"]["done"].as_u64().unwrap_or(0));
            if let Some(e) = s["estimated_relmse"].as_f64() {
                bar.set_message(format!("{id} pass {} relMSE {e:.2e}", s["passes_done"]));
            }
        })
        .await?;
    bar.finish_and_clear();
    // The stream can end early (a coordinator restart): fall back to asking.
    let mut status = last;
    loop {
        match status["state"].as_str() {
            Some("done") => break,
            Some("failed") => bail!("job {id} failed: {}", status["error"].as_str().unwrap_or("no error recorded")),
            Some("canceled") => bail!("job {id} was canceled"),
            _ => {
                tokio::time::sleep(std::time::Duration::from_millis(500)).await;
                status = client.get(&format!("/v1/jobs/{id}")).await?;
            }
        }
    }
    if cmd.frames.is_some() {
        let dir = cmd.output.unwrap_or_else(|| PathBuf::from(&id));
        let names = download_frames(&client, &id, &status, &dir).await?;
        eprintln!("{id}: done in {:.2}s, {} frames -> {}", status["elapsed"].as_f64().unwrap_or(0.0), names.len(), dir.display());
        println!("{id}");
        return Ok(());
    }
    let out = cmd.output.unwrap_or_else(|| PathBuf::from(format!("{id}.exr")));
    let n = client.download(&id, &out).await?;
    eprintln!("{id}: done in {:.2}s, {} rays, {n} bytes -> {}", status["elapsed"].as_f64().unwrap_or(0.0), status["rays"], out.display());
    println!("{id}");
    Ok(())
}

/// Writes every frame of job `id` into `dir` as `frame_####.exr`: a job of several frames
/// answers with a tar of them, unpacked here; a job of one frame with its EXR.
async fn download_frames(client: &Client, id: &str, status: &serde_json::Value, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let frames: Vec<u64> = status["frames"]["list"].as_array().into_iter().flatten().filter_map(|f| f["frame"].as_u64()).collect();
    if frames.len() == 1 {
        let out = dir.join(frame_path(Path::new(crate::store::FRAME_FILE_PATTERN), frames[0] as u32));
        client.download(id, &out).await?;
        return Ok(vec![out]);
    }
    let tar_path = dir.join(format!(".{id}.tar"));
    client.download(id, &tar_path).await?;
    let unpack = || -> Result<Vec<PathBuf>> {
        let mut names = Vec::new();
        let mut archive = tar::Archive::new(std::fs::File::open(&tar_path)?);
        for entry in archive.entries()? {
            let mut entry = entry?;
            let name = entry.path()?.into_owned();
            // Only plain file names: an entry may not write outside the directory.
            let Some(file) = name.file_name().filter(|f| Path::new(f) == name.as_path()) else {
                bail!("the result tar holds an unexpected entry {}", name.display());
            };
            let out = dir.join(file);
            entry.unpack(&out).with_context(|| format!("cannot write {}", out.display()))?;
            names.push(out);
        }
        Ok(names)
    };
    let names = unpack();
    let _ = std::fs::remove_file(&tar_path);
    names
}
