//! Issue 21's two measured goals, against real `hemifarm serve` processes (a benchmark, not a
//! test: it prints numbers; docs/RELIABILITY.md §9 quotes them with this command):
//!
//! - `memory`: four fake workers send a ~212 MB tile result each, all at once; the
//!   coordinator's peak RSS (VmHWM), with the default `--result-budget-mb` and with the budget
//!   lifted (`--result-budget-mb 4096`), in one run.
//! - `flood`: a real worker's job (room.gltf) timed alone and while 10,000 hellos of 1,024 slots
//!   arrive under another credential (the count that arrived during the job printed),
//!   alternating, in one run.
//!
//! `cargo build --release -p hemifarm-coordinator -p hemifarm-worker --bins &&
//!  cargo run --release -p hemifarm-e2e --example trust_bench -- memory|flood|all`

use hemifarm_e2e::fake_worker::{Fake, result_filled, runtime};
use hemifarm_e2e::{Coordinator, TempDir, scene};
use std::time::{Duration, Instant};

const API: &str = "bench-api";
const REAL: &str = "bench-real";
const FAKE: &str = "bench-fake";

fn vm_kib(pid: u32, key: &str) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    s.lines().find_map(|l| l.strip_prefix(key)?.trim().trim_end_matches("kB").trim().parse().ok()).unwrap_or(0)
}

/// Peak RSS (MiB) of a coordinator while 4 fakes deliver a 2304×2304 tile (10 channels, 212 MB) each.
fn memory_once(budget_mb: Option<&str>) -> (f64, f64) {
    let dir = TempDir::new("bench-mem");
    // One credential per fake: a new credential holds one lease until a tile of it is durable
    // (slow start), so four fakes of one credential would not deliver at once.
    let tokens: Vec<String> = (0..4).map(|n| format!("{FAKE}-{n}")).collect();
    let mut args = vec!["--local-workers", "0", "--token", API, "--max-pixels", "40000000"];
    for t in &tokens {
        args.extend(["--worker-token", t.as_str()]);
    }
    if let Some(b) = budget_mb {
        args.extend(["--result-budget-mb", b]);
    }
    let c = Coordinator::start(dir.path(), &args);
    let pid = c.child.id();
    let rt = runtime();
    let url = c.grpc_url();
    let mut fakes: Vec<Fake> = rt.block_on(async {
        let mut v = Vec::new();
        for (n, t) in tokens.iter().enumerate() {
            v.push(Fake::connect(&url, t, &format!("mem-{n}"), 1).await.unwrap());
        }
        v
    });
    // Six tiles of 2304²: four are delivered, so the job never stitches (stitching is not
    // what is measured).
    let settings = r#"{"width":6912,"height":4608,"spp":1,"tile_size":2304,"method":"path"}"#;
    c.http.submit_ok(&scene("room.gltf"), settings);
    let before = vm_kib(pid, "VmRSS:") as f64 / 1024.0;
    let t = Instant::now();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let sampler = std::thread::spawn(move || {
        let mut trace = Vec::new();
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            trace.push(vm_kib(pid, "VmRSS:") / 1024);
            std::thread::sleep(Duration::from_millis(250));
        }
        trace
    });
    rt.block_on(async {
        let mut sends = Vec::new();
        for mut f in fakes.drain(..) {
            sends.push(tokio::spawn(async move {
                let a = f.assignment(Duration::from_secs(30)).await.expect("no lease");
                f.send_result(&result_filled(&a, 0.25)).await;
                // Held open until its result is acknowledged.
                f.ack(Duration::from_secs(120)).await;
                f
            }));
        }
        for s in sends {
            fakes.push(s.await.unwrap());
        }
    });
    let took = t.elapsed().as_secs_f64();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let trace = sampler.join().unwrap();
    if std::env::var_os("TRUST_BENCH_TRACE").is_some() {
        eprintln!("  RSS MiB every 250 ms: {trace:?}");
    }
    let peak = vm_kib(pid, "VmHWM:") as f64 / 1024.0;
    eprintln!("  budget {budget_mb:?}: RSS before {before:.0} MiB, peak {peak:.0} MiB, 4 results stored in {took:.1} s");
    (peak, took)
}

