//! A real farm in this process (store in a temp dir, gRPC and HTTP on loopback, one
//! in-process worker) checked against what the generated `/openapi.json` and `/metrics`
//! promise: every route the API has always had is documented, every documented route is
//! served, every response validates (with the `jsonschema` crate) against the schema its
//! operation documents for its status, every error is the JSON error, the counters count what
//! happened, and re-prioritising changes the service order.

use crate::farm::{Farm, Limits};
use serde_json::{Value, json};
use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The routes the API had before the document was generated (method, path); none may go.
const ROUTES: [(&str, &str); 28] = [
    ("get", "/healthz"),
    ("post", "/v1/jobs"),
    ("get", "/v1/jobs"),
    ("delete", "/v1/jobs"),
    ("get", "/v1/jobs/{id}"),
    ("delete", "/v1/jobs/{id}"),
    ("get", "/v1/jobs/{id}/events"),
    ("get", "/v1/jobs/{id}/result"),
    ("get", "/v1/jobs/{id}/preview.png"),
    ("get", "/v1/jobs/{id}/frames/{n}/result"),
    ("get", "/v1/jobs/{id}/frames/{n}/preview.png"),
    ("post", "/v1/jobs/{id}/cancel"),
    ("post", "/v1/jobs/{id}/priority"),
    ("post", "/v1/jobs/{id}/pause"),
    ("post", "/v1/jobs/{id}/resume"),
    ("post", "/v1/jobs/{id}/frames/{n}/requeue"),
    ("get", "/v1/workers"),
    ("post", "/v1/workers/{id}/drain"),
    ("post", "/v1/workers/{id}/undrain"),
    ("post", "/v1/tokens"),
    ("get", "/v1/tokens"),
    ("delete", "/v1/tokens/{name}"),
    ("get", "/v1/audit"),
    ("get", "/v1/events"),
    ("get", "/metrics"),
    ("get", "/openapi.json"),
    ("get", "/"),
    ("get", "/dashboard/{file}"),
];

pub(super) fn doc() -> Value {
    serde_json::to_value(crate::http::document()).unwrap()
}

/// Every (method, path) the document lists.
fn documented(doc: &Value) -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in item.as_object().unwrap().keys() {
            if ["get", "post", "put", "delete", "patch", "head", "options", "trace"].contains(&method.as_str()) {
                out.insert((method.clone(), path.clone()));
            }
        }
    }
    out
}

/// A validator for `schema` inside the document (its `$ref`s resolve against the document).
pub(super) fn validator(doc: &Value, schema: &Value) -> jsonschema::Validator {
    let mut root = schema.clone();
    root["components"] = doc["components"].clone();
    jsonschema::options().with_draft(jsonschema::Draft::Draft202012).build(&root).unwrap_or_else(|e| panic!("bad schema {schema}: {e}"))
}

pub(super) fn errors(doc: &Value, schema: &Value, value: &Value) -> Vec<String> {
    validator(doc, schema).iter_errors(value).map(|e| format!("{} at {}", e, e.instance_path())).collect()
}

pub(super) fn named(name: &str) -> Value {
    json!({"$ref": format!("#/components/schemas/{name}")})
}

/// `value` validates against the schema the operation documents for this status.
pub(super) fn check(doc: &Value, method: &str, path: &str, status: u16, value: &Value) {
    let op = &doc["paths"][path][method];
    assert!(op.is_object(), "{method} {path} is not documented");
    let resp = &op["responses"][status.to_string()];
    assert!(resp.is_object(), "{method} {path} answered {status}, which it does not document: {value}");
    let schema = &resp["content"]["application/json"]["schema"];
    assert!(schema.is_object(), "{method} {path} {status} documents no JSON body");
    let errs = errors(doc, schema, value);
    assert!(errs.is_empty(), "{method} {path} ({status}) does not match its schema: {errs:#?}\n{value:#}");
}

