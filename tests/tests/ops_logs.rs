//! Structured logs and the worker's probe endpoint, on the real binaries: `hemifarm serve` and
//! `hemifarm-worker` with `--log-format json` write one JSON object per line, and a tile's
//! events carry its job, tile, attempt and worker ids on both sides; `--health-listen` answers
//! `/healthz`, and `/readyz` follows whether the coordinator can be reached.

use hemifarm_e2e::{TempDir, bin, free_port, scene};
use serde_json::Value;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn spawn(cmd: &mut Command, log: &Path) -> Child {
    let out = std::fs::File::create(log).unwrap();
    cmd.stdin(Stdio::null())
        .stdout(out.try_clone().unwrap())
        .stderr(out)
        .env_remove("HEMIFARM_TOKEN")
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"))
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn wait<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let t = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(t.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every line of a JSON log, parsed; `allow_plain` lines (the serve banner) are skipped.
fn json_lines(log: &Path, allow_plain: &[&str]) -> Vec<Value> {
    let text = std::fs::read_to_string(log).unwrap();
    let mut out = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        if allow_plain.iter().any(|p| line.starts_with(p)) {
            continue;
        }
        let v: Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{}: not a JSON line ({e}): {line}", log.display()));
        assert!(v["timestamp"].is_string() && v["level"].is_string() && v["fields"].is_object(), "{line}");
        out.push(v);
    }
    out
}

fn status(http: &reqwest::blocking::Client, url: &str) -> Option<u16> {
    http.get(url).send().ok().map(|r| r.status().as_u16())
}

#[test]
fn json_logs_carry_job_tile_attempt_and_worker_ids_and_worker_probes_answer() {
    let dir = TempDir::new("ops-logs");
    let (http_port, grpc_port, health_port) = (free_port(), free_port(), free_port());
    let serve_log = dir.path().join("serve.log");
    let worker_log = dir.path().join("worker.log");
    let mut coordinator = Killed(spawn(
        Command::new(bin("hemifarm"))
            .args(["serve", "--local-workers", "0", "--log-format", "json"])
            .arg(format!("--listen=127.0.0.1:{http_port}"))
            .arg(format!("--grpc-listen=127.0.0.1:{grpc_port}"))
            .arg("--data-dir")
            .arg(dir.path().join("data"))
            .env("RUST_LOG", "info,hemifarm_coordinator=debug"),
        &serve_log,
    ));
    let http = reqwest::blocking::Client::builder().timeout(Duration::from_secs(10)).build().unwrap();
    let base = format!("http://127.0.0.1:{http_port}");
    wait("the coordinator", Duration::from_secs(20), || (status(&http, &format!("{base}/healthz")) == Some(200)).then_some(()));
    let _worker = Killed(spawn(
        Command::new(bin("hemifarm-worker"))
            .arg(format!("--coordinator=http://127.0.0.1:{grpc_port}"))
            .args(["--slots", "1", "--id", "logtest-worker", "--log-format", "json"])
            .arg(format!("--health-listen=127.0.0.1:{health_port}"))
            .env("RUST_LOG", "info,hemifarm_worker=debug"),
        &worker_log,
    ));
    let probe = format!("http://127.0.0.1:{health_port}");
    wait("the worker's /healthz", Duration::from_secs(20), || (status(&http, &format!("{probe}/healthz")) == Some(200)).then_some(()));
    assert_eq!(status(&http, &format!("{probe}/readyz")), Some(200));

    let form = reqwest::blocking::multipart::Form::new()
        .part("scene", reqwest::blocking::multipart::Part::bytes(std::fs::read(scene("tiny.gltf")).unwrap()).file_name("tiny.gltf"))
        .text("settings", r#"{"width":32,"height":32,"spp":2,"tile_size":16}"#);
    let r = http.post(format!("{base}/v1/jobs")).multipart(form).send().unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let id = r.json::<Value>().unwrap()["id"].as_str().unwrap().to_string();
    wait("the job", Duration::from_secs(60), || {
        let v: Value = http.get(format!("{base}/v1/jobs/{id}")).send().ok()?.json().ok()?;
        (v["state"] == "done").then_some(())
    });

    // The coordinator: the submission and each stored tile, with their ids.
    std::thread::sleep(Duration::from_millis(200));
    let lines = json_lines(&serve_log, &["hemifarm: "]);
    assert!(
        lines.iter().any(|l| l["fields"]["message"] == "job submitted" && l["fields"]["job"] == id.as_str()),
        "no 'job submitted' event for {id}"
    );
    let stored: Vec<&Value> = lines.iter().filter(|l| l["fields"]["message"] == "tile stored").collect();
    assert_eq!(stored.len(), 4, "one 'tile stored' event per tile");
    let mut tiles: Vec<u64> = stored.iter().map(|l| l["fields"]["tile"].as_u64().unwrap()).collect();
    tiles.sort();
    assert_eq!(tiles, [0, 1, 2, 3]);
    for l in &stored {
        assert_eq!(l["fields"]["job"], id.as_str(), "{l}");
        assert_eq!(l["fields"]["worker"], "logtest-worker", "{l}");
        assert!(l["fields"]["attempt"].as_u64().is_some_and(|a| a > 0), "{l}");
    }
    // The session's span names the worker on the coordinator side too.
    assert!(
        lines.iter().any(|l| l["fields"]["message"] == "worker connected" && l["span"]["worker"] == "logtest-worker"),
        "no 'worker connected' event in a session span"
    );

    // The worker: each rendered tile's event sits in a span with the same ids.
    let wlines = json_lines(&worker_log, &[]);
    let rendered: Vec<&Value> = wlines.iter().filter(|l| l["fields"]["message"] == "tile rendered").collect();
    assert_eq!(rendered.len(), 4, "one 'tile rendered' event per tile");
    for l in &rendered {
        let span = &l["span"];
        assert_eq!(span["name"], "tile", "{l}");
        assert_eq!(span["job"], id.as_str(), "{l}");
        assert_eq!(span["worker"], "logtest-worker", "{l}");
        // The attempt in the worker's span is one the coordinator stored.
        let attempt = span["attempt"].as_u64().unwrap();
        assert!(stored.iter().any(|s| s["fields"]["attempt"] == attempt), "attempt {attempt} was never stored");
    }

    // With the coordinator gone, the worker is alive but not ready.
    let _ = coordinator.0.kill();
    let _ = coordinator.0.wait();
    assert_eq!(status(&http, &format!("{probe}/healthz")), Some(200));
    wait("/readyz to turn 503", Duration::from_secs(10), || (status(&http, &format!("{probe}/readyz")) == Some(503)).then_some(()));
}
