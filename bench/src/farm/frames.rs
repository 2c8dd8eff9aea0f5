//! `hemifarm bench-farm frames`: frame-major order, per-frame locality and chunked dispatch
//! (`scheduler::locality`) on a job of many frames.
//!
//! The coordinator's real scheduler, store and stitching, with in-process workers that really
//! render: each keeps the last [`SCENE_CACHE`] frames' scenes (and their BVHs, built by the
//! load) as `hemifarm-worker` does, renders its assignments with `render_tile_pass` on one
//! thread, and counts the scenes it had to load. The same job runs frame-major, with
//! per-frame locality (chunks of 1) and chunked (each `--chunk`); the report is scene loads (=
//! BVH builds) per worker, the time they took, the process's CPU seconds and tiles per second
//! from submission to the last frame written. `--mesh-triangles N` renders a generated moving
//! mesh of about N triangles instead of `--scene`, so that a load costs something.

use anyhow::{Context, Result, bail};
use clap::Args;
use hemifarm_coordinator::farm::{Farm, Limits, NewJob};
use hemifarm_coordinator::job::JobState;
use hemifarm_coordinator::scheduler::WorkerInfo;
use hemifarm_proto::v1::coordinator_message;
use hemifarm_render::passes::render_tile_pass;
use hemifarm_render::{FrameTime, LoadOptions, RenderSettings, Scene};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Frames' scenes a worker keeps, as `hemifarm-worker` does.
pub const SCENE_CACHE: usize = hemifarm_worker::service::SCENE_CACHE_ENTRIES;

#[derive(Args, Debug)]
pub struct FramesArgs {
    #[arg(long, default_value = "tests/scenes/room_moving_cube.gltf")]
    pub scene: PathBuf,
    /// Render a generated moving mesh of about this many triangles instead of --scene.
    #[arg(long)]
    pub mesh_triangles: Option<usize>,
    /// Frames 0..frames-1 of the scene's animation.
    #[arg(long, default_value_t = 48)]
    pub frames: u32,
    #[arg(long, default_value_t = 4)]
    pub workers: u32,
    #[arg(long, default_value_t = 64)]
    pub size: u32,
    #[arg(long, default_value_t = 16)]
    pub tile: u32,
    #[arg(long, default_value_t = 2)]
    pub spp: u32,
    /// Chunk sizes measured besides frame-major and per-frame locality (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "4")]
    pub chunk: Vec<u32>,
}

/// One dispatch order of the comparison.
#[derive(Clone, Copy, Debug)]
enum Order {
    FrameMajor,
    /// Locality-aware, chunks of this many frames (1: per-frame locality).
    Chunks(u32),
}

impl std::fmt::Display for Order {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Order::FrameMajor => f.write_str("frame-major"),
            Order::Chunks(1) => f.write_str("per-frame locality"),
            Order::Chunks(k) => write!(f, "chunked, {k} frames"),
        }
    }
}

struct Run {
    seconds: f64,
    cpu_seconds: f64,
    tiles: usize,
    loads: Vec<u64>,
    load_seconds: f64,
}

pub fn frames(a: FramesArgs) -> Result<()> {
    if let Some(&k) = a.chunk.iter().find(|&&k| !(1..=hemifarm_coordinator::scheduler::MAX_FRAME_CHUNK).contains(&k)) {
        bail!("--chunk {k} must be within 1..={}", hemifarm_coordinator::scheduler::MAX_FRAME_CHUNK);
    }
    let bytes = Arc::new(match a.mesh_triangles {
        Some(n) => crate::production::moving_mesh_glb(n)?,
        None => std::fs::read(&a.scene).with_context(|| format!("cannot read {}", a.scene.display()))?,
    });
    let mut orders = vec![Order::FrameMajor, Order::Chunks(1)];
    orders.extend(a.chunk.iter().filter(|&&k| k > 1).map(|&k| Order::Chunks(k)));
    let mut rows = Vec::new();
    for order in orders {
        let r = run(&a, bytes.clone(), order)?;
        eprintln!("{order}: {:.2} s", r.seconds);
        rows.push((order, r));
    }
    println!(
        "| dispatch | tiles | seconds | tiles/s | CPU s (process) | scene loads (= BVH builds) per worker | load time, s (all workers) |"
    );
    println!("|---|---:|---:|---:|---:|---|---:|");
    for (order, r) in rows {
        let loads: Vec<String> = r.loads.iter().map(|n| n.to_string()).collect();
        println!(
            "| {order} | {} | {:.2} | {:.1} | {:.1} | {} (total {}) | {:.2} |",
            r.tiles,
            r.seconds,
            r.tiles as f64 / r.seconds,
            r.cpu_seconds,
            loads.join(", "),
            r.loads.iter().sum::<u64>(),
            r.load_seconds
        );
    }
    Ok(())
}

