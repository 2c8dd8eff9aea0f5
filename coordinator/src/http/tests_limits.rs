//! The HTTP port under hostile requests, written byte by byte over raw TCP so no client
//! library tidies them up: oversized URIs and heads, made-up methods, broken multipart
//! framing, bodies that stall, clients over their upload limits. Every answer must be the JSON
//! error with the right status; and the README's list of open routes must be the router's.

use crate::farm::{Farm, Limits};
use crate::http::limits::HttpLimits;
use serde_json::Value;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A farm without workers behind [`crate::http::server::serve`]; returns its address.
async fn start(limits: HttpLimits, token: Option<&str>) -> (String, Arc<Farm>, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let farm = Farm::open(
        dir.path(),
        Duration::from_secs(30),
        Limits { max_upload_bytes: 64 * 1024, ..Limits::default() },
        token.map(String::from),
    )
    .unwrap();
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap().to_string();
    tokio::spawn(crate::http::server::serve(l, crate::http::router_with(farm.clone(), limits), None));
    (addr, farm, dir)
}

/// A parsed answer: status, headers (lower-cased names), body.
#[derive(Debug)]
struct Answer {
    status: u16,
    headers: Vec<(String, String)>,
    body: String,
}

impl Answer {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }

    /// The JSON error's code, asserting the body is the API's error shape.
    fn code(&self) -> String {
        let v: Value = serde_json::from_str(&self.body).unwrap_or_else(|e| panic!("not JSON ({e}): {self:?}"));
        assert!(v["error"]["message"].as_str().is_some_and(|m| !m.is_empty()), "{self:?}");
        v["error"]["code"].as_str().unwrap_or_else(|| panic!("no error code: {self:?}")).to_string()
    }
}

fn parse(raw: &[u8]) -> Answer {
    let text = String::from_utf8_lossy(raw).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let mut lines = head.lines();
    let status = lines.next().and_then(|l| l.split_whitespace().nth(1)).and_then(|c| c.parse().ok()).unwrap_or(0);
    let headers = lines.filter_map(|l| l.split_once(':')).map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string())).collect();
    Answer { status, headers, body: body.to_string() }
}

/// Sends `request` and reads until the server closes the connection (every case here ends
/// with a close, which is part of what is checked).
fn exchange(addr: &str, request: &[u8]) -> Answer {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    // The server may answer and close before it has read everything; that is fine here.
    let _ = s.write_all(request);
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    parse(&raw)
}

