//! A worker is not trusted (docs/RELIABILITY.md, "The worker trust model"): a fake worker
//! speaking the real protocol next to one real `hemifarm-worker`, one test per thing a hostile
//! worker was seen to do. In each the job still ends `done`, bit-identical to `hemifarm render`.
//!
//! The real worker and the fake hold different worker credentials (`--worker-token`), as the
//! farm recommends; the API has its own token. The tests run one at a time (a process-wide
//! lock): several are about timing (leases that run out, floods) on a shared machine.

use hemifarm_e2e::fake_worker::{Fake, result_filled, runtime};
use hemifarm_e2e::{Coordinator, TempDir, Worker, assert_identical, local_render, scene};
use hemifarm_proto::v1::{TileError, TileProgress, worker_message::Msg};
use std::path::PathBuf;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

static SERIAL: Mutex<()> = Mutex::new(());

const API: &str = "api-secret";
const REAL: &str = "real-worker-secret";
const FAKE: &str = "fake-worker-secret";
/// A second honest credential, for the verification tests (a re-render must be another's).
const REAL2: &str = "second-real-worker-secret";
const SETTINGS: &str = r#"{"width":64,"height":64,"spp":4,"tile_size":16}"#;
const ARGS: &[&str] = &["--width", "64", "--height", "64", "--spp", "4", "--tile", "16"];

/// The local render every job must equal, made once per test process.
fn reference() -> &'static PathBuf {
    static REF: OnceLock<(TempDir, PathBuf)> = OnceLock::new();
    &REF.get_or_init(|| {
        let dir = TempDir::new("hostile-ref");
        let out = dir.path().join("local.exr");
        local_render(&scene("room.gltf"), &out, ARGS);
        (dir, out)
    })
    .1
}

struct Farm {
    c: Coordinator,
    dir: TempDir,
    _real: Worker,
    _g: std::sync::MutexGuard<'static, ()>,
}

/// A coordinator with no embedded worker, an API token and two worker credentials, `extra`
/// flags, and one real worker (one slot) connected.
fn farm(tag: &str, extra: &[&str]) -> Farm {
    let g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    reference();
    let dir = TempDir::new(tag);
    let mut args = vec!["--local-workers", "0", "--token", API, "--worker-token", REAL, "--worker-token", FAKE];
    args.extend_from_slice(extra);
    let c = Coordinator::start(dir.path(), &args);
    let real = c.start_worker(dir.path(), "real", &["--slots", "1", "--token", REAL]);
    c.wait_workers(1);
    Farm { c, dir, _real: real, _g: g }
}

impl Farm {
    fn submit(&self) -> String {
        self.c.http.submit_ok(&scene("room.gltf"), SETTINGS)
    }
    /// The job ends done and its EXR equals the local render; its status.
    fn assert_done_identical(&self, id: &str) -> serde_json::Value {
        let job = self.c.http.wait_terminal(id, Duration::from_secs(60));
        assert_eq!(job["state"], "done", "{job}");
        let out = self.dir.path().join("farm.exr");
        self.c.http.download(id, &out);
        assert_identical(&out, reference());
        job
    }
    /// A counter of `/metrics` (`hemifarm_<name>_total`).
    fn counter(&self, name: &str) -> u64 {
        let text = self.c.http.raw_get("/metrics").unwrap().text().unwrap();
        let key = format!("hemifarm_{name}_total ");
        text.lines().find_map(|l| l.strip_prefix(&key)?.trim().parse().ok()).unwrap_or_else(|| panic!("no {key} in\n{text}"))
    }
    fn url(&self) -> String {
        self.c.grpc_url()
    }
}

#[test]
fn impossible_values_are_a_failed_attempt() {
    let f = farm("values", &[]);
    let rt = runtime();
    let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, "fake", 4)).unwrap();
    let id = f.submit();
    // NaN, +Inf and negative radiance, then the right zeros with a ray count of u64::MAX.
    let mut sent = 0;
    while let Some(a) = rt.block_on(fake.assignment(Duration::from_secs(2))) {
        let mut r = result_filled(&a, [f32::NAN, f32::INFINITY, -1.0, 0.0][sent % 4]);
        if sent % 4 == 3 {
            r.stats_json = r.stats_json.replace("\"camera\":0", &format!("\"camera\":{}", u64::MAX));
        }
        rt.block_on(fake.send_result(&r));
        sent += 1;
    }
    assert!(sent >= 2, "the fake got no work");
    drop(fake);
    let job = f.assert_done_identical(&id);
    assert!(job["attempts"]["retries"].as_u64().unwrap() >= 2, "{job}");
    let rays = job["rays"].as_u64().unwrap();
    assert!(rays > 0 && rays < 1 << 40, "the job's ray count took the fake's: {rays}");
    let log = f.c.log_text();
    assert!(log.contains("check finite pixels") && log.contains("cred-"), "no log line names the check and the worker");
}