/// This process's user + system CPU seconds so far (0 where `/proc` is not there).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else { return 0.0 };
    // Fields after the parenthesised command name: utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split_whitespace().skip(11).take(2).filter_map(|x| x.parse().ok()).collect();
    // Clock ticks are 100 per second on Linux.
    f.iter().sum::<f64>() / 100.0
}

fn run(a: &FramesArgs, bytes: Arc<Vec<u8>>, order: Order) -> Result<Run> {
    let tmp = tempfile::Builder::new().prefix("hemifarm-bench-frames-").tempdir()?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let farm = Farm::open(tmp.path(), Duration::from_secs(600), Limits::default(), None)?;
    match order {
        Order::FrameMajor => farm.sched.set_locality(false),
        Order::Chunks(k) => farm.sched.set_frame_chunk(k),
    }
    let cpu0 = cpu_seconds();
    let hash = farm.store.put_scene(&bytes)?;
    let settings = RenderSettings { width: Some(a.size), height: Some(a.size), spp: Some(a.spp), ..RenderSettings::default() };
    let mut threads = Vec::new();
    let mut sessions = Vec::new();
    for i in 0..a.workers {
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let info = WorkerInfo::in_process(format!("bench-{i}"));
        let session = farm.sched.connect(info, tx, &[]);
        sessions.push(session);
        let sched = farm.sched.clone();
        let bytes = bytes.clone();
        threads.push(std::thread::spawn(move || -> Result<(u64, f64)> {
            let mut cache: VecDeque<(Option<u32>, Arc<Scene>)> = VecDeque::new();
            let (mut loads, mut load_seconds) = (0u64, 0.0f64);
            while let Some(m) = rx.blocking_recv() {
                let Some(coordinator_message::Msg::Assignment(asg)) = m.msg else { continue };
                let mut s: RenderSettings = serde_json::from_str(&asg.settings_json)?;
                s.frame = asg.frame.or(s.frame);
                let scene = match cache.iter().position(|(f, _)| *f == s.frame) {
                    Some(p) => cache[p].1.clone(),
                    None => {
                        let t = Instant::now();
                        let sc =
                            Arc::new(Scene::from_gltf_slice_frame(&bytes, None, &LoadOptions::default(), FrameTime::from_settings(&s))?);
                        load_seconds += t.elapsed().as_secs_f64();
                        loads += 1;
                        if cache.len() >= SCENE_CACHE {
                            cache.pop_front();
                        }
                        cache.push_back((s.frame, sc.clone()));
                        sc
                    }
                };
                let r = asg.rect.unwrap_or_default();
                let out = render_tile_pass(&scene, &s, r.into(), asg.pass);
                let mut result = hemifarm_worker::service::tile_result(asg.attempt_id, &asg.job_id, asg.tile_index, &out, 0.0);
                (result.frame, result.pass) = (asg.frame, asg.pass);
                sched.on_result(session, result);
            }
            Ok((loads, load_seconds))
        }));
    }
    let t0 = Instant::now();
    let id = rt.block_on(farm.create_job(NewJob {
        scene_hash: hash,
        triangles: 0,
        warnings: vec![],
        settings,
        tile_size: a.tile,
        priority: 0,
        width: a.size,
        height: a.size,
        frames: Some((0..a.frames).collect()),
    }))?;
    let status = loop {
        let s = farm.sched.job_status(&id).context("job vanished")?;
        if s.state.is_terminal() {
            break s;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let seconds = t0.elapsed().as_secs_f64();
    let cpu_seconds = cpu_seconds() - cpu0;
    if status.state != JobState::Done {
        bail!("the job ended {}: {:?}", status.state, status.error);
    }
    for s in sessions {
        farm.sched.disconnect(s);
    }
    let mut loads = Vec::new();
    let mut load_seconds = 0.0;
    for t in threads {
        let (n, s) = t.join().map_err(|_| anyhow::anyhow!("a bench worker panicked"))??;
        loads.push(n);
        load_seconds += s;
    }
    Ok(Run { seconds, cpu_seconds, tiles: status.tiles.total as usize, loads, load_seconds })
}