pub(super) fn scene(name: &str) -> Vec<u8> {
    let p = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes").join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

pub(super) struct Running {
    pub(super) http: String,
    pub(super) grpc: String,
    pub(super) farm: Arc<Farm>,
    pub(super) dir: tempfile::TempDir,
}

pub(super) async fn start(limits: Limits, token: Option<&str>) -> Running {
    let dir = tempfile::tempdir().unwrap();
    let farm = Farm::open(dir.path(), Duration::from_secs(30), limits, token.map(String::from)).unwrap();
    let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let grpc_addr = grpc.local_addr().unwrap();
    let service = crate::grpc::service(farm.clone());
    tokio::spawn(
        tonic::transport::Server::builder().add_service(service).serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(grpc)),
    );
    let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let http_addr = http.local_addr().unwrap();
    let app = crate::http::router(farm.clone());
    tokio::spawn(crate::http::server::serve(http, app, None));
    Running { http: format!("http://{http_addr}"), grpc: format!("http://{grpc_addr}"), farm, dir }
}

pub(super) async fn submit(c: &reqwest::Client, base: &str, scene_name: &str, settings: Value) -> reqwest::Response {
    let form = reqwest::multipart::Form::new()
        .part("scene", reqwest::multipart::Part::bytes(scene(scene_name)).file_name(scene_name.to_string()))
        .text("settings", settings.to_string());
    c.post(format!("{base}/v1/jobs")).multipart(form).send().await.unwrap()
}

pub(super) async fn json_of(r: reqwest::Response) -> (u16, Value) {
    let status = r.status().as_u16();
    let text = r.text().await.unwrap();
    (status, serde_json::from_str(&text).unwrap_or_else(|e| panic!("not JSON ({e}): {text:?}")))
}

pub(super) async fn get_json(c: &reqwest::Client, url: &str) -> (u16, Value) {
    json_of(c.get(url).send().await.unwrap()).await
}

/// The first events of an SSE stream as (name, JSON data), parsed with `eventsource-stream`.
async fn first_events(c: &reqwest::Client, url: &str, n: usize) -> Vec<(String, Value)> {
    use eventsource_stream::Eventsource;
    use futures::StreamExt;
    let resp = c.get(url).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200, "{url}");
    let mut events = resp.bytes_stream().eventsource();
    let mut out = Vec::new();
    while out.len() < n {
        let ev = tokio::time::timeout(Duration::from_secs(10), events.next()).await.expect("an event within 10 s");
        let Some(ev) = ev else { break };
        let ev = ev.unwrap();
        out.push((ev.event, serde_json::from_str(&ev.data).unwrap()));
    }
    out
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
        let family = ["_bucket", "_sum", "_count", "_total"]
            .iter()
            .find_map(|s| name.strip_suffix(s).filter(|f| typed.contains(*f)))
            .unwrap_or(name);
        assert!(typed.contains(family), "{name} has no # TYPE line");
        out.insert(key.to_string(), v);
    }
    out
}

/// A request written by hand, so no client normalises its path; returns (status, body).
fn raw_get(base: &str, path: &str) -> (u16, String) {
    let addr = base.trim_start_matches("http://");
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let status = text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    (status, body)
}

#[test]
fn every_route_the_api_has_is_documented_and_nothing_else() {
    let doc = doc();
    let want: BTreeSet<(String, String)> = ROUTES.iter().map(|(m, p)| (m.to_string(), p.to_string())).collect();
    assert_eq!(documented(&doc), want);
    assert_eq!(doc["openapi"], "3.1.0");
    // Each operation documents its 200-ish answer, and every token-checked one its 401.
    for (method, path) in &want {
        let op = &doc["paths"][path][method];
        let responses = op["responses"].as_object().unwrap();
        assert!(responses.keys().any(|s| s.starts_with('2')), "{method} {path}: {responses:?}");
        let public = op["security"].as_array().is_some_and(|s| s.iter().all(|r| r.as_object().is_some_and(|o| o.is_empty())));
        assert_eq!(
            public,
            ["/healthz", "/openapi.json", "/", "/dashboard/{file}"].contains(&path.as_str()),
            "{method} {path}: security {}",
            op["security"]
        );
        if !public {
            assert!(responses.contains_key("401"), "{method} {path} does not document 401");
        }
    }
    assert_eq!(doc["security"], json!([{"bearer": []}]));
    assert_eq!(doc["components"]["securitySchemes"]["bearer"]["scheme"], "bearer");
}

