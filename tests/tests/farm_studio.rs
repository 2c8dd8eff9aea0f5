//! The studio's scheduling features end to end, against the real binaries: fair share between
//! owners (`serve --share`) and a one-tile job served at once behind a job of 10,000 tiles;
//! `after` (a job waits for others, across a restart, and fails naming the one that failed or
//! was deleted; unknown ids are a 400); `max_workers`; worker tags and `requires` (a job no
//! worker can serve says so). The scheduling checks use fake workers over gRPC
//! (`hemifarm_e2e::fake_worker`), which take tiles and answer exactly when the test says, so
//! who gets which tile is decided by the coordinator alone.

use hemifarm_e2e::fake_worker::{Fake, result_filled, runtime};
use hemifarm_e2e::{Coordinator, Http, TempDir, bin, scene};
use hemifarm_proto::v1::Assignment;
use serde_json::Value;
use std::collections::HashMap;
use std::process::Command;
use std::time::Duration;

const ROOT: &str = "studio-e2e-root";
const WAIT: Duration = Duration::from_secs(20);

/// A submitter token named `name`, made with `hemifarm token create`.
fn submitter(c: &Coordinator, name: &str) -> Http {
    let o = Command::new(bin("hemifarm"))
        .args(["token", "create", name, "--role", "submitter", "--server", &c.http.base, "--token", ROOT])
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    assert!(o.status.success(), "token create: {}", String::from_utf8_lossy(&o.stderr));
    let token = String::from_utf8_lossy(&o.stdout).lines().last().unwrap().to_string();
    Http::new(c.http_port, Some(token))
}

