//! The API's contract: cancel and delete, bad input refused with a 4xx JSON error while the
//! server keeps serving (ARCHITECTURE.md invariant 4), and the token.

use hemifarm_e2e::{Coordinator, TempDir, scene};
use std::time::Duration;

fn error_code(v: &serde_json::Value) -> &str {
    v["error"]["code"].as_str().unwrap_or_else(|| panic!("not an error document: {v}"))
}

fn message(v: &serde_json::Value) -> String {
    v["error"]["message"].as_str().unwrap_or("").to_string()
}

#[test]
fn cancel_stops_a_job_and_delete_forgets_it() {
    let dir = TempDir::new("cancel");
    let c = Coordinator::start(dir.path(), &["--local-workers", "1"]);
    // Long enough that it cannot finish while the test looks at it.
    let id = c.http.submit_ok(&scene("room.gltf"), r#"{"width":256,"height":256,"spp":512,"tile_size":16}"#);
    c.http.wait_for(Duration::from_secs(30), "the job to run", || (c.http.job(&id)["state"] == "running").then_some(()));
    // Not done: the result is a 409 with an error document.
    let r = c.http.raw_get(&format!("/v1/jobs/{id}/result")).unwrap();
    assert_eq!(r.status().as_u16(), 409);
    assert_eq!(error_code(&r.json().unwrap()), "not_done");

    let r = c.http.request(reqwest::Method::POST, &format!("/v1/jobs/{id}/cancel")).send().unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let v: serde_json::Value = r.json().unwrap();
    assert_eq!(v["state"], "canceled");
    // Nothing more gets done once the tiles in flight have drained.
    std::thread::sleep(Duration::from_millis(1500));
    let d1 = c.http.job(&id)["tiles"]["done"].as_u64().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let j = c.http.job(&id);
    assert_eq!(j["state"], "canceled");
    assert_eq!(j["tiles"]["done"].as_u64().unwrap(), d1, "tiles still being rendered after cancel");
    assert!(d1 < j["tiles"]["total"].as_u64().unwrap());
    assert_eq!(j["tiles"]["running"], 0, "{j}");
    // The worker's slot is free again: a new job runs to the end.
    let id2 = c.http.submit_ok(&scene("tiny.gltf"), r#"{"width":16,"height":16,"spp":2}"#);
    assert_eq!(c.http.wait_terminal(&id2, Duration::from_secs(60))["state"], "done");

    // Canceling twice is a conflict; the result stays unavailable.
    let r = c.http.request(reqwest::Method::POST, &format!("/v1/jobs/{id}/cancel")).send().unwrap();
    assert_eq!(r.status().as_u16(), 409);
    assert_eq!(c.http.raw_get(&format!("/v1/jobs/{id}/result")).unwrap().status().as_u16(), 409);

    let r = c.http.request(reqwest::Method::DELETE, &format!("/v1/jobs/{id}")).send().unwrap();
    assert_eq!(r.status().as_u16(), 204);
    let r = c.http.raw_get(&format!("/v1/jobs/{id}")).unwrap();
    assert_eq!(r.status().as_u16(), 404);
    assert_eq!(error_code(&r.json().unwrap()), "not_found");
    let jobs = c.http.get("/v1/jobs");
    assert_eq!(jobs["jobs"].as_array().unwrap().len(), 1, "{jobs}");
    assert!(
        !c.data_dir.join("jobs").join(&id).exists() || {
            std::thread::sleep(Duration::from_millis(500));
            !c.data_dir.join("jobs").join(&id).exists()
        }
    );
}

#[test]
fn bad_scenes_and_settings_are_refused_and_the_server_keeps_serving() {
    let dir = TempDir::new("badinput");
    let c =
        Coordinator::start(dir.path(), &["--local-workers", "1", "--max-upload-mb", "1", "--max-spp", "1000", "--max-pixels", "100000"]);
    let room = std::fs::read(scene("room.gltf")).unwrap();
    let ok = r#"{"width":32,"height":32,"spp":2}"#;
    let cases: Vec<(&str, Vec<u8>, &str, u16, &str, &str)> = vec![
        ("garbage scene", b"this is not gltf".to_vec(), ok, 422, "invalid_scene", "scene"),
        ("truncated scene", room[..room.len() / 2].to_vec(), ok, 422, "invalid_scene", "scene"),
        ("json without a scene", br#"{"asset":{"version":"2.0"}}"#.to_vec(), ok, 422, "invalid_scene", "scene"),
        (
            "external buffer",
            br#"{"asset":{"version":"2.0"},"buffers":[{"uri":"../../etc/passwd","byteLength":4}],"scenes":[{"nodes":[]}],"scene":0}"#
                .to_vec(),
            ok,
            422,
            "invalid_scene",
            "",
        ),
        ("unknown setting", room.clone(), r#"{"sppp":2}"#, 422, "invalid_settings", "sppp"),
        ("zero spp", room.clone(), r#"{"spp":0}"#, 422, "invalid_settings", "spp"),
        ("not json", room.clone(), "{", 422, "invalid_settings", "JSON"),
        ("bad method", room.clone(), r#"{"method":"magic"}"#, 422, "invalid_settings", "magic"),
        ("tile size", room.clone(), r#"{"tile_size":0}"#, 422, "invalid_settings", "tile_size"),
        ("spp over the limit", room.clone(), r#"{"spp":5000}"#, 422, "invalid_settings", "--max-spp"),
        ("too many pixels", room.clone(), r#"{"width":1000,"height":1000}"#, 422, "invalid_settings", "--max-pixels"),
        ("upload over the limit", vec![b' '; 3 << 20], ok, 413, "too_large", "limit"),
    ];
    for (what, bytes, settings, status, code, needle) in cases {
        let (s, v) = c.http.submit(bytes, settings);
        assert_eq!(s, status, "{what}: {v}");
        assert_eq!(error_code(&v), code, "{what}: {v}");
        assert!(message(&v).contains(needle), "{what}: message {:?} should name {needle:?}", message(&v));
        // Still serving after every refusal.
        assert_eq!(c.http.get("/healthz")["status"], "ok", "after {what}");
    }
    // A request without a scene part.
    let form = reqwest::blocking::multipart::Form::new().text("settings", ok);
    let r = c.http.request(reqwest::Method::POST, "/v1/jobs").multipart(form).send().unwrap();
    assert_eq!(r.status().as_u16(), 400);
    assert!(message(&r.json().unwrap()).contains("scene"));
    // Not multipart at all.
    let r = c.http.request(reqwest::Method::POST, "/v1/jobs").body("hello").send().unwrap();
    assert!(r.status().is_client_error(), "{}", r.status());
    // Unknown job, unknown route.
    let r = c.http.raw_get("/v1/jobs/nope/result").unwrap();
    assert_eq!(r.status().as_u16(), 404);
    assert_eq!(error_code(&r.json().unwrap()), "not_found");
    assert_eq!(c.http.raw_get("/v2/whatever").unwrap().status().as_u16(), 404);

    // No refused job exists, and a good one still renders.
    assert_eq!(c.http.get("/v1/jobs")["jobs"].as_array().unwrap().len(), 0);
    let id = c.http.submit_ok(&scene("room.gltf"), ok);
    assert_eq!(c.http.wait_terminal(&id, Duration::from_secs(60))["state"], "done");
    assert!(c.child.try_wait_is_running());
}

trait Running {
    fn try_wait_is_running(&self) -> bool;
}

impl Running for std::process::Child {
    fn try_wait_is_running(&self) -> bool {
        // SAFETY-free check via /proc: the coordinator process still exists.
        std::path::Path::new(&format!("/proc/{}", self.id())).exists()
    }
}

#[test]
fn a_wrong_or_missing_token_gets_401_and_nothing_else() {
    let dir = TempDir::new("token");
    let c = Coordinator::start(dir.path(), &["--local-workers", "1", "--token", "s3cret"]);
    let room = std::fs::read(scene("room.gltf")).unwrap();
    for token in [None, Some("wrong"), Some("s3cre"), Some("s3cret!")] {
        let h = hemifarm_e2e::Http::new(c.http_port, token.map(String::from));
        for path in ["/v1/jobs", "/v1/workers", "/v1/jobs/x"] {
            let r = h.raw_get(path).unwrap();
            assert_eq!(r.status().as_u16(), 401, "GET {path} with {token:?}");
            assert_eq!(error_code(&r.json().unwrap()), "unauthorized");
        }
        let (s, v) = h.submit(room.clone(), r#"{"width":16,"height":16,"spp":1}"#);
        assert_eq!(s, 401, "{v}");
        // /healthz stays open for probes.
        assert_eq!(h.get("/healthz")["status"], "ok");
    }
    // Nothing was created by the refused submissions.
    assert_eq!(c.http.get("/v1/jobs")["jobs"].as_array().unwrap().len(), 0);

    // A worker with the wrong token is refused too; the local worker (right token) is listed.
    let _w = c.start_worker(dir.path(), "intruder", &["--token", "wrong"]);
    std::thread::sleep(Duration::from_millis(1500));
    let workers = c.http.get("/v1/workers");
    let ids: Vec<&str> = workers["workers"].as_array().unwrap().iter().map(|w| w["id"].as_str().unwrap()).collect();
    assert!(!ids.contains(&"intruder"), "{workers}");
    assert_eq!(ids.len(), 1, "{workers}");

    // With the token, a job renders through the local worker, which presents it over gRPC.
    let id = c.http.submit_ok(&scene("room.gltf"), r#"{"width":32,"height":32,"spp":2}"#);
    assert_eq!(c.http.wait_terminal(&id, Duration::from_secs(60))["state"], "done");
}
