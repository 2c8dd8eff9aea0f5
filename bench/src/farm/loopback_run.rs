//! One run of each side of `bench-farm loopback`: `hemifarm render` as a child process, and
//! one job through a fresh farm — the embedded default (`hemifarm serve`, in-process worker
//! slots) or a coordinator with `--local-workers 0` and N `hemifarm-worker` processes —
//! with every process's CPU seconds and peak RSS.

use super::procs::{Killed, free_port, wait_until_healthy};
use crate::procfs::{self, Who};
use anyhow::{Result, bail};
use hemifarm_coordinator::cli::client::Client;
use hemifarm_coordinator::job::JobState;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How the farm side runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FarmMode {
    /// `hemifarm serve` as the README starts it: worker slots in the coordinator's process.
    Embedded,
    /// `hemifarm serve --local-workers 0` and `--workers` `hemifarm-worker` processes.
    Remote,
}

/// What one frame's farm run needs to know.
pub struct Setup<'a> {
    pub hemifarm: &'a Path,
    pub worker: &'a Path,
    pub mode: FarmMode,
    /// Worker processes (remote) and the slots of each.
    pub workers: u32,
    pub slots: u32,
    pub scene_bytes: &'a [u8],
    pub settings: serde_json::Value,
    pub pixels: u64,
    pub dir: PathBuf,
}

/// One process's CPU seconds and peak resident bytes.
#[derive(Clone, Copy, Debug, Default)]
pub struct Usage {
    pub cpu: f64,
    pub peak_rss: u64,
}

pub struct FarmRun {
    pub seconds: f64,
    pub coordinator: Usage,
    pub workers: Vec<Usage>,
}

