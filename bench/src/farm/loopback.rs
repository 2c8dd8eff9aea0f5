//! `hemifarm bench-farm loopback`: one frame through a coordinator (`--local-workers 0`) with
//! N `hemifarm-worker` processes over loopback, against `hemifarm render` on the same
//! machine: wall time from submission to downloaded EXR versus the local render's, medians of
//! alternating runs, and whether the two EXRs are identical.

use super::procs::{Killed, free_port, sibling_binary, wait_until_healthy};
use crate::procfs::{self, Who};
use anyhow::{Context, Result, bail};
use clap::Args;
use hemifarm_coordinator::cli::client::Client;
use hemifarm_coordinator::job::JobState;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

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
    #[arg(long, default_value_t = hemifarm_render::settings::limits::DEFAULT_TILE_SIZE)]
    pub tile: u32,
    /// Worker processes (their slots split the cores between them).
    #[arg(long, default_value_t = 2)]
    pub workers: u32,
    /// Alternating runs of each; medians are reported.
    #[arg(long, default_value_t = 3)]
    pub runs: u32,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

pub fn loopback(a: LoopbackArgs) -> Result<()> {
    let me = sibling_binary("hemifarm")?;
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
        let cpu0 = procfs::children_cpu_seconds();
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
        local_cpu.push(procfs::children_cpu_seconds() - cpu0);
        let coord_cpu0 = procfs::cpu_seconds(Who::Pid(coord.0.id()));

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
            let id = client.submit(scene_bytes.clone(), "scene.gltf".into(), &settings).await?.id;
            loop {
                let s = client.job(&id).await?;
                match s.state {
                    JobState::Done => break,
                    JobState::Failed | JobState::Canceled => bail!("job {id}: {}", s.error.as_deref().unwrap_or(s.state.name())),
                    _ => tokio::time::sleep(Duration::from_millis(10)).await,
                }
            }
            client.download(&id, &farm_out).await?;
            Ok::<_, anyhow::Error>(t.elapsed().as_secs_f64())
        })?;
        let cpu = workers.iter().map(|w| procfs::cpu_seconds(Who::Pid(w.0.id()))).sum::<f64>()
            + procfs::cpu_seconds(Who::Pid(coord.0.id()))
            - coord_cpu0;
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