/// The flood's size: the goal's 10,000 hellos.
const FLOOD_HELLOS: usize = 10_000;

/// Seconds the real worker's room.gltf job took (the coordinator's created_at to finished_at),
/// with hellos of 1,024 slots arriving if `flood`, 500 at a time (each session dropped once
/// welcomed), until the job is done or [`FLOOD_HELLOS`] were sent; and the hellos sent and
/// admitted during the job. The job is long enough (256×256, 128 spp) that the whole flood
/// arrives while it runs (the flood manages about 700 hellos a second here).
fn flood_once(c: &Coordinator, flood: bool) -> (f64, usize, usize) {
    let settings = r#"{"width":256,"height":256,"spp":128,"tile_size":16}"#;
    let rt = runtime();
    let url = c.grpc_url();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(!flood));
    let stop2 = stop.clone();
    let flooder = rt.spawn(async move {
        let (mut sent, mut admitted) = (0, 0);
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) && sent < FLOOD_HELLOS {
            let mut batch = Vec::new();
            for _ in 0..500 {
                let url = url.clone();
                let n = sent;
                sent += 1;
                batch.push(tokio::spawn(async move { Fake::connect(&url, FAKE, &format!("flood-{n}"), 1024).await.is_ok() }));
            }
            for b in batch {
                admitted += usize::from(b.await.unwrap_or(false));
            }
        }
        (sent, admitted)
    });
    let id = c.http.submit_ok(&scene("room.gltf"), settings);
    let job = c.http.wait_terminal(&id, Duration::from_secs(600));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let (sent, admitted) = rt.block_on(flooder).unwrap();
    assert_eq!(job["state"], "done", "{job}");
    let secs = job["finished_at"].as_f64().unwrap() - job["created_at"].as_f64().unwrap();
    (secs, sent, admitted)
}

fn memory() {
    println!("memory: 4 concurrent 212 MB results");
    let (with, t_with) = memory_once(None);
    let (without, t_without) = memory_once(Some("4096"));
    println!(
        "  coordinator peak RSS: {with:.0} MiB with the default budget ({} MiB), {without:.0} MiB with it lifted (4096 MiB); stored in {t_with:.1} s and {t_without:.1} s",
        hemifarm_proto::MAX_MESSAGE_BYTES >> 20
    );
}

fn flood() {
    println!("flood: a real worker's job alone and under a hello flood (1,024 slots each, another credential)");
    let dir = TempDir::new("bench-flood");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--token", API, "--worker-token", REAL, "--worker-token", FAKE]);
    let _w = c.start_worker(dir.path(), "real", &["--slots", "2", "--token", REAL]);
    c.wait_workers(1);
    // Warm the worker's scene cache first so neither timing pays for it.
    flood_once(&c, false);
    let mut ratios = Vec::new();
    for round in 0..2 {
        let (alone, ..) = flood_once(&c, false);
        let (flooded, sent, admitted) = flood_once(&c, true);
        println!(
            "  round {round}: alone {alone:.2} s, flooded {flooded:.2} s ({sent} hellos, {admitted} admitted): {:.2}x",
            flooded / alone
        );
        ratios.push(flooded / alone);
    }
    println!("  slowdown: {:?}", ratios.iter().map(|r| format!("{r:.2}x")).collect::<Vec<_>>());
}

fn main() {
    let what = std::env::args().nth(1).unwrap_or_else(|| "all".into());
    println!("load: {}", std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim());
    if what == "memory" || what == "all" {
        memory();
    }
    if what == "flood" || what == "all" {
        flood();
    }
}
