//! No tile is lost (ARCHITECTURE.md invariant 3): a worker killed mid-job, a coordinator killed and
//! restarted mid-job, and a stalled worker all end in the same EXR as a local render.
//!
//! These tests measure timing-sensitive behaviour on a shared 2-core machine, so they run one
//! at a time (a process-wide lock) rather than in parallel.

use hemifarm_e2e::{Coordinator, TempDir, assert_identical, local_render, scene, signal};
use std::sync::Mutex;
use std::time::{Duration, Instant};

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

const SETTINGS: &str = r#"{"width":128,"height":128,"spp":96,"tile_size":16}"#;
const ARGS: &[&str] = &["--width", "128", "--height", "128", "--spp", "96", "--tile", "16"];

/// Rule 1: the farm's EXR for job `id` equals `hemifarm render` of room.gltf with `args`, byte for byte.
fn assert_job_matches_local_render(c: &Coordinator, id: &str, dir: &TempDir, args: &[&str]) {
    let farm = dir.path().join("farm.exr");
    c.http.download(id, &farm);
    let local = dir.path().join("local.exr");
    local_render(&scene("room.gltf"), &local, args);
    assert_identical(&farm, &local);
}

fn done(job: &serde_json::Value) -> u64 {
    job["tiles"]["done"].as_u64().unwrap()
}

#[test]
fn worker_sigkill_mid_job_loses_no_tile() {
    let _g = serial();
    let dir = TempDir::new("killworker");
    // A long lease timeout: recovery must come from the broken stream, not from expiry.
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--lease-timeout", "600"]);
    let mut a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    let id = c.http.submit_ok(&scene("room.gltf"), SETTINGS);
    c.http.wait_for(Duration::from_secs(60), "a few tiles", || (done(&c.http.job(&id)) >= 6).then_some(()));
    a.child.kill().unwrap();
    a.child.wait().unwrap();
    let killed_at = Instant::now();
    let job = c.http.wait_terminal(&id, Duration::from_secs(90));
    assert_eq!(job["state"], "done", "{job}");
    assert!(job["attempts"]["leases_lost"].as_u64().unwrap() >= 1, "worker-a held no lease when killed? {job}");
    assert_eq!(job["attempts"]["leases_expired"], 0, "{job}");
    // Requeued at once, not after the 600 s lease timeout.
    assert!(killed_at.elapsed() < Duration::from_secs(60));
    let workers = c.http.get("/v1/workers");
    assert_eq!(workers["workers"].as_array().unwrap().len(), 1, "{workers}");

    assert_job_matches_local_render(&c, &id, &dir, ARGS);
}

#[test]
fn coordinator_sigkill_and_restart_resumes_with_finished_tiles_kept() {
    let _g = serial();
    let dir = TempDir::new("killcoord");
    let mut c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let _a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    let _b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    c.wait_workers(2);
    let id = c.http.submit_ok(&scene("room.gltf"), SETTINGS);
    let before = c.http.wait_for(Duration::from_secs(60), "some tiles", || {
        let j = c.http.job(&id);
        (done(&j) >= 10).then_some(j)
    });
    c.kill_and_restart();
    // The job was acknowledged tile by tile only once durable, so at least every tile counted
    // done before the kill is back, without being rendered again.
    let after = c.http.job(&id);
    let total = after["tiles"]["total"].as_u64().unwrap();
    let resumed = after["tiles"]["resumed"].as_u64().unwrap();
    assert!(resumed >= done(&before), "resumed {resumed} < {} done before the kill", done(&before));
    assert!(resumed < total, "the job finished before the kill; nothing was resumed");
    assert_ne!(after["state"], "queued", "{after}");
    // The workers reconnect by themselves (backoff) and finish the job.
    let job = c.http.wait_terminal(&id, Duration::from_secs(90));
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["tiles"]["resumed"].as_u64().unwrap(), resumed);
    // Workers rendered only what was missing: tiles done by this coordinator's workers.
    let workers = c.http.get("/v1/workers");
    let rendered: u64 = workers["workers"].as_array().unwrap().iter().map(|w| w["tiles_done"].as_u64().unwrap()).sum();
    assert_eq!(rendered, total - resumed, "{workers}");

    assert_job_matches_local_render(&c, &id, &dir, ARGS);
}

#[test]
fn stalled_worker_is_released_after_lease_timeout_and_its_late_result_fenced() {
    let _g = serial();
    let dir = TempDir::new("stall");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--lease-timeout", "1.5"]);
    let a = c.start_worker(dir.path(), "worker-a", &["--slots", "1"]);
    c.wait_workers(1);
    // Four big tiles of about a second each: worker-a is surely inside one when stopped.
    let settings = r#"{"width":64,"height":64,"spp":640,"tile_size":32}"#;
    let id = c.http.submit_ok(&scene("room.gltf"), settings);
    c.http.wait_for(Duration::from_secs(30), "worker-a to hold a lease", || {
        (c.http.job(&id)["tiles"]["running"].as_u64().unwrap() >= 1).then_some(())
    });
    signal(&a.child, "STOP");
    let b = c.start_worker(dir.path(), "worker-b", &["--slots", "1"]);
    let job = c.http.wait_terminal(&id, Duration::from_secs(90));
    assert_eq!(job["state"], "done", "{job}");
    assert!(job["attempts"]["leases_expired"].as_u64().unwrap() >= 1, "{job}");
    assert_eq!(job["attempts"]["leases_lost"], 0, "the stalled worker's stream broke instead: {job}");

    // Woken up, worker-a finishes its stale tile and delivers it: the coordinator refuses it.
    signal(&a.child, "CONT");
    let fenced = c.http.wait_for(Duration::from_secs(30), "the late result to be fenced", || {
        let j = c.http.job(&id);
        let n = j["attempts"]["results_fenced"].as_u64().unwrap();
        (n >= 1).then_some(n)
    });
    assert!(fenced >= 1);
    let workers = c.http.get("/v1/workers");
    let wa = workers["workers"].as_array().unwrap().iter().find(|w| w["id"] == "worker-a").cloned().unwrap();
    assert!(wa["results_fenced"].as_u64().unwrap() >= 1, "{workers}");
    assert!(wa["leases_expired"].as_u64().unwrap() >= 1, "{workers}");
    // Its slot is free again once its stale tile was answered.
    c.http.wait_for(Duration::from_secs(10), "worker-a's slot to free up", || {
        let w = c.http.get("/v1/workers");
        let wa = w["workers"].as_array().unwrap().iter().find(|w| w["id"] == "worker-a").cloned().unwrap();
        (wa["busy"] == 0).then_some(())
    });
    drop(b);

    assert_job_matches_local_render(&c, &id, &dir, &["--width", "64", "--height", "64", "--spp", "640", "--tile", "32"]);
}
