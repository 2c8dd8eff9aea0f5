//! Webhooks end to end against the real binaries: a job's `notify_url` and a farm-wide
//! `serve --webhook` both receive queued → running → done, each POST signed with HMAC-SHA256
//! under `--webhook-secret` (checked here with the `hmac` crate, not the coordinator's code); a
//! 500 from the receiver is retried with the same delivery id; the job's status shows the
//! deliveries. Without `--webhook-allow-private`, loopback and private URLs are refused: a
//! `notify_url` with a 400 at submission, a `--webhook` at start.

use hemifarm_e2e::{Coordinator, TempDir, bin, scene};
use hmac::{Hmac, Mac};
use serde_json::Value;
use sha2::Sha256;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

const SECRET: &str = "e2e-webhook-secret";

/// One POST the receiver got: path, headers (lowercase names), body.
#[derive(Clone, Debug)]
struct Received {
    path: String,
    headers: Vec<(String, String)>,
    body: Vec<u8>,
}

impl Received {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("webhook body is not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }
}

/// A receiver on 127.0.0.1 that records every request and answers 500 to the first `fail_first`
/// ones, 200 after (one request per connection: it answers with `Connection: close`).
fn receiver(fail_first: usize) -> (String, Arc<Mutex<Vec<Received>>>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://127.0.0.1:{}", listener.local_addr().unwrap().port());
    let got = Arc::new(Mutex::new(Vec::new()));
    let seen = got.clone();
    std::thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut stream) = stream else { continue };
            let mut r = BufReader::new(stream.try_clone().unwrap());
            let mut line = String::new();
            if r.read_line(&mut line).is_err() {
                continue;
            }
            let path = line.split_whitespace().nth(1).unwrap_or("").to_string();
            let mut headers = Vec::new();
            loop {
                let mut h = String::new();
                if r.read_line(&mut h).unwrap_or(0) == 0 || h.trim().is_empty() {
                    break;
                }
                if let Some((n, v)) = h.trim_end().split_once(':') {
                    headers.push((n.trim().to_ascii_lowercase(), v.trim().to_string()));
                }
            }
            let len: usize = headers.iter().find(|(n, _)| n == "content-length").and_then(|(_, v)| v.parse().ok()).unwrap_or(0);
            let mut body = vec![0u8; len];
            r.read_exact(&mut body).unwrap();
            let n = {
                let mut g = seen.lock().unwrap();
                g.push(Received { path, headers, body });
                g.len()
            };
            let status = if n <= fail_first { "500 Internal Server Error" } else { "200 OK" };
            let _ = stream.write_all(format!("HTTP/1.1 {status}\r\nContent-Length: 0\r\nConnection: close\r\n\r\n").as_bytes());
        }
    });
    (base, got)
}

fn verify_signature(r: &Received) {
    let sig = r.header("x-hemifarm-signature-256").unwrap_or_else(|| panic!("unsigned webhook: {r:?}"));
    let hex = sig.strip_prefix("sha256=").unwrap_or_else(|| panic!("signature {sig:?} lacks sha256="));
    let mut mac = Hmac::<Sha256>::new_from_slice(SECRET.as_bytes()).unwrap();
    mac.update(&r.body);
    mac.verify_slice(&hex::decode(hex).unwrap()).unwrap_or_else(|_| panic!("bad signature {sig} on {}", String::from_utf8_lossy(&r.body)));
}

/// The states told at `path`, once per delivery id (a retry repeats its id), in arrival order.
fn states_at(got: &[Received], path: &str) -> Vec<String> {
    let mut ids: Vec<String> = Vec::new();
    let mut states = Vec::new();
    for r in got.iter().filter(|r| r.path == path) {
        let id = r.header("x-hemifarm-delivery").expect("a delivery id").to_string();
        if !ids.contains(&id) {
            ids.push(id);
            states.push(r.json()["state"].as_str().unwrap_or("").to_string());
        }
    }
    states
}

