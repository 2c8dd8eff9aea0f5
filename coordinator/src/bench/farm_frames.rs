//! `hemifarm bench-farm frames`: locality against frame-major order on a job of many frames.
//!
//! The coordinator's real scheduler, store and stitching, with in-process workers that really
//! render: each keeps the last [`SCENE_CACHE`] frames' scenes (and their BVHs, built by the
//! load) as `hemifarm-worker` does, renders its assignments with `render_tile_pass` on one
//! thread, and counts the scenes it had to load. The same job runs once with locality-aware
//! dispatch and once frame-major; the report is scene loads (= BVH builds) per worker, the
//! time they took, and tiles per second from submission to the last frame written.

use crate::farm::{Farm, Limits, NewJob};
use crate::job::JobState;
use crate::scheduler::WorkerInfo;
use anyhow::{Context, Result, bail};
use clap::Args;
use hemifarm_proto::v1::coordinator_message;
use hemifarm_render::passes::render_tile_pass;
use hemifarm_render::{FrameTime, LoadOptions, RenderSettings, Scene};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Frames' scenes a worker keeps (the worker's own cache holds 8 scenes).
pub const SCENE_CACHE: usize = 8;

#[derive(Args, Debug)]
pub struct FramesArgs {
    #[arg(long, default_value = "tests/scenes/room_moving_cube.gltf")]
    pub scene: PathBuf,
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
}

struct Run {
    seconds: f64,
    tiles: usize,
    loads: Vec<u64>,
    load_seconds: f64,
}

pub fn frames(a: FramesArgs) -> Result<()> {
    let bytes = Arc::new(std::fs::read(&a.scene).with_context(|| format!("cannot read {}", a.scene.display()))?);
    let mut rows = Vec::new();
    for locality in [true, false] {
        let r = run(&a, bytes.clone(), locality)?;
        rows.push((locality, r));
    }
    println!("| dispatch | tiles | seconds | tiles/s | scene loads (= BVH builds) per worker | load time, s (all workers) |");
    println!("|---|---:|---:|---:|---|---:|");
    for (locality, r) in rows {
        let loads: Vec<String> = r.loads.iter().map(|n| n.to_string()).collect();
        println!(
            "| {} | {} | {:.2} | {:.1} | {} (total {}) | {:.2} |",
            if locality { "locality" } else { "frame-major" },
            r.tiles,
            r.seconds,
            r.tiles as f64 / r.seconds,
            loads.join(", "),
            r.loads.iter().sum::<u64>(),
            r.load_seconds
        );
    }
    Ok(())
}

fn run(a: &FramesArgs, bytes: Arc<Vec<u8>>, locality: bool) -> Result<Run> {
    let tmp = tempfile::Builder::new().prefix("hemifarm-bench-frames-").tempdir()?;
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let farm = Farm::open(tmp.path(), Duration::from_secs(600), Limits::default(), None)?;
    farm.sched.set_locality(locality);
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
                let out = render_tile_pass(&scene, &s, hemifarm_render::Rect { x: r.x, y: r.y, w: r.w, h: r.h }, asg.pass);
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
    Ok(Run { seconds, tiles: status.tiles.total as usize, loads, load_seconds })
}