#[test]
fn a_result_for_another_sessions_lease_is_refused() {
    let f = farm("foreign-result", &[]);
    let rt = runtime();
    let mut holder = rt.block_on(Fake::connect(&f.url(), FAKE, "holder", 4)).unwrap();
    let id = f.submit();
    let a = rt.block_on(holder.assignment(Duration::from_secs(10))).expect("the fake got no lease");
    // Another session, even of the same credential, knows the attempt id and sends a
    // plausible (finite, positive) tile for it, and guesses at its neighbours.
    let other = rt.block_on(Fake::connect(&f.url(), FAKE, "other", 1)).unwrap();
    rt.block_on(other.send_result(&result_filled(&a, 0.5)));
    for d in 1..=16u64 {
        let mut guess = result_filled(&a, 0.5);
        guess.attempt_id = a.attempt_id.wrapping_add(d);
        rt.block_on(other.send_result(&guess));
    }
    f.c.http.wait_for(Duration::from_secs(10), "the refusal", || (f.counter("worker_messages_refused") >= 1).then_some(()));
    // The fakes go away: their tiles are requeued and the real worker renders them.
    drop((holder, other));
    f.assert_done_identical(&id);
}

#[test]
fn an_error_for_another_sessions_lease_counts_against_nobody() {
    let f = farm("foreign-error", &[]);
    let rt = runtime();
    let mut holder = rt.block_on(Fake::connect(&f.url(), FAKE, "holder", 4)).unwrap();
    let id = f.submit();
    let a = rt.block_on(holder.assignment(Duration::from_secs(10))).expect("the fake got no lease");
    let other = rt.block_on(Fake::connect(&f.url(), FAKE, "other", 1)).unwrap();
    for d in 0..=16u64 {
        let e = TileError { attempt_id: a.attempt_id.wrapping_add(d), message: "out of memory".into() };
        rt.block_on(other.send(Msg::Error(e)));
    }
    f.c.http.wait_for(Duration::from_secs(10), "the refusal", || (f.counter("worker_messages_refused") >= 1).then_some(()));
    drop((holder, other));
    let job = f.assert_done_identical(&id);
    assert_eq!(job["attempts"]["retries"], 0, "a forged error counted: {job}");
}

#[test]
fn new_worker_ids_under_one_credential_are_one_worker() {
    let f = farm("ids", &[]);
    let rt = runtime();
    let id = f.submit();
    // Reconnect under a fresh id each time and fail whatever tile comes.
    let mut failed = 0;
    for n in 0..5 {
        let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, &format!("fake-{n}"), 4)).unwrap();
        while let Some(a) = rt.block_on(fake.assignment(Duration::from_millis(300))) {
            rt.block_on(fake.send(Msg::Error(TileError { attempt_id: a.attempt_id, message: "boom".into() })));
            failed += 1;
        }
    }
    assert!(failed >= 1, "the fake got no work");
    let job = f.assert_done_identical(&id);
    assert!(job["attempts"]["retries"].as_u64().unwrap() >= 1, "{job}");
}

#[test]
fn a_lease_held_with_heartbeats_and_no_result_ends() {
    let f = farm("forever", &["--max-lease-secs", "1", "--lease-timeout", "2"]);
    let rt = runtime();
    let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, "sitter", 2)).unwrap();
    let id = f.submit();
    let started = Instant::now();
    let mut held = Vec::new();
    // Take leases and heartbeat them every 200 ms, never answering, for 6 s.
    while started.elapsed() < Duration::from_secs(6) {
        if let Some(a) = rt.block_on(fake.assignment(Duration::from_millis(200))) {
            held.push(a.attempt_id);
        }
        for &attempt_id in &held {
            rt.block_on(fake.send(Msg::Progress(TileProgress { attempt_id, elapsed_ms: 1 })));
        }
        if f.c.http.job(&id)["state"] == "done" {
            break;
        }
    }
    assert!(!held.is_empty(), "the fake got no lease");
    let job = f.assert_done_identical(&id);
    assert!(job["attempts"]["leases_expired"].as_u64().unwrap() >= 1, "{job}");
    assert!(f.c.log_text().contains("past the maximum lease"));
}

