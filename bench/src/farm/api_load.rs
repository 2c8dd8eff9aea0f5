//! `hemifarm bench-farm api`: the HTTP API under load with a deep queue.
//!
//! A real `hemifarm serve` process (its own data dir, a token, no workers, so every job stays
//! queued) takes `--jobs` submissions from `--submitters` concurrent clients over loopback;
//! then, with all of them queued, `--pollers` clients poll random jobs' status, one client
//! lists every job and `--sse` clients follow job event streams for `--seconds`. Reported:
//! submissions per second, status and list latency percentiles, and the coordinator's memory.
//! What it measures is the coordinator's request path (auth, scene validation, the store's
//! commit per submission, the scheduler lock, JSON), not rendering.
//!
//! `--owners N` (N > 1) makes N submitter tokens (`POST /v1/tokens`) with fair-share weights
//! 1..=N (`serve --share`): job i is submitted by owner i mod N and its status polled with that
//! owner's token, so every request also passes the role and ownership checks, and the queue
//! holds N owners' jobs for the fair-share pick. The list stays the admin's (all jobs).

use super::procs::{Killed, free_port, sibling_binary, wait_until_healthy};
use anyhow::{Context, Result, bail};
use clap::Args;
use hemifarm_coordinator::cli::client::Client;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct ApiArgs {
    /// Jobs submitted (and then left queued).
    #[arg(long, default_value_t = 1000)]
    pub jobs: u32,
    /// Concurrent submitting clients.
    #[arg(long, default_value_t = 8)]
    pub submitters: u32,
    /// Concurrent clients polling `GET /v1/jobs/{id}` of random jobs.
    #[arg(long, default_value_t = 8)]
    pub pollers: u32,
    /// Concurrent clients following `GET /v1/jobs/{id}/events`.
    #[arg(long, default_value_t = 20)]
    pub sse: u32,
    /// Length of the polling phase.
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Owners (API tokens) the jobs are spread over; 1 = the farm token alone.
    #[arg(long, default_value_t = 1)]
    pub owners: u32,
    #[arg(long, default_value = "tests/scenes/room.gltf")]
    pub scene: PathBuf,
}

/// Owner `i`'s API token name, and its `serve --share` weight (i + 1).
fn owner(i: u32) -> (String, String) {
    let name = format!("owner-{i}");
    let share = format!("{name}={}", i + 1);
    (name, share)
}

/// The `q`-quantile (0..=1) of sorted latencies, in milliseconds.
fn quantile_ms(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i] * 1e3
}

/// (VmRSS, VmHWM) of a process in MiB; NaN where `/proc` does not say.
fn memory_mib(pid: u32) -> (f64, f64) {
    let mib = |b: Option<u64>| b.map_or(f64::NAN, |b| b as f64 / (1024.0 * 1024.0));
    let (rss, hwm) = crate::procfs::memory(crate::procfs::Who::Pid(pid));
    (mib(rss), mib(hwm))
}

/// One row of the report: label, requests, p50, p99, max (ms).
fn row(label: &str, lat: &mut [f64]) -> String {
    lat.sort_by(|a, b| a.total_cmp(b));
    format!(
        "| {label} | {} | {:.1} | {:.1} | {:.1} |",
        lat.len(),
        quantile_ms(lat, 0.5),
        quantile_ms(lat, 0.99),
        lat.last().map_or(f64::NAN, |m| m * 1e3)
    )
}