fn get(path: &str, extra: &str) -> Vec<u8> {
    format!("GET {path} HTTP/1.1\r\nHost: farm\r\n{extra}Connection: close\r\n\r\n").into_bytes()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_refusal_of_a_hostile_request_is_the_json_error() {
    let (addr, _farm, _dir) = start(HttpLimits::default(), None).await;
    let a = addr.clone();
    tokio::task::spawn_blocking(move || {
        let addr = a.as_str();
        // Unknown route, wrong and made-up methods.
        let r = exchange(addr, &get("/no/such/route", ""));
        assert_eq!((r.status, r.code().as_str()), (404, "not_found"), "{r:?}");
        for m in ["PUT", "FROBNICATE", "X-42"] {
            let r = exchange(addr, format!("{m} /v1/jobs HTTP/1.1\r\nHost: farm\r\nContent-Length: 0\r\nConnection: close\r\n\r\n").as_bytes());
            assert_eq!((r.status, r.code().as_str()), (405, "method_not_allowed"), "{m}: {r:?}");
        }
        // A 20 KB URI: 414.
        let r = exchange(addr, &get(&format!("/v1/jobs/{}", "a".repeat(20_000)), ""));
        assert_eq!((r.status, r.code().as_str()), (414, "uri_too_long"), "{r:?}");
        assert_eq!(r.header("connection"), Some("close"));
        // 200 KB of headers, as one header and as many: 431.
        let one = format!("X-Big: {}\r\n", "b".repeat(200_000));
        let r = exchange(addr, &get("/healthz", &one));
        assert_eq!((r.status, r.code().as_str()), (431, "headers_too_large"), "{r:?}");
        let many: String = (0..400).map(|i| format!("X-H{i}: {}\r\n", "c".repeat(500))).collect();
        let r = exchange(addr, &get("/healthz", &many));
        assert_eq!((r.status, r.code().as_str()), (431, "headers_too_large"), "{r:?}");
        // Past hyper's own cap the answer is its bare 431 and the connection is closed (the
        // client may see the reset of the close before the answer: never anything else).
        let huge = format!("X-Huge: {}\r\n", "d".repeat(crate::http::server::HARD_MAX_HEAD_BYTES + 1000));
        let r = exchange(addr, &get("/healthz", &huge));
        assert!(r.status == 431 || r.status == 0, "{r:?}");
        // Multipart framing: a body that is not what its boundary says.
        let body = "--XYZ\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"a.gltf\"\r\n\r\n{}\r\n--WRONG--\r\n";
        let req = format!(
            "POST /v1/jobs HTTP/1.1\r\nHost: farm\r\nContent-Type: multipart/form-data; boundary=XYZ\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        );
        let r = exchange(addr, req.as_bytes());
        assert_eq!((r.status, r.code().as_str()), (400, "bad_request"), "{r:?}");
        // No boundary at all, and a body that is not multipart.
        let req = "POST /v1/jobs HTTP/1.1\r\nHost: farm\r\nContent-Type: multipart/form-data\r\nContent-Length: 2\r\nConnection: close\r\n\r\n{}";
        let r = exchange(addr, req.as_bytes());
        assert_eq!((r.status, r.code().as_str()), (400, "bad_request"), "{r:?}");
        let req = "POST /v1/jobs HTTP/1.1\r\nHost: farm\r\nContent-Type: text/plain\r\nContent-Length: 2\r\nConnection: close\r\n\r\nhi";
        let r = exchange(addr, req.as_bytes());
        assert!(r.status == 400 || r.status == 415, "{r:?}");
        r.code();
    })
    .await
    .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_that_stops_arriving_is_cut_with_a_408_and_the_connection_closed() {
    let limits = HttpLimits { body_timeout: Duration::from_millis(1500), ..HttpLimits::default() };
    let (addr, _farm, _dir) = start(limits, None).await;
    tokio::task::spawn_blocking(move || {
        let mut s = TcpStream::connect(&addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        let part = "--XYZ\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"a.gltf\"\r\n\r\n{\"asset\":";
        write!(
            s,
            "POST /v1/jobs HTTP/1.1\r\nHost: farm\r\nContent-Type: multipart/form-data; boundary=XYZ\r\nContent-Length: 5000\r\n\r\n{part}"
        )
        .unwrap();
        // ... and then nothing more.
        let t0 = Instant::now();
        let mut raw = Vec::new();
        s.read_to_end(&mut raw).unwrap();
        let waited = t0.elapsed();
        let r = parse(&raw);
        assert_eq!((r.status, r.code().as_str()), (408, "timeout"), "{r:?}");
        assert_eq!(r.header("connection"), Some("close"));
        assert!(waited >= Duration::from_millis(1400) && waited < Duration::from_secs(15), "cut after {waited:?}");
    })
    .await
    .unwrap();
}

/// A multipart upload whose scene part is not valid glTF: the handler refuses it quickly, so
/// what matters is only whether the limiter let it through.
fn upload(addr: &str) -> Answer {
    let body = "--XYZ\r\nContent-Disposition: form-data; name=\"scene\"; filename=\"a.gltf\"\r\n\r\nnot gltf\r\n--XYZ--\r\n";
    let req = format!(
        "POST /v1/jobs HTTP/1.1\r\nHost: farm\r\nContent-Type: multipart/form-data; boundary=XYZ\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    exchange(addr, req.as_bytes())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_over_its_upload_rate_or_concurrency_gets_a_429_with_retry_after() {
    let limits = HttpLimits { uploads_per_client: 1, upload_rate: 1, upload_burst: 3, ..HttpLimits::default() };
    let (addr, _farm, _dir) = start(limits, Some("tok")).await;
    tokio::task::spawn_blocking(move || {
        // One upload in flight (its body stalls): a second one at the same time is refused.
        let mut held = TcpStream::connect(&addr).unwrap();
        write!(held, "POST /v1/jobs HTTP/1.1\r\nHost: farm\r\nAuthorization: Bearer tok\r\nContent-Type: multipart/form-data; boundary=XYZ\r\nContent-Length: 5000\r\n\r\n--XYZ\r\n").unwrap();
        std::thread::sleep(Duration::from_millis(300));
        let r = upload(&addr);
        assert_eq!((r.status, r.code().as_str()), (429, "too_many_requests"), "{r:?}");
        assert_eq!(r.header("retry-after"), Some("1"), "{r:?}");
        drop(held);
        std::thread::sleep(Duration::from_millis(300));
        // The burst: 3 uploads, the held one counted; then one a minute. Without a token the
        // upload is refused (401) but counted: guessing tokens is rate limited too.
        let r = upload(&addr);
        assert_eq!((r.status, r.code().as_str()), (401, "unauthorized"), "{r:?}");
        let r = upload(&addr);
        assert_eq!((r.status, r.code().as_str()), (401, "unauthorized"), "{r:?}");
        let r = upload(&addr);
        assert_eq!((r.status, r.code().as_str()), (429, "too_many_requests"), "{r:?}");
        let wait: u64 = r.header("retry-after").and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("{r:?}"));
        assert!((1..=60).contains(&wait), "Retry-After {wait}");
        // Other routes are not limited.
        let r = exchange(&addr, &get("/healthz", ""));
        assert_eq!(r.status, 200, "{r:?}");
    })
    .await
    .unwrap();
}

/// The README lists, between its `open-routes` markers, exactly the routes the router serves
/// without a token.
#[test]
fn the_readme_lists_exactly_the_open_routes() {
    let p = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../README.md");
    let readme = std::fs::read_to_string(&p).unwrap();
    let (_, rest) = readme.split_once("<!-- open-routes -->").expect("the README has no <!-- open-routes --> marker");
    let (list, _) = rest.split_once("<!-- /open-routes -->").expect("the README has no <!-- /open-routes --> marker");
    let mut listed: Vec<String> =
        list.lines().filter_map(|l| l.trim().strip_prefix("- `")).filter_map(|l| l.split('`').next()).map(String::from).collect();
    listed.sort();
    let served = crate::http::open_routes();
    assert!(served.contains(&"GET /healthz".to_string()), "{served:?}");
    assert_eq!(listed, served, "README.md's open routes (left) are not the router's public routes (right)");
}
