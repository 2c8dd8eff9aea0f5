//! Control of running work end to end, through the `hemifarm` CLI against the real binaries:
//! a paused job leases nothing (its leased tiles finish), resumes and ends bit-identical to
//! `hemifarm render`; a requeued frame is rendered again and still equals `render --frame N`;
//! a drained worker takes no tiles until undrained; and only a job's owner or an admin may
//! pause it (403 otherwise).

use hemifarm_e2e::{Coordinator, Http, TempDir, assert_identical, bin, local_render, scene};
use serde_json::Value;
use std::process::Command;
use std::time::Duration;

const ROOT: &str = "control-e2e-root";

/// `hemifarm ARGS… --server URL --token TOKEN`: stdout, asserting success.
fn cli(c: &Coordinator, token: &str, args: &[&str]) -> String {
    let o = Command::new(bin("hemifarm"))
        .args(args)
        .args(["--server", &format!("http://127.0.0.1:{}", c.http_port), "--token", token])
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    assert!(o.status.success(), "hemifarm {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Waits for a second with nothing more done; returns the job then.
fn settled(h: &Http, id: &str) -> Value {
    h.wait_for(Duration::from_secs(60), "the leased tiles to finish", || {
        let j = h.job(id);
        (j["tiles"]["running"] == 0).then_some(())
    });
    let before = h.job(id)["tiles"]["done"].clone();
    std::thread::sleep(Duration::from_secs(1));
    let j = h.job(id);
    assert_eq!(j["tiles"]["done"], before, "tiles were rendered while paused: {j}");
    j
}

#[test]
fn pause_resume_requeue_and_drain_from_the_cli() {
    let dir = TempDir::new("control");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0", "--token", ROOT]);
    let args = ["--width", "48", "--height", "32", "--spp", "4", "--tile", "16"];
    let settings = r#"{"width":48,"height":32,"spp":4,"tile_size":16}"#;

    // Paused before any worker: the worker that comes gets nothing; resumed, it ends bit-identical.
    let id = c.http.submit_ok(&scene("room.gltf"), settings);
    assert_eq!(cli(&c, ROOT, &["pause", &id]).trim(), format!("{id} paused"));
    let _w = c.start_worker(dir.path(), "w1", &["--slots", "1"]);
    c.wait_workers(1);
    let j = settled(&c.http, &id);
    assert_eq!((j["state"].as_str(), j["tiles"]["done"].as_u64()), (Some("paused"), Some(0)), "{j}");
    assert!(c.http.raw_get("/metrics").unwrap().text().unwrap().contains("hemifarm_jobs{state=\"paused\"} 1"));
    assert_eq!(cli(&c, ROOT, &["resume", &id]).trim(), format!("{id} queued"), "it never started");
    assert_eq!(c.http.wait_terminal(&id, Duration::from_secs(120))["state"], "done");
    let (farm, local) = (dir.path().join("farm.exr"), dir.path().join("local.exr"));
    c.http.download(&id, &farm);
    local_render(&scene("room.gltf"), &local, &args);
    assert_identical(&farm, &local);

    // Paused while running: the tiles in flight finish, nothing more is leased; then canceled.
    let long = c.http.submit_ok(&scene("room.gltf"), r#"{"width":256,"height":256,"spp":512,"tile_size":16}"#);
    c.http.wait_for(Duration::from_secs(60), "the long job to run", || (c.http.job(&long)["tiles"]["running"] != 0).then_some(()));
    assert!(cli(&c, ROOT, &["pause", &long]).contains("paused"));
    let j = settled(&c.http, &long);
    assert!(j["tiles"]["done"].as_u64().unwrap() < j["tiles"]["total"].as_u64().unwrap(), "{j}");
    let r = c.http.request(reqwest::Method::POST, &format!("/v1/jobs/{long}/cancel")).send().unwrap();
    assert_eq!(r.status().as_u16(), 200, "a paused job can be canceled");

    // A requeued frame renders again (the worker does its 6 tiles once more) and is the same bits.
    let common = ["--width", "48", "--height", "32", "--spp", "4", "--tile", "16"];
    let frames = c.http.submit_ok(&scene("room_moving_cube.gltf"), r#"{"width":48,"height":32,"spp":4,"tile_size":16,"frames":"0-24:12"}"#);
    assert_eq!(c.http.wait_terminal(&frames, Duration::from_secs(120))["state"], "done");
    let tiles_done = |h: &Http| h.get("/v1/workers")["workers"][0]["tiles_done"].as_u64().unwrap();
    let before = tiles_done(&c.http);
    let out = cli(&c, ROOT, &["requeue", &frames, "--frame", "12"]);
    assert!(out.contains("running") && out.contains("12 of 18 tiles"), "{out}");
    assert_eq!(c.http.wait_terminal(&frames, Duration::from_secs(120))["state"], "done");
    assert_eq!(tiles_done(&c.http), before + 6, "frame 12's tiles were rendered again");
    let r = c.http.raw_get(&format!("/v1/jobs/{frames}/frames/12/result")).unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let (farm12, local12) = (dir.path().join("farm12.exr"), dir.path().join("local12.exr"));
    std::fs::write(&farm12, r.bytes().unwrap()).unwrap();
    let mut a: Vec<&str> = common.to_vec();
    a.extend(["--frame", "12"]);
    local_render(&scene("room_moving_cube.gltf"), &local12, &a);
    assert_identical(&farm12, &local12);
    let r = c.http.request(reqwest::Method::POST, &format!("/v1/jobs/{frames}/frames/13/requeue")).send().unwrap();
    assert_eq!(r.status().as_u16(), 404, "not one of its frames");

    // A drained worker finishes and takes nothing; undrained, the job runs.
    assert!(cli(&c, ROOT, &["drain", "w1"]).contains("draining"));
    assert_eq!(c.http.get("/v1/workers")["workers"][0]["draining"], true);
    let queued = c.http.submit_ok(&scene("tiny.gltf"), r#"{"width":16,"height":16,"spp":2}"#);
    let j = settled(&c.http, &queued);
    assert_eq!((j["state"].as_str(), j["tiles"]["done"].as_u64()), (Some("queued"), Some(0)), "{j}");
    assert!(cli(&c, ROOT, &["undrain", "w1"]).contains("taking tiles"));
    assert_eq!(c.http.wait_terminal(&queued, Duration::from_secs(60))["state"], "done");
    let r = c.http.request(reqwest::Method::POST, "/v1/workers/nobody/drain").send().unwrap();
    assert_eq!(r.status().as_u16(), 404);

    // Only the owner or an admin pauses a job: a viewer's and another submitter's pause are 403s.
    let tok = |name: &str, role: &str| cli(&c, ROOT, &["token", "create", name, "--role", role]).lines().last().unwrap().to_string();
    let (ann, bob, val) = (tok("ann", "submitter"), tok("bob", "submitter"), tok("val", "viewer"));
    let ann_h = Http::new(c.http_port, Some(ann.clone()));
    let mine = ann_h.submit_ok(&scene("room.gltf"), r#"{"width":256,"height":256,"spp":512,"tile_size":16}"#);
    for t in [&bob, &val] {
        let r = Http::new(c.http_port, Some(t.clone())).request(reqwest::Method::POST, &format!("/v1/jobs/{mine}/pause")).send().unwrap();
        assert_eq!(r.status().as_u16(), 403);
        let v: Value = r.json().unwrap();
        assert_eq!(v["error"]["code"], "forbidden", "{v}");
    }
    assert!(cli(&c, &ann, &["pause", &mine]).contains("paused"));
    assert!(cli(&c, ROOT, &["resume", &mine]).contains(&mine), "an admin resumes anyone's job");
    let r = ann_h.request(reqwest::Method::POST, "/v1/workers/w1/drain").send().unwrap();
    assert_eq!(r.status().as_u16(), 403, "draining is an admin's");
    let r = ann_h.request(reqwest::Method::POST, &format!("/v1/jobs/{mine}/cancel")).send().unwrap();
    assert_eq!(r.status().as_u16(), 200);
}