pub fn api(a: ApiArgs) -> Result<()> {
    if a.jobs == 0 || a.submitters == 0 || a.owners == 0 {
        bail!("--jobs, --submitters and --owners must be at least 1");
    }
    let shares: Vec<String> = if a.owners > 1 { (0..a.owners).map(|i| owner(i).1).collect() } else { Vec::new() };
    let me = sibling_binary("hemifarm")?;
    let tmp = tempfile::Builder::new().prefix("hemifarm-bench-api-").tempdir()?;
    let port = free_port()?;
    let token = "bench-api-token";
    let coord = Killed(
        Command::new(&me)
            .args(["serve", "--local-workers", "0"])
            .arg("--listen")
            .arg(format!("127.0.0.1:{port}"))
            .arg("--grpc-listen")
            .arg(format!("127.0.0.1:{}", free_port()?))
            .arg("--data-dir")
            .arg(tmp.path().join("data"))
            // Every request comes from one loopback client: the per-client upload rate limit
            // (a defence against one client, not a capacity limit) would cap the measurement.
            .args(["--upload-rate", "0", "--uploads-per-client", "0"])
            .args(shares.iter().flat_map(|s| ["--share", s.as_str()]))
            .env("HEMIFARM_TOKEN", token)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?,
    );
    let pid = coord.0.id();
    let scene = std::fs::read(&a.scene).with_context(|| format!("cannot read {}", a.scene.display()))?;
    let name = a.scene.file_name().map_or("scene.gltf".into(), |n| n.to_string_lossy().into_owned());
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let client = Arc::new(Client::new(&format!("http://127.0.0.1:{port}"), Some(token.to_string()))?);
    rt.block_on(wait_until_healthy(&client))?;
    // The clients jobs are submitted and polled with: owner i's for job i mod N.
    let owners: Arc<Vec<Arc<Client>>> = Arc::new(if a.owners > 1 {
        let url = format!("http://127.0.0.1:{port}");
        rt.block_on(async {
            let mut v = Vec::new();
            for i in 0..a.owners {
                let body = serde_json::json!({"name": owner(i).0, "role": "submitter"});
                let made = client.call(reqwest::Method::POST, "/v1/tokens", Some(&body)).await?;
                let t = made["token"].as_str().context("POST /v1/tokens answered without a token")?;
                v.push(Arc::new(Client::new(&url, Some(t.to_string()))?));
            }
            Ok::<_, anyhow::Error>(v)
        })?
    } else {
        vec![client.clone()]
    });

    // 1. Submissions: every job a distinct seed, so none is a duplicate of another.
    let next = Arc::new(AtomicU32::new(0));
    let t0 = Instant::now();
    let submitted: Vec<(Vec<(String, usize)>, Vec<f64>)> = rt.block_on(async {
        let tasks: Vec<_> = (0..a.submitters)
            .map(|_| {
                let (owners, next, scene, name) = (owners.clone(), next.clone(), scene.clone(), name.clone());
                let jobs = a.jobs;
                tokio::spawn(async move {
                    let (mut ids, mut lat) = (Vec::new(), Vec::new());
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= jobs {
                            return Ok::<_, anyhow::Error>((ids, lat));
                        }
                        let settings = serde_json::json!({"width": 64, "height": 64, "spp": 1, "seed": i});
                        let by = (i % owners.len() as u32) as usize;
                        let t = Instant::now();
                        let st = owners[by].submit(scene.clone(), name.clone(), &settings).await?;
                        lat.push(t.elapsed().as_secs_f64());
                        ids.push((st.id, by));
                    }
                })
            })
            .collect();
        let mut out = Vec::new();
        for t in tasks {
            out.push(t.await??);
        }
        Ok::<_, anyhow::Error>(out)
    })?;
    let submit_secs = t0.elapsed().as_secs_f64();
    let ids: Arc<Vec<(String, usize)>> = Arc::new(submitted.iter().flat_map(|(i, _)| i.clone()).collect());
    let mut submit_lat: Vec<f64> = submitted.into_iter().flat_map(|(_, l)| l).collect();
    let (rss_queued, _) = memory_mib(pid);

    // 2. Polling with the queue full.
    let deadline = Instant::now() + Duration::from_secs_f64(a.seconds);
    let (mut status_lat, mut list_lat, events) = rt.block_on(async {
        let pollers: Vec<_> = (0..a.pollers)
            .map(|p| {
                let (owners, ids) = (owners.clone(), ids.clone());
                tokio::spawn(async move {
                    let mut lat = Vec::new();
                    // A per-poller linear congruential sequence: reproducible, no RNG crate.
                    let mut x = 0x9e37_79b9_7f4a_7c15u64 ^ p as u64;
                    while Instant::now() < deadline {
                        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                        let (id, by) = &ids[(x >> 33) as usize % ids.len()];
                        let t = Instant::now();
                        owners[*by].job(id).await?;
                        lat.push(t.elapsed().as_secs_f64());
                    }
                    Ok::<_, anyhow::Error>(lat)
                })
            })
            .collect();
        let lister = {
            let client = client.clone();
            tokio::spawn(async move {
                let mut lat = Vec::new();
                while Instant::now() < deadline {
                    let t = Instant::now();
                    client.jobs().await?;
                    lat.push(t.elapsed().as_secs_f64());
                }
                Ok::<_, anyhow::Error>(lat)
            })
        };
        let followers: Vec<_> = (0..a.sse)
            .map(|s| {
                let (client, ids) = (client.clone(), ids.clone());
                tokio::spawn(async move {
                    let id = ids[s as usize % ids.len()].0.clone();
                    let mut n = 0u64;
                    let left = deadline.saturating_duration_since(Instant::now());
                    let _ = tokio::time::timeout(left, client.follow(&id, |_, _| n += 1)).await;
                    n
                })
            })
            .collect();
        let mut status = Vec::new();
        for p in pollers {
            status.extend(p.await??);
        }
        let list = lister.await??;
        let mut events = 0;
        for f in followers {
            events += f.await?;
        }
        Ok::<_, anyhow::Error>((status, list, events))
    })?;
    let (rss_end, hwm) = memory_mib(pid);

    let queued = rt.block_on(client.jobs())?.jobs.iter().filter(|j| j.state == hemifarm_coordinator::job::JobState::Queued).count();
    if queued != a.jobs as usize {
        bail!("{queued} of {} jobs are queued after the run", a.jobs);
    }
    println!(
        "API load: {} jobs of {} owner(s) queued ({} submitters), then {} pollers + 1 lister + {} SSE clients for {:.0} s",
        a.jobs, a.owners, a.submitters, a.pollers, a.sse, a.seconds
    );
    println!();
    println!("| requests | count | p50 ms | p99 ms | max ms |");
    println!("|---|---:|---:|---:|---:|");
    println!("{}", row("POST /v1/jobs (submit)", &mut submit_lat));
    println!("{}", row(&format!("GET /v1/jobs/{{id}} ({} queued)", a.jobs), &mut status_lat));
    println!("{}", row(&format!("GET /v1/jobs (all {})", a.jobs), &mut list_lat));
    println!();
    println!("submissions: {:.1}/s ({} in {:.2} s)", a.jobs as f64 / submit_secs, a.jobs, submit_secs);
    println!("status polls: {:.0}/s; SSE events received: {events}", status_lat.len() as f64 / a.seconds);
    println!("coordinator memory: {rss_queued:.0} MiB RSS with the queue full, {rss_end:.0} MiB at the end, {hwm:.0} MiB peak");
    drop(coord);
    Ok(())
}