/// The routes are registered only through `utoipa_axum::routes!`, which documents them: a
/// plain axum `.route(` in the HTTP sources would be served but undocumented.
#[test]
fn no_route_bypasses_the_document() {
    // Every source file under src/http, child modules' folders included.
    let mut files = Vec::new();
    let mut dirs = vec![std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/http")];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() { dirs.push(p) } else { files.push(p) }
        }
    }
    let mut seen = 0;
    for p in files {
        if p.extension().is_some_and(|e| e == "rs") && p.file_name().is_some_and(|n| n != "tests.rs") {
            let src = std::fs::read_to_string(&p).unwrap();
            for needle in [".route(", ".route_service(", ".nest(", ".nest_service("] {
                assert!(!src.contains(needle), "{} calls {needle}: register routes with utoipa_axum::routes!", p.display());
            }
            seen += src.matches("#[utoipa::path(").count();
        }
    }
    assert_eq!(seen, ROUTES.len(), "one #[utoipa::path] per route");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_real_farm_answers_as_its_openapi_document_and_metrics_say() {
    let r = start(Limits::default(), None).await;
    let doc = doc();
    let c = reqwest::Client::new();
    let base = r.http.clone();

    let (s, health) = get_json(&c, &format!("{base}/healthz")).await;
    assert_eq!(s, 200);
    check(&doc, "get", "/healthz", s, &health);
    let (s, served) = get_json(&c, &format!("{base}/openapi.json")).await;
    assert_eq!(s, 200);
    assert_eq!(served, doc, "GET /openapi.json serves the generated document");

    // Two jobs before any worker: B, submitted second, is re-prioritised above A.
    let settings = json!({"width": 32, "height": 32, "spp": 2, "tile_size": 16});
    let (s, a) = json_of(submit(&c, &base, "tiny.gltf", settings.clone()).await).await;
    assert_eq!(s, 201, "{a}");
    check(&doc, "post", "/v1/jobs", s, &a);
    let (_, b) = json_of(submit(&c, &base, "tiny.gltf", settings).await).await;
    let (a_id, b_id) = (a["id"].as_str().unwrap(), b["id"].as_str().unwrap());
    let (s, pb) = json_of(c.post(format!("{base}/v1/jobs/{b_id}/priority")).body(r#"{"priority": 5}"#).send().await.unwrap()).await;
    assert_eq!(s, 200);
    check(&doc, "post", "/v1/jobs/{id}/priority", s, &pb);
    assert_eq!(pb["priority"], 5);
    let (s, bad) = json_of(c.post(format!("{base}/v1/jobs/{b_id}/priority")).body(r#"{"priority": 5000}"#).send().await.unwrap()).await;
    assert_eq!(s, 422);
    check(&doc, "post", "/v1/jobs/{id}/priority", s, &bad);
    let (s, e) = get_json(&c, &format!("{base}/v1/jobs/{a_id}/result")).await;
    assert_eq!(s, 409);
    check(&doc, "get", "/v1/jobs/{id}/result", s, &e);
    assert_eq!(e["error"]["code"], "not_done");

    // The farm feed's snapshot, before a worker.
    let feed = first_events(&c, &format!("{base}/v1/events"), 2).await;
    assert_eq!(feed.iter().map(|e| e.0.as_str()).collect::<Vec<_>>(), ["jobs", "workers"]);
    assert!(errors(&doc, &named("JobList"), &feed[0].1).is_empty(), "{}", feed[0].1);
    assert!(errors(&doc, &named("WorkerList"), &feed[1].1).is_empty(), "{}", feed[1].1);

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
            check(&doc, "get", "/v1/jobs/{id}", s, &st);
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
    let conn = rusqlite::Connection::open(r.dir.path().join("hemifarm.sqlite")).unwrap();
    let stored: i64 = conn.query_row("SELECT priority FROM jobs WHERE id = ?1", [b_id], |row| row.get(0)).unwrap();
    assert_eq!(stored, 5);

    // A finished job's event stream: its final event carries its status.
    let ev = first_events(&c, &format!("{base}/v1/jobs/{a_id}/events"), 1).await;
    assert_eq!(ev[0].0, "done");
    assert!(errors(&doc, &named("JobStatus"), &ev[0].1).is_empty(), "{}", ev[0].1);

    let (s, list) = get_json(&c, &format!("{base}/v1/jobs")).await;
    assert_eq!(s, 200);
    check(&doc, "get", "/v1/jobs", s, &list);
    assert_eq!(list["jobs"].as_array().unwrap().len(), 2);
    assert_eq!(list["total"], 2);
    // A page and a state filter: newest first, `total` counts every match.
    let (s, page) = get_json(&c, &format!("{base}/v1/jobs?state=done&limit=1&offset=1")).await;
    check(&doc, "get", "/v1/jobs", s, &page);
    assert_eq!((page["total"].as_u64(), page["jobs"].as_array().unwrap().len()), (Some(2), 1), "{page}");
    assert_eq!(page["jobs"][0]["id"], list["jobs"][1]["id"]);
    let (_, none) = get_json(&c, &format!("{base}/v1/jobs?state=queued")).await;
    assert_eq!((none["total"].as_u64(), none["jobs"].as_array().unwrap().len()), (Some(0), 0), "{none}");
    for bad in ["state=sleeping", "limit=0", "limit=10001", "offset=-1", "page=2"] {
        let (s, e) = get_json(&c, &format!("{base}/v1/jobs?{bad}")).await;
        assert_eq!(s, 400, "?{bad}: {e}");
        check(&doc, "get", "/v1/jobs", s, &e);
    }
    let (s, workers) = get_json(&c, &format!("{base}/v1/workers")).await;
    assert_eq!(s, 200);
    check(&doc, "get", "/v1/workers", s, &workers);
    assert_eq!(workers["workers"][0]["id"], "ops-test-worker");

    // Errors, in the documented shape.
    let (s, e) = get_json(&c, &format!("{base}/v1/jobs/nope")).await;
    assert_eq!(s, 404);
    check(&doc, "get", "/v1/jobs/{id}", s, &e);
    let (s, e) = json_of(c.post(format!("{base}/v1/jobs/{a_id}/priority")).body(r#"{"priority":1}"#).send().await.unwrap()).await;
    assert_eq!(s, 409);
    check(&doc, "post", "/v1/jobs/{id}/priority", s, &e);
    let (s, e) = json_of(c.post(format!("{base}/v1/jobs/{a_id}/cancel")).send().await.unwrap()).await;
    assert_eq!(s, 409);
    check(&doc, "post", "/v1/jobs/{id}/cancel", s, &e);
    let (s, e) = json_of(submit(&c, &base, "tiny.gltf", json!({"sppp": 1})).await).await;
    assert_eq!(s, 422);
    check(&doc, "post", "/v1/jobs", s, &e);
    let (s, e) = json_of(c.post(format!("{base}/v1/jobs")).body("not multipart").send().await.unwrap()).await;
    assert_eq!(s, 400);
    check(&doc, "post", "/v1/jobs", s, &e);
    let no_scene = reqwest::multipart::Form::new().text("settings", "{}");
    let (s, e) = json_of(c.post(format!("{base}/v1/jobs")).multipart(no_scene).send().await.unwrap()).await;
    assert_eq!((s, e["error"]["code"].as_str()), (400, Some("bad_request")));

    // Every documented GET answers, with a documented content type.
    for (method, path) in documented(&doc) {
        if method != "get" {
            continue;
        }
        let url = format!("{base}{}", path.replace("{id}", a_id).replace("{file}", "app.js").replace("{n}", "1"));
        let resp = tokio::time::timeout(Duration::from_secs(5), c.get(&url).send()).await.unwrap().unwrap();
        if path.contains("{n}") {
            // The job is a still: it has no frame 1, and says so as documented.
            let (s, e) = json_of(resp).await;
            assert_eq!(s, 404, "GET {path}");
            check(&doc, "get", &path, s, &e);
            continue;
        }
        assert_eq!(resp.status().as_u16(), 200, "GET {path}");
        let ct = resp.headers()[reqwest::header::CONTENT_TYPE].to_str().unwrap().to_string();
        let content = &doc["paths"][&path]["get"]["responses"]["200"]["content"];
        let types: Vec<&String> = content.as_object().map(|m| m.keys().collect()).unwrap_or_default();
        assert!(types.iter().any(|d| ct.starts_with(d.as_str())), "GET {path}: content type {ct} is not one of {types:?}");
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
    let inf = "hemifarm_http_request_duration_seconds_bucket{le=\"+Inf\",method=\"GET\",route=\"/v1/jobs/{id}\",status=\"200\"}";
    assert_eq!(m[inf], m[key]);
    let unmatched = "hemifarm_http_request_duration_seconds_count{method=\"GET\",route=\"unmatched\",status=\"404\"}";
    let _ = c.get(format!("{base}/no/such/route")).send().await.unwrap();
    let text = c.get(format!("{base}/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(parse_metrics(&text).contains_key(unmatched), "{text}");

    // Deleting: 204, then the job is gone.
    let resp = c.delete(format!("{base}/v1/jobs/{a_id}")).send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 204);
    let (s, e) = json_of(c.delete(format!("{base}/v1/jobs/{a_id}")).send().await.unwrap()).await;
    assert_eq!(s, 404);
    check(&doc, "delete", "/v1/jobs/{id}", s, &e);
    drop(r.farm);
}

/// Every failure the router itself produces (no route, wrong method, a body over the limit,
/// a path that does not decode) is the JSON error, not axum's plain text.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_router_s_own_refusals_are_json_errors() {
    let limits = Limits { max_upload_bytes: 1000, ..Limits::default() };
    let r = start(limits, None).await;
    let doc = doc();
    let c = reqwest::Client::new();
    let base = r.http.clone();
    let body_err = |v: &Value| errors(&doc, &named("ErrorBody"), v);

    let (s, e) = get_json(&c, &format!("{base}/no/such/route")).await;
    assert_eq!((s, e["error"]["code"].as_str()), (404, Some("not_found")));
    assert!(body_err(&e).is_empty());
    for (method, path) in
        [(reqwest::Method::PUT, "/v1/jobs"), (reqwest::Method::POST, "/healthz"), (reqwest::Method::DELETE, "/v1/workers")]
    {
        let (s, e) = json_of(c.request(method.clone(), format!("{base}{path}")).send().await.unwrap()).await;
        assert_eq!((s, e["error"]["code"].as_str()), (405, Some("method_not_allowed")), "{method} {path}: {e}");
        assert!(body_err(&e).is_empty());
    }
    // The body limit is the upload limit plus 1 MiB of slack.
    let big = vec![b' '; 3 << 20];
    let (s, e) = json_of(c.post(format!("{base}/v1/jobs/x/priority")).body(big.clone()).send().await.unwrap()).await;
    assert_eq!((s, e["error"]["code"].as_str()), (413, Some("too_large")), "{e}");
    check(&doc, "post", "/v1/jobs/{id}/priority", s, &e);
    let form = reqwest::multipart::Form::new().part("scene", reqwest::multipart::Part::bytes(big).file_name("big.glb"));
    // The server answers 413 before the body is read and closes the connection; a client still
    // writing the body may see the close first (broken pipe) instead of the answer.
    match c.post(format!("{base}/v1/jobs")).multipart(form).send().await {
        Ok(resp) => {
            let (s, e) = json_of(resp).await;
            assert_eq!((s, e["error"]["code"].as_str()), (413, Some("too_large")), "{e}");
            check(&doc, "post", "/v1/jobs", s, &e);
        }
        Err(e) => assert!(e.is_request() && format!("{e:?}").contains("BodyWrite"), "{e:?}"),
    }
    // Over the scene limit but within the body's slack: refused by the handler.
    let form = reqwest::multipart::Form::new().part("scene", reqwest::multipart::Part::bytes(vec![0u8; 2000]).file_name("s.glb"));
    let (s, e) = json_of(c.post(format!("{base}/v1/jobs")).multipart(form).send().await.unwrap()).await;
    assert_eq!((s, e["error"]["code"].as_str()), (413, Some("too_large")), "{e}");
    // A job id that is not UTF-8 once decoded.
    let (s, body) = raw_get(&base, "/v1/jobs/%FF%FE");
    let e: Value = serde_json::from_str(&body).unwrap_or_else(|_| panic!("{s}: {body}"));
    assert_eq!((s, e["error"]["code"].as_str()), (400, Some("bad_request")), "{body}");
    drop(r.farm);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_a_token_the_api_refuses_strangers_and_the_page_stays_public() {
    let r = start(Limits::default(), Some("s3cret")).await;
    let base = r.http.clone();
    let c = reqwest::Client::new();
    for path in ["/metrics", "/v1/events", "/v1/jobs", "/v1/workers", "/v1/jobs/x"] {
        let (s, e) = get_json(&c, &format!("{base}{path}")).await;
        assert_eq!((s, e["error"]["code"].as_str()), (401, Some("unauthorized")), "{path}");
        let (s, _) = json_of(c.get(format!("{base}{path}")).bearer_auth("s3cre").send().await.unwrap()).await;
        assert_eq!(s, 401, "{path} with a wrong token");
    }
    let r401 = c.post(format!("{base}/v1/jobs/x/priority")).body(r#"{"priority":1}"#).send().await.unwrap();
    assert_eq!(r401.status().as_u16(), 401);
    let ok = c.get(format!("{base}/metrics")).bearer_auth("s3cret").send().await.unwrap();
    assert_eq!(ok.status().as_u16(), 200);
    for path in ["/", "/dashboard/app.js", "/dashboard/style.css", "/openapi.json", "/healthz"] {
        let resp = c.get(format!("{base}{path}")).send().await.unwrap();
        assert_eq!(resp.status().as_u16(), 200, "{path}");
    }
    // Sent as written (a client would resolve the dots): the encoded form reaches the asset
    // handler with the name "../../etc/passwd", the raw form matches no route; both are a
    // JSON 404 and neither serves a file.
    let (s, body) = raw_get(&base, "/dashboard/%2e%2e%2f%2e%2e%2fetc%2fpasswd");
    let e: Value = serde_json::from_str(&body).unwrap_or_else(|_| panic!("{s}: {body}"));
    assert_eq!(s, 404, "{body}");
    assert_eq!(e["error"]["code"], "not_found");
    assert!(e["error"]["message"].as_str().unwrap().contains("\"../../etc/passwd\""), "did not reach the asset handler: {body}");
    let (s, body) = raw_get(&base, "/dashboard/../../etc/passwd");
    let e: Value = serde_json::from_str(&body).unwrap_or_else(|_| panic!("{s}: {body}"));
    assert_eq!((s, e["error"]["code"].as_str()), (404, Some("not_found")), "{body}");
    assert!(!body.contains("root:"), "{body}");
    drop(r.farm);
}
