//! A real farm in this process (store in a temp dir, gRPC and HTTP on loopback, one
//! in-process worker) checked against what `/openapi.json` and `/metrics` promise:
//! every response validates against its documented schema, every documented path answers,
//! the counters count what happened, and re-prioritising changes the service order.

use crate::farm::{Farm, Limits};
use crate::http::openapi::{spec, validate};
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn temp_dir(tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
    let d = std::env::temp_dir().join(format!("hemifarm-{tag}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn scene(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn check(doc: &Value, schema: &str, value: &Value, what: &str) {
    let mut errors = Vec::new();
    let s = json!({"$ref": format!("#/components/schemas/{schema}")});
    validate(doc, &s, value, "$", &mut errors);
    assert!(errors.is_empty(), "{what} does not match schema {schema}: {errors:#?}\n{value:#}");
}

struct Running {
    http: String,
    grpc: String,
    farm: Arc<Farm>,
    dir: PathBuf,
}

async fn start() -> Running {
    let dir = temp_dir("ops");
    let farm = Farm::open(&dir, Duration::from_secs(30), Limits::default(), None).unwrap();
    let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let grpc_addr = grpc.local_addr().unwrap();
    let service = crate::grpc::service(farm.clone());
    tokio::spawn(
        tonic::transport::Server::builder().add_service(service).serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(grpc)),
    );
    let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let http_addr = http.local_addr().unwrap();
    let app = crate::http::jobs::router(farm.clone());
    tokio::spawn(async move { axum::serve(http, app).await });
    Running { http: format!("http://{http_addr}"), grpc: format!("http://{grpc_addr}"), farm, dir }
}

async fn submit(c: &reqwest::Client, base: &str, scene_name: &str, settings: Value) -> reqwest::Response {
    let form = reqwest::multipart::Form::new()
        .part("scene", reqwest::multipart::Part::bytes(scene(scene_name)).file_name(scene_name.to_string()))
        .text("settings", settings.to_string());
    c.post(format!("{base}/v1/jobs")).multipart(form).send().await.unwrap()
}

async fn get_json(c: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = c.get(url).send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// `name{labels}` → value of every sample line; panics on a malformed line.
fn parse_metrics(text: &str) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    let mut typed = BTreeSet::new();
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# TYPE ") {
            typed.insert(rest.split_whitespace().next().unwrap().to_string());
            continue;
        }
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        let (key, value) = line.rsplit_once(' ').unwrap_or_else(|| panic!("bad line {line:?}"));
        let v: f64 = value.parse().unwrap_or_else(|_| panic!("bad value in {line:?}"));
        let name = key.split('{').next().unwrap();
        assert!(name.starts_with("hemifarm_"), "{line}");
        let family = ["_bucket", "_sum", "_count", "_total"].iter().find_map(|s| name.strip_suffix(s).filter(|f| typed.contains(*f))).unwrap_or(name);
        assert!(typed.contains(family), "{name} has no # TYPE line");
        out.insert(key.to_string(), v);
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_real_farm_answers_as_its_openapi_document_and_metrics_say() {
    let r = start().await;
    let doc = spec();
    let c = reqwest::Client::new();
    let base = r.http.clone();

    let (s, health) = get_json(&c, &format!("{base}/healthz")).await;
    assert_eq!(s, 200);
    check(&doc, "Health", &health, "GET /healthz");

    // Two jobs before any worker: B, submitted second, is re-prioritised above A.
    let settings = json!({"width": 32, "height": 32, "spp": 2, "tile_size": 16});
    let ra = submit(&c, &base, "tiny.gltf", settings.clone()).await;
    assert_eq!(ra.status().as_u16(), 201);
    let a: Value = ra.json().await.unwrap();
    check(&doc, "JobStatus", &a, "POST /v1/jobs (201)");
    let b: Value = submit(&c, &base, "tiny.gltf", settings).await.json().await.unwrap();
    let (a_id, b_id) = (a["id"].as_str().unwrap(), b["id"].as_str().unwrap());
    let p = c.post(format!("{base}/v1/jobs/{b_id}/priority")).body(r#"{"priority": 5}"#).send().await.unwrap();
    assert_eq!(p.status().as_u16(), 200);
    let pb: Value = p.json().await.unwrap();
    check(&doc, "JobStatus", &pb, "POST priority (200)");
    assert_eq!(pb["priority"], 5);
    let bad = c.post(format!("{base}/v1/jobs/{b_id}/priority")).body(r#"{"priority": 5000}"#).send().await.unwrap();
    assert_eq!(bad.status().as_u16(), 422);
    check(&doc, "Error", &bad.json().await.unwrap(), "POST priority (422)");

    // Now a worker with 2 slots.
    let mut cfg = hemifarm_worker::service::WorkerConfig::new(r.grpc.clone());
    cfg.slots = 2;
    cfg.worker_id = "ops-test-worker".into();
    tokio::spawn(hemifarm_worker::service::run(cfg));

    let deadline = Instant::now() + Duration::from_secs(120);
    for id in [a_id, b_id] {
        loop {
            let (s, st) = get_json(&c, &format!("{base}/v1/jobs/{id}")).await;
            assert_eq!(s, 200);
            check(&doc, "JobStatus", &st, "GET /v1/jobs/{id}");
            if st["state"] == "done" {
                break;
            }
            assert!(st["state"] != "failed", "{st}");
            assert!(Instant::now() < deadline, "job {id} did not finish: {st}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    let (_, a) = get_json(&c, &format!("{base}/v1/jobs/{a_id}")).await;
    let (_, b) = get_json(&c, &format!("{base}/v1/jobs/{b_id}")).await;
    assert!(
        b["started_at"].as_f64().unwrap() < a["started_at"].as_f64().unwrap(),
        "the re-prioritised job B should have started first: A {a}\nB {b}"
    );
    // The new priority is durable.
    let conn = rusqlite::Connection::open(r.dir.join("hemifarm.sqlite")).unwrap();
    let stored: i64 = conn.query_row("SELECT priority FROM jobs WHERE id = ?1", [b_id], |row| row.get(0)).unwrap();
    assert_eq!(stored, 5);

    let (s, list) = get_json(&c, &format!("{base}/v1/jobs")).await;
    assert_eq!(s, 200);
    check(&doc, "JobList", &list, "GET /v1/jobs");
    assert_eq!(list["jobs"].as_array().unwrap().len(), 2);
    let (s, workers) = get_json(&c, &format!("{base}/v1/workers")).await;
    assert_eq!(s, 200);
    check(&doc, "WorkerList", &workers, "GET /v1/workers");
    assert_eq!(workers["workers"][0]["id"], "ops-test-worker");

    // Errors, in the documented shape.
    let (s, e) = get_json(&c, &format!("{base}/v1/jobs/nope")).await;
    assert_eq!(s, 404);
    check(&doc, "Error", &e, "GET /v1/jobs/nope");
    let e409 = c.post(format!("{base}/v1/jobs/{a_id}/priority")).body(r#"{"priority":1}"#).send().await.unwrap();
    assert_eq!(e409.status().as_u16(), 409);
    check(&doc, "Error", &e409.json().await.unwrap(), "priority on a done job");
    let e422 = submit(&c, &base, "tiny.gltf", json!({"sppp": 1})).await;
    assert_eq!(e422.status().as_u16(), 422);
    check(&doc, "Error", &e422.json().await.unwrap(), "POST /v1/jobs with a bad field");

    // Every documented path answers (GETs only: the POSTs and DELETE were exercised above or
    // have side effects), and with the documented content type.
    for (path, item) in doc["paths"].as_object().unwrap() {
        let Some(get) = item.get("get") else { continue };
        let url = format!("{base}{}", path.replace("{id}", a_id).replace("{file}", "app.js"));
        let resp = if path.ends_with("/events") {
            // Streams: the headers are enough.
            tokio::time::timeout(Duration::from_secs(5), c.get(&url).send()).await.unwrap().unwrap()
        } else {
            c.get(&url).send().await.unwrap()
        };
        assert_eq!(resp.status().as_u16(), 200, "GET {path}");
        let ct = resp.headers()[reqwest::header::CONTENT_TYPE].to_str().unwrap().to_string();
        let documented: Vec<&String> = get["responses"]["200"]["content"].as_object().map(|m| m.keys().collect()).unwrap_or_default();
        assert!(
            documented.is_empty() || documented.iter().any(|d| ct.starts_with(d.as_str())),
            "GET {path}: content type {ct} is not one of {documented:?}"
        );
    }

    // The counters saw 2 jobs × 4 tiles; latency is recorded per route template.
    let text = c.get(format!("{base}/metrics")).send().await.unwrap().text().await.unwrap();
    let m = parse_metrics(&text);
    assert!(m["hemifarm_tiles_completed_total"] >= 8.0, "{text}");
    assert!(m["hemifarm_rays_total"] >= 2.0 * 32.0 * 32.0 * 2.0, "{text}");
    assert_eq!(m["hemifarm_jobs{state=\"done\"}"], 2.0);
    assert_eq!(m["hemifarm_jobs{state=\"running\"}"], 0.0);
    assert_eq!(m["hemifarm_queue_depth_tiles"], 0.0);
    assert_eq!(m["hemifarm_workers_connected"], 1.0);
    assert_eq!(m["hemifarm_worker_slots"], 2.0);
    let key = "hemifarm_http_request_duration_seconds_count{method=\"GET\",route=\"/v1/jobs/{id}\",status=\"200\"}";
    assert!(m.get(key).is_some_and(|&n| n >= 2.0), "no latency for GET /v1/jobs/{{id}}:\n{text}");
    let inf = "hemifarm_http_request_duration_seconds_bucket{method=\"GET\",route=\"/v1/jobs/{id}\",status=\"200\",le=\"+Inf\"}";
    assert_eq!(m[inf], m[key]);
    let unmatched = "hemifarm_http_request_duration_seconds_count{method=\"GET\",route=\"unmatched\",status=\"404\"}";
    let _ = c.get(format!("{base}/no/such/route")).send().await.unwrap();
    let text = c.get(format!("{base}/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(parse_metrics(&text).contains_key(unmatched), "{text}");

    drop(r.farm);
    let _ = std::fs::remove_dir_all(&r.dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_the_new_routes_refuse_strangers_and_the_page_stays_public() {
    let dir = temp_dir("ops-token");
    let farm = Farm::open(&dir, Duration::from_secs(30), Limits::default(), Some("s3cret".into())).unwrap();
    let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}", http.local_addr().unwrap());
    let app = crate::http::jobs::router(farm.clone());
    tokio::spawn(async move { axum::serve(http, app).await });
    let c = reqwest::Client::new();
    for path in ["/metrics", "/v1/events"] {
        let r = c.get(format!("{base}{path}")).send().await.unwrap();
        assert_eq!(r.status().as_u16(), 401, "{path}");
    }
    let r = c.post(format!("{base}/v1/jobs/x/priority")).body(r#"{"priority":1}"#).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 401);
    let r = c.get(format!("{base}/metrics")).bearer_auth("s3cret").send().await.unwrap();
    assert_eq!(r.status().as_u16(), 200);
    for path in ["/", "/dashboard/app.js", "/dashboard/style.css", "/openapi.json", "/healthz"] {
        let r = c.get(format!("{base}{path}")).send().await.unwrap();
        assert_eq!(r.status().as_u16(), 200, "{path}");
    }
    let r = c.get(format!("{base}/dashboard/../../etc/passwd")).send().await.unwrap();
    assert_eq!(r.status().as_u16(), 404);
    drop(farm);
    let _ = std::fs::remove_dir_all(&dir);
}