/// Waits for `child`, sampling its VmHWM every 20 ms (VmHWM only grows, so at most the last
/// 20 ms of growth before it exits can be missed); its CPU is read from this process's
/// waited-for children.
pub fn wait_measured(mut child: Child) -> Result<(std::process::ExitStatus, Usage)> {
    let cpu0 = procfs::children_cpu_seconds();
    let pid = child.id();
    let mut peak = 0;
    let status = loop {
        peak = peak.max(procfs::peak(Who::Pid(pid)));
        if let Some(st) = child.try_wait()? {
            break st;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Ok((status, Usage { cpu: procfs::children_cpu_seconds() - cpu0, peak_rss: peak }))
}

fn quiet(cmd: &mut Command) -> &mut Command {
    cmd.env("RUST_LOG", "warn").stdout(Stdio::null()).stderr(Stdio::null())
}

/// Runs `hemifarm render` of the frame into `out` (the whole process, scene loading included).
pub fn local(hemifarm: &Path, scene: &Path, args: &[String], out: &Path) -> Result<(f64, Usage)> {
    let t = Instant::now();
    let child = Command::new(hemifarm).arg("render").arg(scene).arg("-o").arg(out).args(args).arg("--quiet").spawn()?;
    let (st, usage) = wait_measured(child)?;
    if !st.success() {
        bail!("hemifarm render failed");
    }
    Ok((t.elapsed().as_secs_f64(), usage))
}

/// One job through a fresh farm (new data dir, new processes, no scene cached), from
/// `POST /v1/jobs` to the EXR downloaded into `out`. The clock and the CPU count start once
/// every worker has said hello.
pub fn farm(s: &Setup, out: &Path) -> Result<FarmRun> {
    let (http_port, grpc_port) = (free_port()?, free_port()?);
    let local_slots = if s.mode == FarmMode::Embedded { s.slots } else { 0 };
    let max_pixels = s.pixels.max(hemifarm_coordinator::limits::DEFAULT_MAX_PIXELS);
    let coord = Killed(
        quiet(
            Command::new(s.hemifarm)
                .arg("serve")
                .arg(format!("--local-workers={local_slots}"))
                .arg(format!("--listen=127.0.0.1:{http_port}"))
                .arg(format!("--grpc-listen=127.0.0.1:{grpc_port}"))
                .arg(format!("--max-pixels={max_pixels}"))
                .arg("--data-dir")
                .arg(s.dir.join("data")),
        )
        .spawn()?,
    );
    let workers: Vec<Killed> = match s.mode {
        FarmMode::Embedded => Vec::new(),
        FarmMode::Remote => (0..s.workers)
            .map(|i| {
                quiet(
                    Command::new(s.worker)
                        .arg(format!("--coordinator=http://127.0.0.1:{grpc_port}"))
                        .arg(format!("--slots={}", s.slots))
                        .arg(format!("--id=bench-{i}")),
                )
                .spawn()
                .map(Killed)
            })
            .collect::<std::io::Result<_>>()?,
    };
    let expected = if s.mode == FarmMode::Embedded { 1 } else { s.workers as usize };
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let client = Client::new(&format!("http://127.0.0.1:{http_port}"), None)?;
    let cpu = |k: &Killed| procfs::cpu_seconds(Who::Pid(k.0.id()));
    let (seconds, cpu0) = rt.block_on(async {
        wait_until_healthy(&client).await?;
        let mut listed = 0;
        for _ in 0..400 {
            listed = client.get("/v1/workers").await?["workers"].as_array().map_or(0, |v| v.len());
            if listed >= expected {
                break;
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
        if listed < expected {
            bail!("{listed} of {expected} workers said hello in 10 s");
        }
        let cpu0: Vec<f64> = std::iter::once(&coord).chain(&workers).map(cpu).collect();
        let t = Instant::now();
        let id = client.submit(s.scene_bytes.to_vec(), "scene.gltf".into(), &s.settings).await?.id;
        // The job's event stream, as `submit --wait` follows it (no status polling).
        let last = client.follow(&id, |_, _| {}).await?;
        let st = match last {
            Some(st) => st,
            None => client.job(&id).await?,
        };
        if st.state != JobState::Done {
            bail!("job {id}: {}", st.error.as_deref().unwrap_or(st.state.name()));
        }
        client.download(&id, out).await?;
        Ok::<_, anyhow::Error>((t.elapsed().as_secs_f64(), cpu0))
    })?;
    let usage = |(k, c0): (&Killed, &f64)| Usage { cpu: cpu(k) - c0, peak_rss: procfs::peak(Who::Pid(k.0.id())) };
    let mut all = std::iter::once(&coord).chain(&workers).zip(&cpu0).map(usage);
    let coordinator = all.next().unwrap_or_default();
    Ok(FarmRun { seconds, coordinator, workers: all.collect() })
}

/// Whether two files hold the same bytes (read 1 MiB at a time: the EXRs of big frames are
/// hundreds of MB).
pub fn same_bytes(a: &Path, b: &Path) -> Result<bool> {
    use std::io::Read;
    let (mut fa, mut fb) = (std::fs::File::open(a)?, std::fs::File::open(b)?);
    if fa.metadata()?.len() != fb.metadata()?.len() {
        return Ok(false);
    }
    let (mut ba, mut bb) = (vec![0u8; 1 << 20], vec![0u8; 1 << 20]);
    loop {
        let n = fa.read(&mut ba)?;
        if n == 0 {
            return Ok(true);
        }
        fb.read_exact(&mut bb[..n])?;
        if ba[..n] != bb[..n] {
            return Ok(false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_bytes_compares_contents_past_the_first_mebibyte_and_lengths() {
        let dir = tempfile::tempdir().unwrap();
        let mut data = vec![7u8; (1 << 20) + 5];
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::write(&a, &data).unwrap();
        std::fs::write(&b, &data).unwrap();
        assert!(same_bytes(&a, &b).unwrap());
        *data.last_mut().unwrap() = 8; // differs only in the second read
        std::fs::write(&b, &data).unwrap();
        assert!(!same_bytes(&a, &b).unwrap());
        std::fs::write(&b, &data[..data.len() - 1]).unwrap();
        assert!(!same_bytes(&a, &b).unwrap());
    }

    #[test]
    fn a_child_is_measured_until_it_exits() {
        let child = Command::new("sh").args(["-c", "sleep 0.2; exit 3"]).spawn().unwrap();
        let (st, usage) = wait_measured(child).unwrap();
        assert_eq!(st.code(), Some(3));
        if std::path::Path::new("/proc/self/status").exists() {
            assert!(usage.peak_rss > 0, "the living child's VmHWM was sampled");
        }
    }
}
