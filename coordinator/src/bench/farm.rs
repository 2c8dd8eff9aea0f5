//! `hemifarm bench-farm`: what the farm costs and how far its scheduler goes.
//!
//! - `loopback`: one frame through a coordinator (`--local-workers 0`) with N
//!   `hemifarm-worker` processes over loopback, against `hemifarm render` on the same machine;
//!   wall time from submission to downloaded EXR versus the local render's wall time.
//! - `scheduler`: the coordinator's real scheduler, store (SQLite + tile file) and stitching,
//!   driven in-process by many fake workers that return each tile the moment they get it;
//!   tile completions per second (durable and acknowledged) and peak memory.
//! - `frames`: frame-major order, per-frame locality and chunked dispatch on a 48-frame job
//!   ([`frames`], in `farm_frames.rs`).

use crate::cli::client::Client;
use crate::farm::{Farm, Limits, NewJob};
use crate::job::JobState;
use crate::scheduler::WorkerInfo;
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use hemifarm_proto::v1::{TileResult, coordinator_message};
use hemifarm_render::RenderSettings;
use hemifarm_render::stats::RenderStats;
use hemifarm_render::tile::channel_names;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[path = "farm_frames.rs"]
pub mod frames;

#[derive(Args, Debug)]
pub struct BenchFarmCmd {
    #[command(subcommand)]
    pub which: Which,
}

#[derive(Subcommand, Debug)]
pub enum Which {
    /// Farm over loopback vs `hemifarm render`.
    Loopback(LoopbackArgs),
    /// The scheduler, store and stitching with in-process fake workers.
    Scheduler(SchedulerArgs),
    /// The HTTP API with a deep queue: submissions/s, status and list latency, memory.
    Api(super::api_load::ApiArgs),
    /// Locality against frame-major dispatch on a job of many frames, really rendered.
    Frames(frames::FramesArgs),
}

#[derive(Args, Debug)]
pub struct LoopbackArgs {
    #[arg(long, default_value = "tests/scenes/hall.gltf")]
    pub scene: PathBuf,
    #[arg(long, default_value_t = 512)]
    pub width: u32,
    #[arg(long, default_value_t = 512)]
    pub height: u32,
    #[arg(long, default_value_t = 16)]
    pub spp: u32,
    #[arg(long, default_value = "path")]
    pub method: String,
    #[arg(long, default_value_t = 32)]
    pub tile: u32,
    /// Worker processes (their slots split the cores between them).
    #[arg(long, default_value_t = 2)]
    pub workers: u32,
    /// Alternating runs of each; medians are reported.
    #[arg(long, default_value_t = 3)]
    pub runs: u32,
}

#[derive(Args, Debug)]
pub struct SchedulerArgs {
    #[arg(long, default_value_t = 1000)]
    pub workers: u32,
    /// Frame edge in pixels.
    #[arg(long, default_value_t = 8192)]
    pub size: u32,
    #[arg(long, default_value_t = 32)]
    pub tile: u32,
    /// Data dir for the run (default: a fresh temporary one, removed afterwards).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[arg(long, default_value = "tests/scenes/tiny.gltf")]
    pub scene: PathBuf,
}

pub fn run(cmd: BenchFarmCmd) -> Result<()> {
    match cmd.which {
        Which::Loopback(a) => loopback(a),
        Which::Scheduler(a) => scheduler(a),
        Which::Api(a) => super::api_load::api(a),
        Which::Frames(a) => frames::frames(a),
    }
}

pub(super) fn sibling_binary(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let p = exe.with_file_name(name);
    if !p.exists() {
        bail!("{} not found next to {} (cargo build --release --workspace)", name, exe.display());
    }
    Ok(p)
}

