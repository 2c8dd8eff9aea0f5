//! A farm a team shares, end to end against the real binaries: named API tokens with roles
//! made, listed and revoked with `hemifarm token`; jobs owned by their submitter, changed only
//! by it or an admin (403 with the JSON error otherwise); the audit log of every mutating call;
//! tokens and owners kept across a restart; and a farm with no token open as it always was,
//! until its first (admin) token closes it.

use hemifarm_e2e::{Coordinator, Http, TempDir, bin, scene};
use reqwest::Method;
use serde_json::Value;
use std::process::Command;
use std::time::Duration;

const ROOT: &str = "users-e2e-root";
const LONG_JOB: &str = r#"{"width":256,"height":256,"spp":512,"tile_size":16}"#;

/// `hemifarm token ARGS… --server URL --token TOKEN`: (success, stdout, stderr).
fn token_cli(c: &Coordinator, token: &str, args: &[&str]) -> (bool, String, String) {
    let o = Command::new(bin("hemifarm"))
        .arg("token")
        .args(args)
        .args(["--server", &format!("http://127.0.0.1:{}", c.http_port), "--token", token])
        .env_remove("HEMIFARM_TOKEN")
        .output()
        .unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

/// A new token made with the CLI: the last line of its stdout.
fn make_token(c: &Coordinator, name: &str, role: &str) -> String {
    let (ok, out, err) = token_cli(c, ROOT, &["create", name, "--role", role]);
    assert!(ok, "token create {name}: {err}");
    let t = out.lines().last().unwrap_or("").trim().to_string();
    assert!(t.starts_with("hft_"), "stdout's last line is the token: {out:?}");
    t
}

fn as_(c: &Coordinator, token: &str) -> Http {
    Http::new(c.http_port, Some(token.to_string()))
}

/// (status, body) of `method path` as `h`.
fn call(h: &Http, method: Method, path: &str, body: Option<&str>) -> (u16, Value) {
    let mut r = h.request(method, path);
    if let Some(b) = body {
        r = r.header("content-type", "application/json").body(b.to_string());
    }
    let r = r.send().unwrap();
    let status = r.status().as_u16();
    (status, r.json().unwrap_or(Value::Null))
}

fn assert_forbidden(got: (u16, Value), names: &[&str]) {
    let (status, body) = got;
    assert_eq!(status, 403, "{body}");
    assert_eq!(body["error"]["code"], "forbidden", "{body}");
    let msg = body["error"]["message"].as_str().unwrap_or("");
    for n in names {
        assert!(msg.contains(n), "{n:?} not in {msg:?}");
    }
}

#[test]
fn roles_and_owners_decide_who_changes_what_and_the_audit_log_says_who_did() {
    let dir = TempDir::new("users");
    let mut c = Coordinator::start(dir.path(), &["--local-workers", "1", "--token", ROOT]);
    let ann_t = make_token(&c, "ann", "submitter");
    let bob_t = make_token(&c, "bob", "submitter");
    let val_t = make_token(&c, "val", "viewer");
    let (ann, bob, val) = (as_(&c, &ann_t), as_(&c, &bob_t), as_(&c, &val_t));

    // `token list`: names and roles, never a token.
    let (ok, out, err) = token_cli(&c, ROOT, &["list"]);
    assert!(ok, "{err}");
    for (n, r) in [("ann", "submitter"), ("bob", "submitter"), ("val", "viewer")] {
        assert!(out.lines().any(|l| l.starts_with(n) && l.contains(r)), "{n} {r} not listed:\n{out}");
    }
    assert!(!out.contains("hft_"), "a token was listed:\n{out}");
    // A second token of the same name, and a submitter making tokens: refused.
    let (ok, _, err) = token_cli(&c, ROOT, &["create", "ann", "--role", "viewer"]);
    assert!(!ok && err.contains("409") && err.contains("exists"), "{err}");
    let (ok, _, err) = token_cli(&c, &ann_t, &["create", "eve", "--role", "admin"]);
    assert!(!ok && err.contains("403") && err.contains("admin token"), "{err}");

    // ann's job is ann's; a viewer cannot submit.
    let (status, job) = ann.submit(std::fs::read(scene("room.gltf")).unwrap(), LONG_JOB);
    assert_eq!(status, 201, "{job}");
    assert_eq!(job["owner"], "ann", "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    let (status, v) = val.submit(std::fs::read(scene("tiny.gltf")).unwrap(), "{}");
    assert_eq!((status, v["error"]["code"].as_str()), (403, Some("forbidden")), "{v}");

    // Everyone reads; only ann or an admin changes her job.
    assert_eq!(val.job(&id)["owner"], "ann");
    assert!(val.get("/v1/jobs")["jobs"].as_array().unwrap().iter().any(|j| j["id"] == id.as_str()));
    let cancel = format!("/v1/jobs/{id}/cancel");
    let priority = format!("/v1/jobs/{id}/priority");
    assert_forbidden(call(&bob, Method::POST, &cancel, None), &["belongs to ann", "bob is a submitter"]);
    assert_forbidden(call(&bob, Method::POST, &priority, Some(r#"{"priority":9}"#)), &["belongs to ann"]);
    assert_forbidden(call(&bob, Method::DELETE, &format!("/v1/jobs/{id}"), None), &["belongs to ann"]);
    assert_forbidden(call(&val, Method::POST, &cancel, None), &["val is a viewer"]);
    assert_eq!(ann.job(&id)["state"].as_str().map(|s| s != "canceled"), Some(true), "a refused cancel canceled nothing");
    let (status, v) = call(&ann, Method::POST, &priority, Some(r#"{"priority":7}"#));
    assert_eq!((status, v["priority"].as_i64()), (200, Some(7)), "{v}");
    let (status, v) = call(&ann, Method::POST, &cancel, None);
    assert_eq!((status, v["state"].as_str()), (200, Some("canceled")), "{v}");
    // Tokens and the audit log are an admin's.
    assert_forbidden(call(&val, Method::GET, "/v1/tokens", None), &["needs an admin token"]);
    assert_forbidden(call(&ann, Method::GET, "/v1/audit", None), &["needs an admin token"]);

    // A revoked token stops working at once.
    let (ok, _, err) = token_cli(&c, ROOT, &["revoke", "bob"]);
    assert!(ok, "{err}");
    assert_eq!(call(&bob, Method::GET, "/v1/jobs", None).0, 401);
    let (ok, _, err) = token_cli(&c, ROOT, &["revoke", "bob"]);
    assert!(!ok && err.contains("404"), "{err}");

    // The audit log: every mutating call, refusals included, newest first; no reads.
    let root = as_(&c, ROOT);
    let log = root.get("/v1/audit?limit=1000");
    let entries: Vec<(String, String, String, u64)> = log["entries"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["actor"].as_str().unwrap().into(),
                e["method"].as_str().unwrap().into(),
                e["path"].as_str().unwrap().into(),
                e["status"].as_u64().unwrap(),
            )
        })
        .collect();
    let has = |actor: &str, method: &str, path: &str, status: u64| {
        entries.iter().any(|e| e.0 == actor && e.1 == method && e.2 == path && e.3 == status)
    };
    assert!(has("admin", "POST", "/v1/tokens", 201), "{entries:?}");
    assert!(has("ann", "POST", "/v1/jobs", 201), "{entries:?}");
    assert!(has("val", "POST", "/v1/jobs", 403), "{entries:?}");
    assert!(has("bob", "POST", &cancel, 403), "{entries:?}");
    assert!(has("ann", "POST", &priority, 200) && has("ann", "POST", &cancel, 200), "{entries:?}");
    assert!(has("admin", "DELETE", "/v1/tokens/bob", 204), "{entries:?}");
    assert!(!entries.iter().any(|e| e.1 == "GET"), "reads are not audited: {entries:?}");
    assert_eq!(entries[0].2, "/v1/tokens/bob", "newest first: {entries:?}");
    assert_eq!(log["total"].as_u64(), Some(entries.len() as u64));

    // Tokens, owners and the log survive a restart; the farm token is still an admin.
    c.kill_and_restart();
    assert_eq!(ann.job(&id)["owner"], "ann");
    assert_eq!(call(&bob, Method::GET, "/v1/jobs", None).0, 401, "bob stays revoked");
    assert_forbidden(call(&val, Method::DELETE, &format!("/v1/jobs/{id}"), None), &["val is a viewer"]);
    let (status, _) = call(&root, Method::DELETE, &format!("/v1/jobs/{id}"), None);
    assert_eq!(status, 204, "an admin deletes anyone's job");
    assert!(root.get("/v1/audit")["total"].as_u64().unwrap() > entries.len() as u64);
}

#[test]
fn a_farm_without_a_token_is_open_until_its_first_admin_token() {
    let dir = TempDir::new("users-open");
    let c = Coordinator::start(dir.path(), &["--local-workers", "1"]);
    let anyone = Http::new(c.http_port, None);
    let id = anyone.submit_ok(&scene("tiny.gltf"), r#"{"width":16,"height":16,"spp":2}"#);
    assert!(anyone.job(&id)["owner"].is_null());
    assert_eq!(anyone.wait_terminal(&id, Duration::from_secs(60))["state"], "done");
    // The first token must be an admin's: any token closes the farm.
    let (status, v) = call(&anyone, Method::POST, "/v1/tokens", Some(r#"{"name":"v","role":"viewer"}"#));
    assert_eq!((status, v["error"]["code"].as_str()), (409, Some("conflict")), "{v}");
    let (status, v) = call(&anyone, Method::POST, "/v1/tokens", Some(r#"{"name":"boss","role":"admin"}"#));
    assert_eq!(status, 201, "{v}");
    let boss = as_(&c, v["token"].as_str().unwrap());
    assert_eq!(call(&anyone, Method::GET, "/v1/jobs", None).0, 401, "closed now");
    assert_eq!(boss.job(&id)["state"], "done");
    // The last admin token of a farm without --token stays.
    let (status, v) = call(&boss, Method::DELETE, "/v1/tokens/boss", None);
    assert_eq!((status, v["error"]["code"].as_str()), (409, Some("conflict")), "{v}");
    // Bad bodies and names are refused by name.
    let (status, v) = call(&boss, Method::POST, "/v1/tokens", Some(r#"{"name":"../x","role":"viewer"}"#));
    assert_eq!(status, 422, "{v}");
    let (status, v) = call(&boss, Method::POST, "/v1/tokens", Some(r#"{"name":"x","role":"root"}"#));
    assert_eq!(status, 422, "{v}");
}
