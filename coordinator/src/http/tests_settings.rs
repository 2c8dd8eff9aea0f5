//! A submission's settings: the OpenAPI's `SubmitSettings` and `RenderSettings` are the
//! structs' own schemas and accept exactly what the parser (`JobSpec::parse`) accepts; bad
//! pass settings and `frames` are refused by name; a job of several frames is checked at its
//! first frame.

use super::tests::{check, doc, errors, get_json, json_of, named, start, submit};
use crate::farm::Limits;
use hemifarm_render::RenderSettings;
use serde_json::json;
use std::collections::BTreeSet;

#[test]
fn the_settings_schemas_are_render_settings_own() {
    let doc = doc();
    // Fields left out of JSON at their defaults (frame, fps, denoise, denoise_aux, reuse,
    // temporal_chunk) are set, so every field shows.
    let every = RenderSettings {
        frame: Some(1),
        fps: Some(24.0),
        denoise: true,
        denoise_aux: hemifarm_render::settings::DenoiseAux::Raw,
        reuse: hemifarm_render::settings::Reuse::Control,
        temporal_chunk: 2,
        ..RenderSettings::default()
    };
    let fields: BTreeSet<String> = serde_json::to_value(every).unwrap().as_object().unwrap().keys().cloned().collect();
    let schema = &doc["components"]["schemas"]["RenderSettings"];
    let props: BTreeSet<String> = schema["properties"].as_object().unwrap().keys().cloned().collect();
    assert_eq!(props, fields);
    assert_eq!(schema["additionalProperties"], false);
    let submit = named("SubmitSettings");
    // The job's own fields, `frames` among them (the handler reads it; the schema says so).
    let mut with_job = fields.clone();
    with_job.extend(["tile_size", "priority", "frames", "notify_url", "after", "max_workers", "requires"].map(String::from));
    let submit_props: BTreeSet<String> =
        doc["components"]["schemas"]["SubmitSettings"]["properties"].as_object().unwrap().keys().cloned().collect();
    assert_eq!(submit_props, with_job);
    // What the schema accepts, the parser accepts, and the other way round.
    for (body, ok) in [
        (json!({}), true),
        (json!({"width": 64, "spp": 2, "method": "hemicache", "tile_size": 16, "priority": 5}), true),
        (json!({"walk": "hilbert", "share_hemispheres": false, "priority": null}), true),
        (json!({"sppp": 2}), false),
        (json!({"method": "whitted"}), false),
        (json!({"priority": 5000}), false),
        (json!({"tile_size": 0}), false),
        (json!({"tile_size": 4096, "priority": -1000}), true),
        (json!({"tile_size": 4097}), false),
        (json!({"priority": -1001}), false),
        (json!({"frames": "1-48:2"}), true),
        (json!({"frames": 7}), true),
        (json!({"frames": null}), true),
        (json!({"frames": [1, 2]}), false),
        (json!({"notify_url": "https://ci.example/hook"}), true),
        (json!({"notify_url": 7}), false),
        (json!({"after": ["ab12"], "max_workers": 2, "requires": ["gpu"]}), true),
        (json!({"max_workers": 0}), false),
        (json!({"after": "ab12"}), false),
        (json!({"denoise": true, "denoise_aux": "raw"}), true),
        (json!({"denoise_aux": "noisy"}), false),
    ] {
        let schema_ok = errors(&doc, &submit, &body).is_empty();
        let parser_ok = crate::http::jobs::parse_spec(Some(body.to_string().as_bytes())).is_ok();
        assert_eq!((schema_ok, parser_ok), (ok, ok), "{body}");
    }
    let prio = named("PriorityRequest");
    assert!(errors(&doc, &prio, &json!({"priority": 7})).is_empty());
    for bad in [json!({"priority": 1001}), json!({"priority": 1.5}), json!({"prio": 1}), json!({"priority": 1, "x": 2})] {
        assert!(!errors(&doc, &prio, &bad).is_empty(), "{bad}");
        assert!(crate::http::ops::parse_priority(bad.to_string().as_bytes()).is_err(), "{bad}");
    }
}

/// The validation can fail: a status with a missing, an extra or a mistyped field is refused.
#[test]
fn the_schemas_refuse_what_the_api_never_sends() {
    let doc = doc();
    let s = named("JobStatus");
    let good = json!({
        "id": "3f9c2a7d11b04e58", "state": "running", "owner": "ann", "priority": 0, "progress": 0.25,
        "tiles": {"total": 64, "done": 16, "running": 4, "queued": 44, "failed": 0, "resumed": 0},
        "rays": 1_843_200, "cache_hit_ratio": 0.0, "elapsed": 2.5, "eta": null, "error": null,
        "created_at": 1_765_530_000.0, "started_at": 1_765_530_000.5, "finished_at": null,
        "width": 256, "height": 256, "tile_size": 32, "method": "path", "spp": 16,
        "settings": serde_json::to_value(RenderSettings::default()).unwrap(),
        "scene": {"hash": "9b1e", "triangles": 150, "warnings": []},
        "attempts": {"retries": 0, "leases_expired": 0, "leases_lost": 0, "results_fenced": 0},
        "frames": {"total": 1, "done": 0, "list": [
            {"frame": null, "state": "running", "tiles_done": 16, "tiles_total": 64, "passes_done": 0}]},
        "passes_done": 0, "estimated_relmse": null, "webhooks": null,
        "after": [], "waiting_for": [], "max_workers": null, "requires": [], "unservable": null,
    });
    assert_eq!(errors(&doc, &s, &good), Vec::<String>::new());
    serde_json::from_value::<crate::http::types::JobStatus>(good.clone()).unwrap();
    let mut missing = good.clone();
    missing.as_object_mut().unwrap().remove("eta");
    let mut extra = good.clone();
    extra["surprise"] = json!(1);
    let mut state = good.clone();
    state["state"] = json!("sleeping");
    let mut negative = good.clone();
    negative["tiles"]["done"] = json!(-1);
    let mut settings = good.clone();
    settings["settings"]["sppp"] = json!(1);
    // A missing nullable field: the schema refuses it (serde would read it as None).
    assert!(!errors(&doc, &s, &missing).is_empty(), "missing eta validated");
    for (what, bad) in [("extra field", extra), ("unknown state", state), ("negative count", negative), ("unknown setting", settings)] {
        assert!(!errors(&doc, &s, &bad).is_empty(), "{what} validated");
        assert!(serde_json::from_value::<crate::http::types::JobStatus>(bad).is_err(), "{what} was read");
    }
    assert!(!errors(&doc, &named("ErrorBody"), &json!({"error": {"code": "x"}})).is_empty());
}

