//! `hemifarm bench-farm scheduler`: the coordinator's real scheduler, store (SQLite + tile
//! file) and stitching, driven in-process by many fake workers that return each tile the
//! moment they get it: tile completions per second (durable and acknowledged) and peak memory.

use anyhow::{Context, Result, bail};
use clap::Args;
use hemifarm_coordinator::farm::{Farm, Limits, NewJob};
use hemifarm_coordinator::job::JobState;
use hemifarm_coordinator::scheduler::WorkerInfo;
use hemifarm_proto::v1::{TileResult, coordinator_message};
use hemifarm_render::RenderSettings;
use hemifarm_render::stats::RenderStats;
use hemifarm_render::tile::channel_names;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct SchedulerArgs {
    #[arg(long, default_value_t = 1000)]
    pub workers: u32,
    /// Frame edge in pixels.
    #[arg(long, default_value_t = 8192)]
    pub size: u32,
    #[arg(long, default_value_t = hemifarm_render::settings::limits::DEFAULT_TILE_SIZE)]
    pub tile: u32,
    /// Data dir for the run (default: a fresh temporary one, removed afterwards).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[arg(long, default_value = "tests/scenes/tiny.gltf")]
    pub scene: PathBuf,
}

/// Peak resident set size of this process (VmHWM), bytes; 0 where `/proc` does not say.
fn peak_rss() -> u64 {
    crate::procfs::peak(crate::procfs::Who::Me)
}

pub fn scheduler(a: SchedulerArgs) -> Result<()> {
    let own_dir = a.data_dir.is_none();
    // Without --data-dir, a fresh temporary dir that is removed when the benchmark ends.
    let tmp = if own_dir { Some(tempfile::Builder::new().prefix("hemifarm-bench-sched-").tempdir()?) } else { None };
    let dir = match (&a.data_dir, &tmp) {
        (Some(d), _) => d.clone(),
        (None, Some(t)) => t.path().to_path_buf(),
        (None, None) => unreachable!("a temporary dir is made when no --data-dir is given"),
    };
    let _ = std::fs::remove_dir_all(&dir);
    let scene_bytes = std::fs::read(&a.scene).with_context(|| format!("cannot read {}", a.scene.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let report = rt.block_on(async {
        let limits = Limits { max_pixels: u64::MAX, ..Limits::default() };
        let farm = Farm::open(&dir, Duration::from_secs(600), limits, None)?;
        let hash = farm.store.put_scene(&scene_bytes)?;
        let settings = RenderSettings { width: Some(a.size), height: Some(a.size), spp: Some(1), ..RenderSettings::default() };
        let names: Vec<String> = channel_names(settings.method).iter().map(|s| s.to_string()).collect();
        let stats_json = serde_json::to_string(&RenderStats::default())?;

        // The fakes: each a session with one slot that answers every assignment at once with
        // a tile of the right shape whose pixels all equal the tile index (checked below).
        let sched = farm.sched.clone();
        for i in 0..a.workers {
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
            let info = WorkerInfo::in_process(format!("fake-{i}"));
            let session = sched.connect(info, tx, &[]);
            let sched = sched.clone();
            let names = names.clone();
            let stats_json = stats_json.clone();
            tokio::spawn(async move {
                while let Some(m) = rx.recv().await {
                    if let Some(coordinator_message::Msg::Assignment(asg)) = m.msg {
                        let r = asg.rect.unwrap_or_default();
                        let v = (asg.tile_index as f32).to_le_bytes();
                        let n = (r.w * r.h) as usize * names.len();
                        let mut pixels = Vec::with_capacity(n * 4);
                        for _ in 0..n {
                            pixels.extend_from_slice(&v);
                        }
                        sched.on_result(
                            session,
                            TileResult {
                                attempt_id: asg.attempt_id,
                                job_id: asg.job_id,
                                tile_index: asg.tile_index,
                                rect: Some(r),
                                channels: names.clone(),
                                pixels: pixels.into(),
                                stats_json: stats_json.clone(),
                                seconds: 0.0,
                                frame: asg.frame,
                                pass: asg.pass,
                                pixel_bytes: 0,
                            },
                        );
                    }
                }
            });
        }
        let rss_before = peak_rss();
        let t0 = Instant::now();
        let id = farm
            .create_job(NewJob {
                scene_hash: hash,
                triangles: 0,
                warnings: vec![],
                settings,
                tile_size: a.tile,
                priority: 0,
                width: a.size,
                height: a.size,
                frames: None,
            })
            .await?;
        let mut t_tiles = None;
        let mut rss_tiles = 0;
        let total;
        loop {
            let s = farm.sched.job_status(&id).context("job vanished")?;
            if t_tiles.is_none() && s.tiles.done == s.tiles.total {
                t_tiles = Some(t0.elapsed().as_secs_f64());
                rss_tiles = peak_rss();
            }
            match s.state {
                JobState::Done => {
                    total = s.tiles.total;
                    break;
                }
                JobState::Failed | JobState::Canceled => bail!("job {id}: {}", s.error.as_deref().unwrap_or(s.state.name())),
                _ => tokio::time::sleep(Duration::from_millis(5)).await,
            }
        }
        let t_done = t0.elapsed().as_secs_f64();
        // The farm's own peak, before the probe below reads the whole EXR back.
        let rss_stitched = peak_rss();
        let t_tiles = t_tiles.unwrap_or(t_done);
        // The stitched EXR has every tile where it belongs.
        let exr = farm.store.result_path(&id);
        let exr_bytes = std::fs::metadata(&exr)?.len();
        let film = hemifarm_render::film::Film::read_exr(&exr).map_err(|e| anyhow::anyhow!("{e}"))?;
        let per_row = a.size.div_ceil(a.tile);
        let mut bad = 0u64;
        for (k, &(x, y)) in [(0u32, 0u32), (a.size - 1, a.size - 1), (a.size / 2 + 3, a.size / 3 + 5), (a.size - 1, 0)].iter().enumerate() {
            let want = ((y / a.tile) * per_row + x / a.tile) as f32;
            let got = film.channels[k % 3].data[(y * a.size + x) as usize];
            bad += u64::from(got != want);
        }
        if bad > 0 {
            bail!("{bad} probed pixels of the stitched frame are wrong");
        }
        let db_bytes = std::fs::metadata(dir.join("hemifarm.sqlite")).map(|m| m.len()).unwrap_or(0);
        Ok::<_, anyhow::Error>(serde_json::json!({
            "bench": "scheduler",
            "workers": a.workers,
            "frame": format!("{}x{}", a.size, a.size),
            "tile": a.tile,
            "tiles": total,
            "channels": names,
            "tiles_seconds": t_tiles,
            "tile_completions_per_second": total as f64 / t_tiles,
            "stitch_and_write_exr_seconds": t_done - t_tiles,
            "exr_bytes": exr_bytes,
            "sqlite_bytes": db_bytes,
            "peak_rss_bytes_before_job": rss_before,
            "peak_rss_bytes_until_last_tile": rss_tiles,
            "peak_rss_bytes_until_stitched": rss_stitched,
            "peak_rss_bytes": peak_rss(),
            "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        }))
    })?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    if own_dir {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(())
}
