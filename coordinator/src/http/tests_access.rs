//! The routes of API users and of control against the OpenAPI document, on a real farm with a
//! farm token: every answer (201, 200, 204, 403, 404, 409, 422) is the documented one and
//! validates against its schema.

use crate::farm::Limits;
use crate::http::tests::{check, doc, json_of, start, submit};
use serde_json::{Value, json};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_audit_and_control_answer_as_documented() {
    let r = start(Limits::default(), Some("root")).await;
    let doc = doc();
    let c = reqwest::Client::new();
    let base = r.http.clone();
    let post = |path: &str, token: &str, body: Value| c.post(format!("{base}{path}")).bearer_auth(token).json(&body).send();

    let (s, ann) = json_of(post("/v1/tokens", "root", json!({"name": "ann", "role": "submitter"})).await.unwrap()).await;
    assert_eq!(s, 201, "{ann}");
    check(&doc, "post", "/v1/tokens", s, &ann);
    assert_eq!((ann["name"].as_str(), ann["role"].as_str(), ann["created_by"].as_str()), (Some("ann"), Some("submitter"), Some("admin")));
    let ann_t = ann["token"].as_str().unwrap().to_string();
    let (_, val) = json_of(post("/v1/tokens", "root", json!({"name": "val", "role": "viewer"})).await.unwrap()).await;
    let val_t = val["token"].as_str().unwrap().to_string();
    for (body, status) in [
        (json!({"name": "ann", "role": "viewer"}), 409),
        (json!({"name": "x", "role": "root"}), 422),
        (json!({"name": "admin", "role": "viewer"}), 422),
    ] {
        let (s, e) = json_of(post("/v1/tokens", "root", body.clone()).await.unwrap()).await;
        assert_eq!(s, status, "{body}: {e}");
        check(&doc, "post", "/v1/tokens", s, &e);
    }
    let (s, list) = json_of(c.get(format!("{base}/v1/tokens")).bearer_auth("root").send().await.unwrap()).await;
    check(&doc, "get", "/v1/tokens", s, &list);
    assert_eq!(list["tokens"].as_array().unwrap().len(), 2);
    assert!(!list.to_string().contains("hft_"), "{list}");
    let (s, e) = json_of(c.get(format!("{base}/v1/tokens")).bearer_auth(&ann_t).send().await.unwrap()).await;
    assert_eq!((s, e["error"]["code"].as_str()), (403, Some("forbidden")));
    check(&doc, "get", "/v1/tokens", s, &e);

    // ann's job: she pauses and resumes it; the viewer may not; a frame it lacks is a 404.
    let resp = c
        .post(format!("{base}/v1/jobs"))
        .bearer_auth(&ann_t)
        .multipart(
            reqwest::multipart::Form::new()
                .part("scene", reqwest::multipart::Part::bytes(crate::http::tests::scene("tiny.gltf")).file_name("tiny.gltf"))
                .text("settings", r#"{"width":16,"height":16,"spp":1}"#),
        )
        .send()
        .await
        .unwrap();
    let (s, job) = json_of(resp).await;
    assert_eq!((s, job["owner"].as_str()), (201, Some("ann")), "{job}");
    let id = job["id"].as_str().unwrap();
    let (s, e) = json_of(submit(&c, &base, "tiny.gltf", json!({})).await).await;
    assert_eq!(s, 401, "{e}");
    for (action, state) in [("pause", "paused"), ("resume", "queued")] {
        let path = format!("/v1/jobs/{{id}}/{action}");
        let (s, e) = json_of(post(&format!("/v1/jobs/{id}/{action}"), &val_t, json!({})).await.unwrap()).await;
        assert_eq!(s, 403, "{e}");
        check(&doc, "post", &path, s, &e);
        let (s, st) = json_of(post(&format!("/v1/jobs/{id}/{action}"), &ann_t, json!({})).await.unwrap()).await;
        assert_eq!((s, st["state"].as_str()), (200, Some(state)), "{st}");
        check(&doc, "post", &path, s, &st);
    }
    let (s, e) = json_of(post(&format!("/v1/jobs/{id}/frames/7/requeue"), &ann_t, json!({})).await.unwrap()).await;
    assert_eq!(s, 404, "{e}");
    check(&doc, "post", "/v1/jobs/{id}/frames/{n}/requeue", s, &e);
    for action in ["drain", "undrain"] {
        let (s, e) = json_of(post(&format!("/v1/workers/nobody/{action}"), "root", json!({})).await.unwrap()).await;
        assert_eq!(s, 404, "{e}");
        check(&doc, "post", &format!("/v1/workers/{{id}}/{action}"), s, &e);
        let (s, e) = json_of(post(&format!("/v1/workers/nobody/{action}"), &ann_t, json!({})).await.unwrap()).await;
        assert_eq!(s, 403, "{e}");
    }

    // The audit log: the calls above, newest first, refusals included.
    let (s, log) = json_of(c.get(format!("{base}/v1/audit?limit=500")).bearer_auth("root").send().await.unwrap()).await;
    check(&doc, "get", "/v1/audit", s, &log);
    let entries = log["entries"].as_array().unwrap();
    assert_eq!(entries[0]["path"], "/v1/workers/nobody/undrain", "{log}");
    assert!(entries.iter().any(|e| e["actor"] == "val" && e["status"] == 403 && e["path"] == format!("/v1/jobs/{id}/pause")), "{log}");
    let (s, e) = json_of(c.get(format!("{base}/v1/audit?limit=0")).bearer_auth("root").send().await.unwrap()).await;
    assert_eq!(s, 400);
    check(&doc, "get", "/v1/audit", s, &e);

    let resp = c.delete(format!("{base}/v1/tokens/ann")).bearer_auth("root").send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 204);
    let (s, e) = json_of(c.delete(format!("{base}/v1/tokens/ann")).bearer_auth("root").send().await.unwrap()).await;
    assert_eq!(s, 404);
    check(&doc, "delete", "/v1/tokens/{name}", s, &e);
    let (s, _) = json_of(c.get(format!("{base}/v1/jobs")).bearer_auth(&ann_t).send().await.unwrap()).await;
    assert_eq!(s, 401, "a revoked token");
    drop(r.farm);
}