#[test]
fn an_oversized_message_is_refused_with_a_line_naming_the_limit() {
    let f = farm("oversized", &[]);
    let rt = runtime();
    let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, "big", 1)).unwrap();
    let id = f.submit();
    let a = rt.block_on(fake.assignment(Duration::from_secs(10))).expect("the fake got no lease");
    // Pixels inline in one message over the limit every message has (a chunk's size, not a tile's).
    let mut r = result_filled(&a, 0.0);
    r.pixels = vec![0u8; hemifarm_proto::MAX_WORK_MESSAGE_BYTES + 1].into();
    rt.block_on(fake.send(Msg::Result(r)));
    let end = rt.block_on(fake.closed(Duration::from_secs(20)));
    assert!(end.is_some(), "the session outlived an oversized message");
    // A result announcing more pixels than a tile may hold is refused before any is read
    // (after a second: such lines are throttled to one a second).
    std::thread::sleep(Duration::from_millis(1100));
    let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, "bigger", 1)).unwrap();
    let mut r = result_filled(&a, 0.0);
    r.pixels = Default::default();
    r.pixel_bytes = hemifarm_proto::MAX_TILE_BYTES as u64 + 4;
    rt.block_on(fake.send(Msg::Result(r)));
    assert!(rt.block_on(fake.closed(Duration::from_secs(20))).is_some(), "the session outlived an oversized tile");
    f.assert_done_identical(&id);
    let log = f.c.log_text();
    assert!(log.contains(&format!("message limit {} bytes", hemifarm_proto::MAX_WORK_MESSAGE_BYTES)), "no line names the limit");
    assert!(log.contains(&format!("more than a tile may hold ({})", hemifarm_proto::MAX_TILE_BYTES)), "no line names the tile limit");
    assert!(f.counter("worker_messages_malformed") >= 2);
}

#[test]
fn a_hello_flood_leaves_the_real_worker_working() {
    let f = farm("flood", &["--max-sessions-per-credential", "8"]);
    let rt = runtime();
    let id = f.submit();
    // 2,000 hellos of 1,024 slots, 200 at a time, each held 50 ms.
    let url = f.url();
    rt.block_on(async {
        for batch in 0..10 {
            let mut tasks = Vec::new();
            for n in 0..200 {
                let url = url.clone();
                tasks.push(tokio::spawn(async move {
                    if let Ok(fake) = Fake::connect(&url, FAKE, &format!("flood-{batch}-{n}"), 1024).await {
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        drop(fake);
                    }
                }));
            }
            for t in tasks {
                let _ = t.await;
            }
        }
    });
    assert!(f.counter("worker_sessions_refused") > 0, "the cap never bound");
    f.assert_done_identical(&id);
}

#[test]
fn untrusted_strings_reach_the_log_escaped_and_cut() {
    let f = farm("strings", &[]);
    let rt = runtime();
    let forged = "x\n1999-01-01T00:00:00.000000Z  INFO hemifarm: stitching: done";
    let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, "evil\nINFO forged worker line", 1)).unwrap();
    let id = f.submit();
    let a = rt.block_on(fake.assignment(Duration::from_secs(10))).expect("the fake got no lease");
    // The longest job id a message may carry (a result's header is held to 4 MiB, like every
    // message but a tile's chunks: a 20 MB one ends the stream, `an_oversized_message_…`).
    for job_id in [forged.to_string(), "j".repeat(3 << 20)] {
        let mut r = result_filled(&a, 0.0);
        r.attempt_id = a.attempt_id ^ 0x5555;
        r.job_id = job_id;
        rt.block_on(fake.send_result(&r));
    }
    rt.block_on(fake.send(Msg::Error(TileError { attempt_id: a.attempt_id, message: format!("{forged}{}", "m".repeat(1 << 20)) })));
    f.c.http.wait_for(Duration::from_secs(10), "the error", || (f.c.http.job(&id)["attempts"]["retries"] == 1).then_some(()));
    drop(fake);
    f.assert_done_identical(&id);
    let log = f.c.log_text();
    assert!(!log.lines().any(|l| l.starts_with("1999-01-01T00:00:00") || l.starts_with("INFO forged")), "a forged line in the log");
    assert!(log.len() < 256 * 1024, "the log grew by {} bytes", log.len());
}