/// A job of `w`×`h` pixels of the tiny scene in 8×8 tiles (one sample), with extra settings.
fn job(h: &Http, w: u32, ht: u32, extra: &str) -> String {
    h.submit_ok(&scene("tiny.gltf"), &format!(r#"{{"width":{w},"height":{ht},"spp":1,"tile_size":8{extra}}}"#))
}

/// `n` assignments of `f`.
fn take(rt: &tokio::runtime::Runtime, f: &mut Fake, n: usize) -> Vec<Assignment> {
    (0..n).map(|_| rt.block_on(f.assignment(WAIT)).expect("an assignment")).collect()
}

fn deliver(rt: &tokio::runtime::Runtime, f: &Fake, a: &Assignment) {
    assert!(rt.block_on(f.send_result(&result_filled(a, 0.5))));
}

#[test]
fn owners_share_by_weight_and_a_one_tile_job_is_served_next() {
    let dir = TempDir::new("share");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--token", ROOT, "--share", "ann=3"]);
    let (ann, bob) = (submitter(&c, "ann"), submitter(&c, "bob"));
    // ann's job of 10,000 tiles first, then bob's: FIFO would give ann every slot.
    let big = job(&ann, 800, 800, "");
    assert_eq!(ann.job(&big)["tiles"]["total"], 10_000);
    let bobs = job(&bob, 256, 256, "");
    let rt = runtime();
    let mut f = rt.block_on(Fake::connect(&c.grpc_url(), ROOT, "f1", 8)).unwrap();
    let held = take(&rt, &mut f, 8);
    let count = |v: &[Assignment], id: &str| v.iter().filter(|a| a.job_id == id).count();
    assert_eq!((count(&held, &big), count(&held, &bobs)), (6, 2), "weights 3:1 over 8 slots");

    // ann's one-tile job: the next slot ann gets is its, not the 10,000-tile job's.
    let small = job(&ann, 8, 8, "");
    let a = held.iter().find(|a| a.job_id == big).unwrap();
    deliver(&rt, &f, a);
    let next = take(&rt, &mut f, 1);
    assert_eq!(next[0].job_id, small, "the one-tile job is served at the first slot its owner frees");
    // bob's freed slot stays bob's: he is at his share, not above it.
    deliver(&rt, &f, held.iter().find(|a| a.job_id == bobs).unwrap());
    assert_eq!(take(&rt, &mut f, 1)[0].job_id, bobs);
    deliver(&rt, &f, &next[0]);
    assert_eq!(ann.wait_terminal(&small, WAIT)["state"], "done");

    // A bad --share is refused at start, naming it.
    let o = Command::new(bin("hemifarm")).args(["serve", "--share", "ann=0", "--data-dir"]).arg(dir.path().join("d2")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("ann=0"), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn after_waits_across_a_restart_and_fails_naming_what_failed() {
    let dir = TempDir::new("after");
    let mut c = Coordinator::start(dir.path(), &["--local-workers", "0", "--token", ROOT]);
    let h = Http::new(c.http_port, Some(ROOT.into()));
    let a = job(&h, 16, 16, "");
    let b = job(&h, 16, 16, &format!(r#","after":["{a}","{a}"]"#));
    let chained = job(&h, 16, 16, &format!(r#","after":["{b}"]"#));
    let s = h.job(&b);
    assert_eq!(
        (s["state"].as_str(), s["after"].clone(), s["waiting_for"].clone()),
        (Some("waiting"), serde_json::json!([a]), serde_json::json!([a])),
        "{s}"
    );
    assert_eq!(h.job(&chained)["state"], "waiting");

    // Unknown ids, and jobs that can never be done, are refused with a 400 naming them.
    let (status, v) = h.submit(std::fs::read(scene("tiny.gltf")).unwrap(), r#"{"after":["0123456789abcdef"]}"#);
    assert_eq!((status, v["error"]["code"].as_str()), (400, Some("bad_request")), "{v}");
    assert!(v["error"]["message"].as_str().unwrap().contains("0123456789abcdef"), "{v}");
    let d = job(&h, 16, 16, "");
    let e = job(&h, 16, 16, &format!(r#","after":["{d}"]"#));
    assert_eq!(h.request(reqwest::Method::POST, &format!("/v1/jobs/{d}/cancel")).send().unwrap().status().as_u16(), 200);
    let s = h.job(&e);
    assert_eq!(s["state"], "failed", "{s}");
    assert!(s["error"].as_str().unwrap().contains(&d) && s["error"].as_str().unwrap().contains("canceled"), "{s}");
    let (status, v) = h.submit(std::fs::read(scene("tiny.gltf")).unwrap(), &format!(r#"{{"after":["{d}"]}}"#));
    assert!(status == 400 && v["error"]["message"].as_str().unwrap().contains("canceled"), "{status} {v}");
    let g = job(&h, 16, 16, "");
    let gw = job(&h, 16, 16, &format!(r#","after":["{g}"]"#));
    assert_eq!(h.request(reqwest::Method::DELETE, &format!("/v1/jobs/{g}")).send().unwrap().status().as_u16(), 204);
    let s = h.job(&gw);
    assert!(s["state"] == "failed" && s["error"].as_str().unwrap().contains("deleted"), "{s}");

    // A restart keeps the waiting; then a worker renders a, and b and the chain follow in order.
    c.kill_and_restart();
    let s = h.job(&b);
    assert_eq!((s["state"].as_str(), s["waiting_for"].clone()), (Some("waiting"), serde_json::json!([a])), "{s}");
    let _w = c.start_worker(dir.path(), "w1", &["--slots", "1"]);
    let last = h.wait_terminal(&chained, Duration::from_secs(60));
    assert_eq!(last["state"], "done", "{last}");
    let (ja, jb) = (h.job(&a), h.job(&b));
    assert!(jb["started_at"].as_f64().unwrap() >= ja["finished_at"].as_f64().unwrap(), "b started before a was done: {ja} {jb}");
    assert!(last["started_at"].as_f64().unwrap() >= jb["finished_at"].as_f64().unwrap());
}

#[test]
fn max_workers_caps_the_sessions_holding_a_job() {
    let dir = TempDir::new("maxw");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--token", ROOT]);
    let h = Http::new(c.http_port, Some(ROOT.into()));
    let capped = job(&h, 256, 256, r#","priority":10,"max_workers":2"#);
    assert_eq!(h.job(&capped)["max_workers"], 2);
    let other = job(&h, 256, 256, "");
    let rt = runtime();
    let mut fakes: Vec<Fake> = (0..3).map(|i| rt.block_on(Fake::connect(&c.grpc_url(), ROOT, &format!("f{i}"), 1)).unwrap()).collect();
    let mut got: Vec<Assignment> = fakes.iter_mut().map(|f| take(&rt, f, 1).remove(0)).collect();
    let jobs: Vec<&str> = got.iter().map(|a| a.job_id.as_str()).collect();
    assert_eq!(jobs, [capped.as_str(), capped.as_str(), other.as_str()], "the third session is kept off the higher-priority job");
    // Round after round, the capped job never has a third holder.
    for _ in 0..3 {
        for (f, a) in fakes.iter_mut().zip(got.iter_mut()) {
            deliver(&rt, f, a);
            *a = take(&rt, f, 1).remove(0);
        }
        let holders: HashMap<&str, usize> = got.iter().fold(HashMap::new(), |mut m, a| {
            *m.entry(a.job_id.as_str()).or_default() += 1;
            m
        });
        assert_eq!(holders.get(capped.as_str()), Some(&2), "{holders:?}");
    }
    let (status, v) = h.submit(std::fs::read(scene("tiny.gltf")).unwrap(), r#"{"max_workers":0}"#);
    assert!(status == 422 && v["error"]["message"].as_str().unwrap().contains("max_workers"), "{status} {v}");
}

#[test]
fn tags_route_jobs_and_a_job_nobody_can_serve_says_so() {
    let dir = TempDir::new("tags");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--token", ROOT]);
    let h = Http::new(c.http_port, Some(ROOT.into()));
    let _plain = c.start_worker(dir.path(), "plain", &["--slots", "1"]);
    c.wait_workers(1);
    let gpu = job(&h, 16, 16, r#","requires":["gpu"]"#);
    let any = job(&h, 16, 16, "");
    assert_eq!(h.wait_terminal(&any, Duration::from_secs(60))["state"], "done");
    let s = h.job(&gpu);
    assert_eq!((s["state"].as_str(), s["tiles"]["done"].as_u64()), (Some("queued"), Some(0)), "{s}");
    assert!(s["unservable"].as_str().unwrap().contains("gpu"), "{s}");
    let _tagged = c.start_worker(dir.path(), "tagged", &["--slots", "1", "--tag", "gpu", "--tag", "bigmem"]);
    let s = h.wait_terminal(&gpu, Duration::from_secs(60));
    assert!(s["state"] == "done" && s["unservable"].is_null(), "{s}");
    let workers: Value = h.get("/v1/workers");
    let by_id = |id: &str| workers["workers"].as_array().unwrap().iter().find(|w| w["id"] == id).unwrap().clone();
    assert_eq!(by_id("tagged")["tags"], serde_json::json!(["gpu", "bigmem"]));
    assert_eq!(by_id("plain")["tiles_done"], 4, "the untagged worker rendered only the job without requires");
    assert_eq!(by_id("tagged")["tiles_done"], 4);

    let (status, v) = h.submit(std::fs::read(scene("tiny.gltf")).unwrap(), r#"{"requires":["a b"]}"#);
    assert!(status == 422 && v["error"]["message"].as_str().unwrap().contains("requires"), "{status} {v}");
    let o = Command::new(bin("hemifarm-worker")).args(["--coordinator", &c.grpc_url(), "--tag", "a b"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--tag"), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn finished_jobs_are_deleted_by_age_with_their_files() {
    let dir = TempDir::new("retention");
    let mut c = Coordinator::start(dir.path(), &["--local-workers", "0", "--token", ROOT]);
    let h = Http::new(c.http_port, Some(ROOT.into()));
    let _w = c.start_worker(dir.path(), "w1", &["--slots", "1"]);
    // One after the other, so the second finishes later.
    let old = job(&h, 16, 16, "");
    assert_eq!(h.wait_terminal(&old, Duration::from_secs(60))["state"], "done");
    let kept = job(&h, 16, 16, "");
    assert_eq!(h.wait_terminal(&kept, Duration::from_secs(60))["state"], "done");
    let jobs_dir = c.data_dir.join("jobs");
    let files = |id: &str| jobs_dir.join(id);
    assert!(files(&old).exists());
    let cut = h.job(&old)["finished_at"].as_f64().unwrap() + 1e-3;

    // Admins only; `before` is required; a state that is not finished is refused.
    let ann = submitter(&c, "ann");
    let purge = |h: &Http, q: &str| h.request(reqwest::Method::DELETE, &format!("/v1/jobs?{q}")).send().unwrap();
    assert_eq!(purge(&ann, &format!("state=done&before={cut}")).status().as_u16(), 403);
    assert_eq!(purge(&h, "state=done").status().as_u16(), 400);
    assert_eq!(purge(&h, &format!("state=running&before={cut}")).status().as_u16(), 400);
    let r = purge(&h, &format!("state=done&before={cut}"));
    assert_eq!(r.status().as_u16(), 200);
    let v: Value = r.json().unwrap();
    assert_eq!(v["deleted"], serde_json::json!([old]), "{v}");
    assert_eq!(h.raw_get(&format!("/v1/jobs/{old}")).unwrap().status().as_u16(), 404);
    assert!(!files(&old).exists(), "its files are gone too");
    assert_eq!(h.job(&kept)["state"], "done");

    // --keep-days: at start, jobs finished longer ago than that are deleted.
    c.args.extend(["--keep-days".to_string(), "0.00001".to_string()]);
    std::thread::sleep(Duration::from_secs(1));
    c.kill_and_restart();
    h.wait_for(Duration::from_secs(20), "the kept job to be deleted by age", || {
        (h.raw_get(&format!("/v1/jobs/{kept}")).unwrap().status().as_u16() == 404).then_some(())
    });
    assert!(!files(&kept).exists());
}