pub(super) fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Polls `/healthz` until the coordinator answers (10 s at most).
pub(super) async fn wait_until_healthy(client: &Client) -> Result<()> {
    for _ in 0..200 {
        if client.get("/healthz").await.is_ok() {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    bail!("the coordinator did not start")
}

pub(super) struct Killed(pub(super) Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// CPU seconds (user + system) from a /proc stat line's fields `a` and `a + 1` (1-based).
fn stat_cpu(stat: &str, a: usize) -> f64 {
    // The command name (field 2) may hold spaces; count fields after its closing parenthesis.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0.0)).collect();
    // rest starts at field 3.
    let get = |n: usize| f.get(n - 3).copied().unwrap_or(0.0);
    (get(a) + get(a + 1)) / 100.0 // USER_HZ is 100 on Linux
}

/// CPU seconds a running process has used.
fn process_cpu(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(0.0, |s| stat_cpu(&s, 14))
}

/// CPU seconds of this process's waited-for children.
fn children_cpu() -> f64 {
    std::fs::read_to_string("/proc/self/stat").map_or(0.0, |s| stat_cpu(&s, 16))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn loopback(a: LoopbackArgs) -> Result<()> {
    let me = std::env::current_exe()?;
    let worker_bin = sibling_binary("hemifarm-worker")?;
    let cores = std::thread::available_parallelism().map(|n| n.get() as u32).unwrap_or(1);
    let slots = (cores / a.workers.max(1)).max(1);
    let tmp = std::env::temp_dir().join(format!("hemifarm-bench-loopback-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let size = [format!("--width={}", a.width), format!("--height={}", a.height), format!("--spp={}", a.spp)];
    let local_out = tmp.join("local.exr");
    let farm_out = tmp.join("farm.exr");

    let http_port = free_port()?;
    let grpc_port = free_port()?;
    let coord = Killed(
        Command::new(&me)
            .args(["serve", "--local-workers", "0"])
            .arg("--listen")
            .arg(format!("127.0.0.1:{http_port}"))
            .arg("--grpc-listen")
            .arg(format!("127.0.0.1:{grpc_port}"))
            .arg("--data-dir")
            .arg(tmp.join("data"))
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?,
    );
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let client = Client::new(&format!("http://127.0.0.1:{http_port}"), None)?;
    rt.block_on(wait_until_healthy(&client))?;
    let scene_bytes = std::fs::read(&a.scene).with_context(|| format!("cannot read {}", a.scene.display()))?;
    let settings = serde_json::json!({
        "width": a.width, "height": a.height, "spp": a.spp, "method": a.method, "tile_size": a.tile,
    });

    let (mut local_t, mut farm_t) = (Vec::new(), Vec::new());
    let (mut local_cpu, mut farm_cpu) = (Vec::new(), Vec::new());
    let mut identical = true;
    for run in 0..a.runs {
        // Local: the whole `hemifarm render` process, scene loading included.
        let t = Instant::now();
        let cpu0 = children_cpu();
        let st = Command::new(&me)
            .arg("render")
            .arg(&a.scene)
            .arg("-o")
            .arg(&local_out)
            .args(&size)
            .arg(format!("--method={}", a.method))
            .arg(format!("--tile={}", a.tile))
            .arg("--quiet")
            .status()?;
        if !st.success() {
            bail!("hemifarm render failed");
        }
        local_t.push(t.elapsed().as_secs_f64());
        local_cpu.push(children_cpu() - cpu0);
        let coord_cpu0 = process_cpu(coord.0.id());

        // Farm: fresh worker processes (no scene cached), connected before the clock starts;
        // then upload, validation, scene fetch, tiles, stitching and download.
        let workers: Vec<Killed> = (0..a.workers)
            .map(|i| {
                Command::new(&worker_bin)
                    .arg("--coordinator")
                    .arg(format!("http://127.0.0.1:{grpc_port}"))
                    .arg(format!("--slots={slots}"))
                    .arg(format!("--id=bench-{run}-{i}"))
                    .env("RUST_LOG", "warn")
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .map(Killed)
            })
            .collect::<std::io::Result<_>>()?;
        let secs = rt.block_on(async {
            for _ in 0..400 {
                let w = client.get("/v1/workers").await?;
                if w["workers"].as_array().map_or(0, |v| v.len()) == a.workers as usize {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(25)).await;
            }
            let t = Instant::now();
            let job = client.submit(scene_bytes.clone(), "scene.gltf".into(), &settings).await?;
            let id = job["id"].as_str().context("no job id")?.to_string();
            loop {
                let s = client.get(&format!("/v1/jobs/{id}")).await?;
                match s["state"].as_str() {
                    Some("done") => break,
                    Some("failed" | "canceled") => bail!("job {id}: {s}"),
                    _ => tokio::time::sleep(Duration::from_millis(10)).await,
                }
            }
            client.download(&id, &farm_out).await?;
            Ok::<_, anyhow::Error>(t.elapsed().as_secs_f64())
        })?;
        let cpu = workers.iter().map(|w| process_cpu(w.0.id())).sum::<f64>() + process_cpu(coord.0.id()) - coord_cpu0;
        drop(workers);
        farm_t.push(secs);
        farm_cpu.push(cpu);
        identical &= std::fs::read(&farm_out)? == std::fs::read(&local_out)?;
        let r = run as usize;
        eprintln!("run {run}: local {:.3}s ({:.2} CPU s), farm {secs:.3}s ({:.2} CPU s)", local_t[r], local_cpu[r], farm_cpu[r]);
    }
    let (l, f) = (median(&mut local_t), median(&mut farm_t));
    let (lc, fc) = (median(&mut local_cpu), median(&mut farm_cpu));
    let report = serde_json::json!({
        "bench": "loopback",
        "scene": a.scene.display().to_string(),
        "width": a.width, "height": a.height, "spp": a.spp, "method": a.method, "tile": a.tile,
        "workers": a.workers, "slots_per_worker": slots, "cores": cores, "runs": a.runs,
        "local_seconds_median": l,
        "farm_seconds_median": f,
        "ratio": f / l,
        "local_cpu_seconds_median": lc,
        "farm_cpu_seconds_median": fc,
        "cpu_ratio": fc / lc,
        "load_average_at_end": std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim(),
        "identical_exr": identical,
    });
    println!("{}", serde_json::to_string_pretty(&report)?);
    let _ = std::fs::remove_dir_all(&tmp);
    if !identical {
        bail!("the farm's EXR differs from the local render");
    }
    Ok(())
}

/// Peak resident set size of this process (VmHWM), bytes.
fn peak_rss() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok()))
        .map_or(0, |kb| kb * 1024)
}

fn scheduler(a: SchedulerArgs) -> Result<()> {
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