#[test]
fn a_job_and_the_farm_get_every_state_change_signed_in_order_with_retries() {
    let dir = TempDir::new("webhooks");
    // The first POST (the job's `queued`, to /farm or /job) gets a 500 and must be retried.
    let (base, got) = receiver(1);
    let farm_hook = format!("{base}/farm");
    let c = Coordinator::start(
        dir.path(),
        &["--local-workers", "0", "--webhook-allow-private", "--webhook-secret", SECRET, "--webhook", &farm_hook],
    );
    let settings = format!(r#"{{"width":32,"height":32,"spp":1,"tile_size":16,"notify_url":"{base}/job"}}"#);
    let id = c.http.submit_ok(&scene("tiny.gltf"), &settings);
    // Queued is told before any worker exists; only then does one come, so running follows.
    c.http.wait_for(Duration::from_secs(30), "both queued webhooks", || (got.lock().unwrap().len() >= 2).then_some(()));
    let _w = c.start_worker(dir.path(), "w1", &["--slots", "1"]);
    assert_eq!(c.http.wait_terminal(&id, Duration::from_secs(120))["state"], "done");
    let j = c.http.wait_for(Duration::from_secs(30), "every delivery to end", || {
        let j = c.http.job(&id);
        (j["webhooks"]["pending"] == 0 && j["webhooks"]["delivered"] == 6).then_some(j)
    });

    let received = got;
    let got = received.lock().unwrap().clone();
    for path in ["/farm", "/job"] {
        assert_eq!(states_at(&got, path), ["queued", "running", "done"], "{path}: {got:#?}");
    }
    for r in &got {
        verify_signature(r);
        assert_eq!(r.header("x-hemifarm-event"), Some("job.state"));
        assert_eq!(r.header("content-type"), Some("application/json"));
        assert_eq!(r.json()["id"], id.as_str());
    }
    // The refused first POST came again to the same target, the same delivery, the same bytes
    // (a state change's delivery id is the same at every target).
    let first = &got[0];
    let id_of = |r: &Received| r.header("x-hemifarm-delivery").map(String::from);
    let again: Vec<&Received> = got.iter().filter(|r| r.path == first.path && id_of(r) == id_of(first)).collect();
    assert_eq!(again.len(), 2, "the 500 was retried once: {got:#?}");
    assert_eq!(again[0].body, again[1].body);
    assert!(got.iter().any(|r| r.path != first.path && id_of(r) == id_of(first)), "the other target got the same change");

    let done = got.iter().find(|r| r.path == "/job" && r.json()["state"] == "done").unwrap().json();
    assert_eq!(done["previous"], "running");
    assert_eq!(done["event"], "job.state");
    assert_eq!(done["owner"], Value::Null, "an open farm's jobs have no owner");
    assert!(done["time"].as_f64().unwrap() > 1.7e9, "{done}");
    assert_eq!(done["tiles"]["done"], done["tiles"]["total"], "{done}");
    assert_eq!(done["tiles"]["total"], 4);
    assert_eq!(done["frames"], serde_json::json!({"done": 1, "total": 1}));

    let w = &j["webhooks"];
    assert_eq!((w["delivered"].as_u64(), w["failed"].as_u64()), (Some(6), Some(0)), "{w}");
    assert_eq!(w["last"]["state"], "done", "{w}");
    assert_eq!(w["last"]["status"], 200, "{w}");
    assert_eq!(w["last"]["error"], Value::Null, "{w}");

    // Deleting the job is its last message, `job.deleted`, to both targets, with its counts
    // as it went (the farm holds nothing of it afterwards).
    let before = got.len();
    let r = c.http.request(reqwest::Method::DELETE, &format!("/v1/jobs/{id}")).send().unwrap();
    assert_eq!(r.status(), 204);
    let all = c.http.wait_for(Duration::from_secs(30), "both deletion webhooks", || {
        let all = received.lock().unwrap().clone();
        (all.len() >= before + 2).then_some(all)
    });
    let gone: Vec<&Received> = all[before..].iter().collect();
    assert_eq!(gone.len(), 2, "{gone:#?}");
    for r in &gone {
        verify_signature(r);
        assert_eq!(r.header("x-hemifarm-event"), Some("job.deleted"));
        let b = r.json();
        assert_eq!(
            (b["event"].as_str(), b["id"].as_str(), b["state"].as_str()),
            (Some("job.deleted"), Some(id.as_str()), Some("done")),
            "{b}"
        );
        assert_eq!(b["tiles"]["done"], 4, "{b}");
    }
    let mut paths: Vec<&str> = gone.iter().map(|r| r.path.as_str()).collect();
    paths.sort();
    assert_eq!(paths, ["/farm", "/job"]);
}

#[test]
fn loopback_and_private_webhooks_are_refused_without_the_flag() {
    let dir = TempDir::new("webhooks-private");
    let c = Coordinator::start(dir.path(), &["--local-workers", "0"]);
    let tiny = std::fs::read(scene("tiny.gltf")).unwrap();
    for (url, why) in [
        ("http://127.0.0.1:9/hook", "loopback"),
        ("http://localhost:9/hook", "loopback"),
        ("http://10.0.0.7/hook", "private"),
        ("http://169.254.169.254/latest/meta-data", "link-local"),
        ("http://[::1]:9/", "loopback"),
        ("ftp://example.com/hook", "http or https"),
    ] {
        let (status, v) = c.http.submit(tiny.clone(), &format!(r#"{{"width":8,"height":8,"notify_url":"{url}"}}"#));
        let msg = v["error"]["message"].as_str().unwrap_or("");
        assert_eq!(status, 400, "{url}: {v}");
        assert!(msg.contains("notify_url") && msg.contains(why), "{url}: {msg}");
    }
    let (_, v) = c.http.submit(tiny.clone(), r#"{"width":8,"height":8,"notify_url":"http://127.0.0.1:9/"}"#);
    assert!(v["error"]["message"].as_str().unwrap().contains("--webhook-allow-private"), "{v}");
    assert_eq!(c.http.get("/v1/jobs")["total"], 0, "no refused job was stored");
    // A job without a webhook reports none.
    let id = c.http.submit_ok(&scene("tiny.gltf"), r#"{"width":8,"height":8}"#);
    assert_eq!(c.http.job(&id)["webhooks"], Value::Null);

    // A farm-wide --webhook to loopback: serve does not start, and says why.
    let o = Command::new(bin("hemifarm"))
        .args([
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--grpc-listen",
            "127.0.0.1:0",
            "--local-workers",
            "0",
            "--webhook",
            "http://127.0.0.1:9/",
        ])
        .arg("--data-dir")
        .arg(dir.path().join("refused"))
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "serve started with a loopback --webhook: {err}");
    assert!(err.contains("--webhook") && err.contains("loopback") && err.contains("--webhook-allow-private"), "{err}");
}