/// A frame's preview is the frame so far once it has a tile; before that a 409 that says so
/// (no worker here, so no frame ever gets one).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frame_without_a_finished_tile_has_no_preview_yet() {
    let r = start(Limits::default(), None).await;
    let doc = doc();
    let c = reqwest::Client::new();
    let base = r.http.clone();
    let (s, job) =
        json_of(submit(&c, &base, "room_moving_cube.gltf", json!({"width": 16, "height": 16, "spp": 1, "frames": "0-2"})).await).await;
    assert_eq!(s, 201, "{job}");
    // The scene was checked at the job's first frame, so it carries no rest-pose warning
    // (`hemifarm submit ANIMATED --frames 0-2` used to print "no frame was given").
    let warnings = job["scene"]["warnings"].as_array().unwrap();
    assert!(!warnings.iter().any(|w| w.as_str().unwrap().contains("rest pose")), "{job}");
    let id = job["id"].as_str().unwrap();
    let (s, e) = get_json(&c, &format!("{base}/v1/jobs/{id}/frames/1/preview.png")).await;
    assert_eq!(s, 409);
    check(&doc, "get", "/v1/jobs/{id}/frames/{n}/preview.png", s, &e);
    assert_eq!(e["error"]["code"], "not_done");
    assert!(
        e["error"]["message"].as_str().unwrap().contains("frame 1 of job")
            && e["error"]["message"].as_str().unwrap().contains("no finished tile yet"),
        "{e}"
    );
    drop(r.farm);
}

/// The passes' settings are accepted (`target_error` and `time_limit` render in waves) and a
/// bad value of one is refused 422 naming the field: zero, negative, not a number.
#[test]
fn pass_settings_are_accepted_and_bad_values_refused_by_name() {
    for ok in [json!({"target_error": 0.01}), json!({"time_limit": 5.0}), json!({"target_error": 0.01, "adaptive": false, "passes": 8})] {
        let s = crate::http::jobs::parse_spec(Some(ok.to_string().as_bytes())).unwrap_or_else(|e| panic!("{ok}: {}", e.message)).render;
        assert!(s.target_error.is_some() || s.time_limit.is_some(), "{ok}");
    }
    for name in ["target_error", "time_limit", "passes"] {
        for bad in [json!(0), json!(-1.0), json!("NaN"), json!("fast")] {
            let body = json!({ name: bad });
            let e = crate::http::jobs::parse_spec(Some(body.to_string().as_bytes())).unwrap_err();
            assert!(e.status == axum::http::StatusCode::UNPROCESSABLE_ENTITY && e.message.contains(name), "{body}: {}", e.message);
        }
    }
    assert!(crate::http::jobs::parse_spec(Some(br#"{"passes": 1, "interleave": 2}"#)).is_ok());
    // One frame, a frame list.
    assert!(crate::http::jobs::parse_spec(Some(br#"{"passes": 4, "frame": 3}"#)).is_ok());
    let p = crate::http::jobs::parse_spec(Some(br#"{"frames": "1-9:4"}"#)).unwrap();
    assert_eq!(p.frames.unwrap().frames(), &[1, 5, 9]);
    let p = crate::http::jobs::parse_spec(Some(br#"{"frames": "7"}"#)).unwrap();
    assert_eq!((p.frames, p.render.frame), (None, Some(7)));
    for bad in [r#"{"frames": "5-1"}"#, r#"{"frames": "0:0"}"#, r#"{"frames": [1]}"#, r#"{"frames": "1-3", "frame": 2}"#] {
        let e = crate::http::jobs::parse_spec(Some(bad.as_bytes())).unwrap_err();
        assert!(e.status == axum::http::StatusCode::UNPROCESSABLE_ENTITY && e.message.contains("frames"), "{bad}: {}", e.message);
    }
}

/// `denoise` runs on the coordinator after stitching: accepted where OIDN loads, refused at
/// submission (422, naming it and how to install it) where it does not.
#[test]
fn denoise_is_accepted_exactly_when_this_coordinator_can_denoise() {
    let r = crate::http::jobs::parse_spec(Some(br#"{"denoise": true}"#));
    match hemifarm_render::denoise::check_available() {
        Ok(_) => assert!(r.unwrap().render.denoise),
        Err(_) => {
            let e = r.unwrap_err();
            assert_eq!(e.status, axum::http::StatusCode::UNPROCESSABLE_ENTITY);
            assert!(e.message.contains("denoise") && e.message.contains("tools/oidn/install.sh"), "{}", e.message);
        }
    }
}