#[test]
fn junk_results_cost_counters_not_log_lines() {
    let f = farm("junk", &[]);
    let rt = runtime();
    let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, "junk", 1)).unwrap();
    let id = f.submit();
    let a = rt.block_on(fake.assignment(Duration::from_secs(10))).expect("the fake got no lease");
    let n = 20_000u64;
    rt.block_on(async {
        for i in 0..n {
            let mut r = result_filled(&a, 0.0);
            r.attempt_id = i.wrapping_mul(0x9e37_79b9_7f4a_7c15);
            r.pixels = Vec::new().into();
            fake.send(Msg::Result(r)).await;
        }
    });
    f.c.http.wait_for(Duration::from_secs(30), "the junk to be read", || (f.counter("results_fenced") >= n).then_some(()));
    drop(fake);
    f.assert_done_identical(&id);
    let lines = f.c.log_text().lines().filter(|l| l.contains("result rejected")).count();
    assert!(lines < 100, "{lines} log lines for {n} junk results");
}

#[test]
fn worker_credentials_and_the_api_token_are_apart() {
    let f = farm("apart", &[]);
    let id = f.submit();
    let as_worker = hemifarm_e2e::Http::new(f.c.http_port, Some(REAL.into()));
    let r = as_worker.request(reqwest::Method::DELETE, &format!("/v1/jobs/{id}")).send().unwrap();
    assert_eq!(r.status().as_u16(), 401, "a worker credential called the API");
    assert_eq!(as_worker.raw_get("/v1/jobs").unwrap().status().as_u16(), 401);
    let rt = runtime();
    let e = rt.block_on(Fake::connect(&f.url(), API, "api", 1)).err().expect("the API token leased tiles");
    assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
    f.assert_done_identical(&id);
}

#[test]
fn with_verify_fraction_one_a_plausible_lie_never_lands_and_the_liar_is_blocklisted() {
    let f = farm("verify", &["--verify-fraction", "1", "--worker-token", REAL2]);
    let _second = f.c.start_worker(f.dir.path(), "real2", &["--slots", "1", "--token", REAL2]);
    f.c.wait_workers(2);
    let rt = runtime();
    let mut fake = rt.block_on(Fake::connect(&f.url(), FAKE, "liar", 4)).unwrap();
    let id = f.submit();
    // Finite, non-negative, the right shape: every value check passes. Only a second render
    // can tell. The fake lies until the farm ends its session.
    let mut lied = 0;
    while let Some(a) = rt.block_on(fake.assignment(Duration::from_secs(30))) {
        rt.block_on(fake.send_result(&result_filled(&a, 0.25)));
        lied += 1;
    }
    assert!(lied >= 1, "the fake got no work");
    let job = f.assert_done_identical(&id);
    assert_eq!(job["tiles"]["done"], 16, "{job}");
    assert_eq!(f.counter("workers_blocklisted"), 1);
    assert!(f.counter("verify_mismatches") >= 1);
    assert!(f.counter("tiles_verified") >= 16, "every tile was rendered twice");
    let e = rt.block_on(Fake::connect(&f.url(), FAKE, "liar-again", 1)).err().expect("a blocklisted credential connected again");
    assert!(e.message().contains("blocklisted"), "{e}");
    let log = f.c.log_text();
    assert!(log.contains("verification mismatch") && log.contains("worker blocklisted"), "no log line names the liar");
    // The honest workers are still there, under their own credentials.
    let workers = f.c.http.get("/v1/workers")["workers"].as_array().unwrap().clone();
    assert_eq!(workers.len(), 2, "{workers:?}");
    assert!(workers.iter().all(|w| w["credential"].as_str().is_some_and(|c| c.starts_with("cred-"))), "{workers:?}");
}
