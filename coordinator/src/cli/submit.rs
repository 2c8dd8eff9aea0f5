//! `hemifarm submit`: send a scene and settings to a farm; with `--wait`, follow its events
//! with a progress bar and download the EXR (with `--frames`, one EXR per frame into `-o DIR`,
//! unpacked from the result's tar).

use crate::cli::client::Client;
use crate::http::types::{JobState, JobStatus};
use crate::job::{JobFields, JobSpec};
use crate::limits::DEFAULT_TILE_SIZE;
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
    #[arg(long, default_value_t = DEFAULT_TILE_SIZE)]
    pub tile: u32,
    /// Higher runs first; within a priority, owners share the farm (`serve --share`).
    #[arg(long, default_value_t = 0)]
    pub priority: i64,
    /// A URL the farm POSTs to on each of the job's state changes (the `notify_url` setting;
    /// docs/deploy.md, "Webhooks").
    #[arg(long)]
    pub notify_url: Option<String>,
    /// A job id this job runs after (repeatable): it waits until each is done.
    #[arg(long, value_name = "JOB_ID")]
    pub after: Vec<String>,
    /// At most this many worker sessions render this job at once.
    #[arg(long)]
    pub max_workers: Option<u32>,
    /// A worker tag the job needs (repeatable): only workers started with every one
    /// (`hemifarm-worker --tag`) render it.
    #[arg(long = "requires", value_name = "TAG")]
    pub requires: Vec<String>,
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
    // The spec the farm will read, checked here first with the farm's own parser (a NaN, for
    // one, would reach the farm as `null`: JSON has no NaN).
    let fields = JobFields {
        tile_size: Some(cmd.tile),
        priority: Some(cmd.priority),
        frames: cmd.frames.clone(),
        notify_url: cmd.notify_url.clone(),
        after: if cmd.after.is_empty() { None } else { Some(cmd.after.clone()) },
        max_workers: cmd.max_workers,
        requires: if cmd.requires.is_empty() { None } else { Some(cmd.requires.clone()) },
    };
    let spec = JobSpec::new(cmd.render.clone(), fields).map_err(|e| anyhow::anyhow!("invalid settings: {e}"))?;
    let bytes = std::fs::read(&cmd.scene).with_context(|| format!("cannot read {}", cmd.scene.display()))?;
    let client = Client::with_tls(&cmd.server, cmd.token.clone(), cmd.tls_ca.as_deref())?;
    let name = cmd.scene.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "scene.gltf".into());
    let job = client.submit(bytes, name, &spec.to_json()?).await?;
    let id = job.id.clone();
    for w in &job.scene.warnings {
        eprintln!("warning: {}: {w}", cmd.scene.display());
    }
    if !(cmd.wait || cmd.output.is_some()) {
        println!("{id}");
        return Ok(());
    }
    eprintln!("submitted {id} ({} tiles)", job.tiles.total);
    let bar = if cmd.quiet { ProgressBar::hidden() } else { ProgressBar::new(job.tiles.total) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{bar:40}] {pos}/{len} tiles, {elapsed} elapsed, eta {eta}")?.progress_chars("=> "),
    );
    bar.set_message(id.clone());
    let last = client
        .follow(&id, |_, s| {
            // A target_error/time_limit job's total grows by a wave per pass.
            bar.set_length(s.tiles.total);
            bar.set_position(s.tiles.done);
            if let Some(e) = s.estimated_relmse {
                bar.set_message(format!("{id} pass {} relMSE {e:.2e}", s.passes_done));
            }
        })
        .await?;
    bar.finish_and_clear();
    // The stream can end early (a coordinator restart): fall back to asking.
    let mut status = match last {
        Some(s) => s,
        None => client.job(&id).await?,
    };
    loop {
        match status.state {
            JobState::Done => break,
            JobState::Failed => bail!("job {id} failed: {}", status.error.as_deref().unwrap_or("no error recorded")),
            JobState::Canceled => bail!("job {id} was canceled"),
            _ => {
                tokio::time::sleep(std::time::Duration::from_millis(500)).await;
                status = client.job(&id).await?;
            }
        }
    }
    let elapsed = status.elapsed.unwrap_or(0.0);
    if cmd.frames.is_some() {
        let dir = cmd.output.unwrap_or_else(|| PathBuf::from(&id));
        let names = download_frames(&client, &status, &dir).await?;
        eprintln!("{id}: done in {elapsed:.2}s, {} frames -> {}", names.len(), dir.display());
        println!("{id}");
        return Ok(());
    }
    let out = cmd.output.unwrap_or_else(|| PathBuf::from(format!("{id}.exr")));
    let n = client.download(&id, &out).await?;
    eprintln!("{id}: done in {elapsed:.2}s, {} rays, {n} bytes -> {}", status.rays, out.display());
    println!("{id}");
    Ok(())
}

/// Writes every frame of job `id` into `dir` as `frame_####.exr`: a job of several frames
/// answers with a tar of them, unpacked here; a job of one frame with its EXR.
async fn download_frames(client: &Client, status: &JobStatus, dir: &Path) -> Result<Vec<PathBuf>> {
    let id = status.id.as_str();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let frames: Vec<u32> = status.frames.list.iter().filter_map(|f| f.frame).collect();
    if frames.len() == 1 {
        let out = dir.join(frame_path(Path::new(crate::store::FRAME_FILE_PATTERN), frames[0]));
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
