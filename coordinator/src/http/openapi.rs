//! `GET /openapi.json`: the HTTP API as an OpenAPI 3.1 document.
//!
//! Written by hand beside the code, because the handlers answer with `serde_json` documents
//! built where the data lives ([`crate::job::JobRt::status_json`], the scheduler's worker
//! list) rather than with derive-able types. What keeps it honest are the tests below: every
//! route in the router's source is here with its methods; every path here answers; the
//! settings schema lists exactly the fields [`RenderSettings`] (de)serializes; every example
//! validates against its schema; and the real responses of a running farm (status, job list,
//! workers, errors, health) validate against the schemas too, with `additionalProperties:
//! false`, so a field added to a response without being documented fails a test.
//!
//! [`RenderSettings`]: hemifarm_render::RenderSettings

use serde_json::{Value, json};

fn r(name: &str) -> Value {
    json!({"$ref": format!("#/components/schemas/{name}")})
}

fn nullable(t: &str) -> Value {
    json!({"type": [t, "null"]})
}

fn error_response(description: &str, code: &str, message: &str) -> Value {
    json!({
        "description": description,
        "content": {"application/json": {
            "schema": r("Error"),
            "example": {"error": {"code": code, "message": message}},
        }},
    })
}

fn id_param() -> Value {
    json!({"name": "id", "in": "path", "required": true, "schema": {"type": "string"},
           "description": "The job id returned by POST /v1/jobs."})
}

fn job_status_example() -> Value {
    json!({
        "id": "3f9c2a7d11b04e58",
        "state": "running",
        "priority": 0,
        "progress": 0.25,
        "tiles": {"total": 64, "done": 16, "running": 4, "queued": 44, "failed": 0, "resumed": 0},
        "rays": 1_843_200,
        "cache_hit_ratio": 0.0,
        "elapsed": 2.5,
        "eta": 7.5,
        "error": null,
        "created_at": 1_765_530_000.0,
        "started_at": 1_765_530_000.5,
        "finished_at": null,
        "width": 256,
        "height": 256,
        "tile_size": 32,
        "method": "path",
        "spp": 16,
        "settings": settings_example(),
        "scene": {"hash": "9b1e…", "triangles": 150, "warnings": []},
        "attempts": {"retries": 0, "leases_expired": 0, "leases_lost": 0, "results_fenced": 0},
    })
}

fn settings_example() -> Value {
    json!({
        "width": 256, "height": 256, "method": "path", "spp": 16, "seed": 0, "max_depth": 64,
        "camera": null, "cells_z": 16, "cells_phi": 32, "hemi_depth": null,
        "cache_capacity": null, "supercell": 2, "shadow_rays": 10, "light_removal": "exact",
        "walk": "serpentine", "reuse_guard": "visibility", "projection": "fast", "cell_paths": 1,
        "share_hemispheres": true,
    })
}

fn worker_example() -> Value {
    json!({
        "id": "render-07-1a2b3c4d", "session": 3, "hostname": "render-07", "version": "0.1.0",
        "peer": "10.0.0.7:53122", "slots": 16, "busy": 16, "connected_at": 1_765_529_000.0,
        "tiles_done": 4210, "tiles_failed": 0, "results_fenced": 1, "leases_expired": 0,
    })
}

/// The render settings a job takes (the `settings` part of a submission, less `tile_size`
/// and `priority`): the fields of `hemifarm_render::RenderSettings`.
fn render_settings_schema() -> Value {
    let u = |d: &str| json!({"type": "integer", "minimum": 0, "description": d});
    let ou = |d: &str| json!({"type": ["integer", "null"], "minimum": 0, "description": d});
    let e = |vals: &[&str], d: &str| json!({"type": "string", "enum": vals, "description": d});
    json!({
        "type": "object",
        "additionalProperties": false,
        "description": "Render settings; every field is optional and unknown fields are refused (422).",
        "properties": {
            "width": ou("Image width; null: the scene's extras.resolution, else 512."),
            "height": ou("Image height; null: from the width at the camera's aspect."),
            "method": e(&["path", "hemicache"], "path: path tracing with NEE (reference); hemicache: the paper's hemisphere cache."),
            "spp": ou("Samples per pixel; null: 64 for path, 8 for hemicache (samples on one surface share a hemisphere)."),
            "seed": u("Seed of every pixel's random streams."),
            "max_depth": u("Maximum path length in segments."),
            "camera": ou("Camera node index; null: the first perspective camera."),
            "cells_z": u("hemicache: cells along z = cos θ."),
            "cells_phi": u("hemicache: cells along azimuth."),
            "hemi_depth": ou("hemicache: path segments after a cell ray's hit; null: max_depth − 1."),
            "cache_capacity": ou("hemicache: cache points kept per tile; null: 2 × cells."),
            "supercell": u("hemicache: super-cell edge in cells (1 disables super-cells)."),
            "shadow_rays": u("Shadow rays per area light for the direct term."),
            "light_removal": e(&["exact", "clip"], "hemicache: how light is kept out of the hemisphere."),
            "walk": e(&["serpentine", "hilbert"], "Pixel order within a tile."),
            "reuse_guard": e(&["none", "plane", "visibility", "occlusion"], "hemicache: when a cache point may be reused."),
            "projection": e(&["atan2", "fast"], "hemicache: how a cache point is mapped to its cell."),
            "cell_paths": u("hemicache: paths traced per new cell."),
            "share_hemispheres": {"type": "boolean", "description": "hemicache: camera samples of a pixel that hit the same surface share one hemisphere."},
        },
    })
}

fn submit_settings_schema() -> Value {
    let mut s = render_settings_schema();
    let props = s["properties"].as_object_mut().unwrap();
    props.insert(
        "tile_size".into(),
        json!({"type": ["integer", "null"], "minimum": 1, "maximum": 4096, "description": "Tile edge in pixels (default 32)."}),
    );
    props.insert(
        "priority".into(),
        json!({"type": ["integer", "null"], "minimum": -1000, "maximum": 1000, "description": "Higher first; FIFO within a priority (default 0)."}),
    );
    s["description"] = json!("The `settings` part of a submission: render settings plus the job's tile_size and priority.");
    s
}

fn job_status_schema() -> Value {
    let int = json!({"type": "integer", "minimum": 0});
    let mut s = json!({
        "type": "object", "additionalProperties": false,
        "required": ["id", "state", "priority", "progress", "tiles", "rays", "cache_hit_ratio",
                     "elapsed", "eta", "error", "created_at", "started_at", "finished_at",
                     "width", "height", "tile_size", "method", "spp", "settings", "scene", "attempts"],
        "properties": {
            "id": {"type": "string"},
            "state": r("JobState"),
            "priority": {"type": "integer"},
            "progress": {"type": "number", "minimum": 0, "maximum": 1, "description": "Fraction of tiles done."},
            "rays": {"type": "integer", "minimum": 0, "description": "Rays traced in finished tiles."},
            "cache_hit_ratio": {"type": "number", "minimum": 0, "maximum": 1, "description": "hemicache: super-cells filled from the cache / all super-cells (0 for path)."},
            "elapsed": {"type": ["number", "null"], "description": "Seconds since the job started (to its end once finished)."},
            "eta": {"type": ["number", "null"], "description": "Estimated seconds to completion; null until estimable."},
            "error": nullable("string"),
            "created_at": {"type": "number", "description": "Unix seconds."},
            "started_at": nullable("number"),
            "finished_at": nullable("number"),
            "width": int, "height": int, "tile_size": int,
            "method": {"type": "string", "enum": ["path", "hemicache"]},
            "spp": int,
            "settings": r("RenderSettings"),
                        },
    });
    let props = s["properties"].as_object_mut().unwrap();
    props.insert(
        "tiles".into(),
        json!({
            "type": "object", "additionalProperties": false,
            "required": ["total", "done", "running", "queued", "failed", "resumed"],
            "properties": {
                "total": int, "done": int, "running": int, "queued": int,
                "failed": {"type": "integer", "minimum": 0, "description": "Tiles that failed at least once (they are retried)."},
                "resumed": {"type": "integer", "minimum": 0, "description": "Tiles found finished when this coordinator started."},
            },
        }),
    );
    props.insert("scene".into(), json!({
        "type": "object", "additionalProperties": false,
        "required": ["hash", "triangles", "warnings"],
        "properties": {
            "hash": {"type": "string", "description": "SHA-256 of the scene file."},
            "triangles": int,
            "warnings": {"type": "array", "items": {"type": "string"}, "description": "What the scene holds that the renderer does not support."},
        },
    }));
    props.insert(
        "attempts".into(),
        json!({
            "type": "object", "additionalProperties": false,
            "required": ["retries", "leases_expired", "leases_lost", "results_fenced"],
            "properties": {"retries": int, "leases_expired": int, "leases_lost": int, "results_fenced": int},
        }),
    );
    s
}

fn schemas() -> Value {
    let int = json!({"type": "integer", "minimum": 0});
    let num = json!({"type": "number"});
    json!({
        "Error": {
            "type": "object", "additionalProperties": false, "required": ["error"],
            "properties": {"error": {
                "type": "object", "additionalProperties": false, "required": ["code", "message"],
                "properties": {
                    "code": {"type": "string", "description": "Machine-readable: bad_request, invalid_settings, invalid_scene, too_large, unauthorized, not_found, not_done, already_finished, storage, internal, preview."},
                    "message": {"type": "string", "description": "What went wrong and what to do about it."},
                },
            }},
        },
        "Health": {
            "type": "object", "additionalProperties": false, "required": ["status", "version"],
            "properties": {"status": {"type": "string", "enum": ["ok"]}, "version": {"type": "string"}},
        },
        "RenderSettings": render_settings_schema(),
        "SubmitSettings": submit_settings_schema(),
        "JobState": {"type": "string", "enum": ["queued", "running", "done", "failed", "canceled"]},
        "JobStatus": job_status_schema(),
        "JobList": {
            "type": "object", "additionalProperties": false, "required": ["jobs"],
            "properties": {"jobs": {"type": "array", "items": r("JobStatus"), "description": "Newest first."}},
        },
        "Worker": {
            "type": "object", "additionalProperties": false,
            "required": ["id", "session", "hostname", "version", "peer", "slots", "busy",
                         "connected_at", "tiles_done", "tiles_failed", "results_fenced", "leases_expired"],
            "properties": {
                "id": {"type": "string"}, "session": int, "hostname": {"type": "string"},
                "version": {"type": "string"}, "peer": {"type": "string"},
                "slots": int, "busy": int, "connected_at": num,
                "tiles_done": int, "tiles_failed": int, "results_fenced": int, "leases_expired": int,
            },
        },
        "WorkerList": {
            "type": "object", "additionalProperties": false, "required": ["workers"],
            "properties": {"workers": {"type": "array", "items": r("Worker")}},
        },
        "PriorityRequest": {
            "type": "object", "additionalProperties": false, "required": ["priority"],
            "properties": {"priority": {"type": "integer", "minimum": -1000, "maximum": 1000}},
        },
    })
}

fn json_ok(description: &str, schema: &str, example: Value) -> Value {
    json!({"description": description, "content": {"application/json": {"schema": r(schema), "example": example}}})
}

fn paths() -> Value {
    let not_found = error_response("No such job.", "not_found", "no job \"nope\"");
    let unauthorized = error_response("The farm has a token and the request lacks it or has a wrong one.", "unauthorized", "wrong token");
    json!({
        "/healthz": {"get": {
            "operationId": "healthz", "summary": "Liveness; never needs the token.", "security": [],
            "responses": {"200": json_ok("Up.", "Health", json!({"status": "ok", "version": "0.1.0"}))},
        }},
        "/v1/jobs": {
            "post": {
                "operationId": "submitJob", "summary": "Submit a scene with settings.",
                "requestBody": {"required": true, "content": {"multipart/form-data": {
                    "schema": {
                        "type": "object", "required": ["scene"], "additionalProperties": false,
                        "properties": {
                            "scene": {"type": "string", "format": "binary", "description": "A .gltf (buffers embedded as data: URIs) or .glb file."},
                            "settings": r("SubmitSettings"),
                        },
                    },
                    "encoding": {"settings": {"contentType": "application/json"}},
                    "example": {"scene": "(the bytes of room.gltf)", "settings": {"width": 256, "height": 256, "spp": 16, "method": "path", "tile_size": 32, "priority": 0}},
                }}},
                "responses": {
                    "201": json_ok("Accepted and queued: the job's status.", "JobStatus", {
                        let mut e = job_status_example();
                        e["state"] = json!("queued"); e["progress"] = json!(0.0);
                        e["tiles"] = json!({"total": 64, "done": 0, "running": 0, "queued": 64, "failed": 0, "resumed": 0});
                        e["rays"] = json!(0); e["elapsed"] = Value::Null; e["eta"] = Value::Null;
                        e["started_at"] = Value::Null;
                        e
                    }),
                    "400": error_response("Malformed multipart body, unknown part, or no scene.", "bad_request", "the 'scene' part (a .gltf or .glb file) is missing"),
                    "401": unauthorized.clone(),
                    "413": error_response("The upload exceeds --max-upload-mb.", "too_large", "the scene is 300000000 bytes; this farm's limit is 268435456 (--max-upload-mb)"),
                    "422": error_response("Bad settings (unknown field, out of range, over a limit) or a scene that does not load.", "invalid_settings", "settings: unknown field `sppp`"),
                },
            },
            "get": {
                "operationId": "listJobs", "summary": "Every job, newest first.",
                "responses": {"200": json_ok("The jobs.", "JobList", json!({"jobs": [job_status_example()]})), "401": unauthorized.clone()},
            },
        },
        "/v1/jobs/{id}": {
            "parameters": [id_param()],
            "get": {
                "operationId": "getJob", "summary": "A job's status.",
                "responses": {"200": json_ok("The status.", "JobStatus", job_status_example()), "401": unauthorized.clone(), "404": not_found.clone()},
            },
            "delete": {
                "operationId": "deleteJob", "summary": "Cancel (if running) and forget a job and its files.",
                "responses": {"204": {"description": "Deleted."}, "401": unauthorized.clone(), "404": not_found.clone()},
            },
        },
        "/v1/jobs/{id}/events": {
            "parameters": [id_param()],
            "get": {
                "operationId": "jobEvents",
                "summary": "Server-Sent Events: `progress` (a JobStatus) on every change, then one event named after the terminal state (`done`, `failed`, `canceled`; or `deleted`), then the stream ends.",
                "responses": {"200": {"description": "An event stream whose data are JobStatus documents.", "content": {"text/event-stream": {"schema": {"type": "string"}}}}, "401": unauthorized.clone(), "404": not_found.clone()},
            },
        },
        "/v1/jobs/{id}/result": {
            "parameters": [id_param()],
            "get": {
                "operationId": "getResult", "summary": "The finished frame: a linear EXR with the same channels `hemifarm render` writes.",
                "responses": {
                    "200": {"description": "The EXR.", "content": {"image/x-exr": {"schema": {"type": "string", "format": "binary"}}}},
                    "401": unauthorized.clone(), "404": not_found.clone(),
                    "409": error_response("The job is not done yet.", "not_done", "job 3f9c2a7d11b04e58 is running (25% of tiles done); its result exists once it is done"),
                },
            },
        },
        "/v1/jobs/{id}/preview.png": {
            "parameters": [id_param()],
            "get": {
                "operationId": "getPreview", "summary": "The frame so far, tone-mapped to sRGB: finished tiles in place, the rest black.",
                "responses": {"200": {"description": "A PNG.", "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}, "401": unauthorized.clone(), "404": not_found.clone()},
            },
        },
        "/v1/jobs/{id}/cancel": {
            "parameters": [id_param()],
            "post": {
                "operationId": "cancelJob", "summary": "Cancel an unfinished job; its leased tiles are canceled on their workers.",
                "responses": {
                    "200": json_ok("Canceled: the job's status.", "JobStatus", { let mut e = job_status_example(); e["state"] = json!("canceled"); e["eta"] = Value::Null; e["finished_at"] = json!(1_765_530_003.0); e }),
                    "401": unauthorized.clone(), "404": not_found.clone(),
                    "409": error_response("Already finished.", "already_finished", "job 3f9c2a7d11b04e58 is already done"),
                },
            },
        },
        "/v1/jobs/{id}/priority": {
            "parameters": [id_param()],
            "post": {
                "operationId": "setPriority", "summary": "Re-prioritise an unfinished job: its queued tiles move in service order now.",
                "requestBody": {"required": true, "content": {"application/json": {"schema": r("PriorityRequest"), "example": {"priority": 10}}}},
                "responses": {
                    "200": json_ok("The job's status with its new priority.", "JobStatus", { let mut e = job_status_example(); e["priority"] = json!(10); e }),
                    "401": unauthorized.clone(), "404": not_found.clone(),
                    "409": error_response("Already finished.", "already_finished", "job 3f9c2a7d11b04e58 is already done"),
                    "422": error_response("Not {\"priority\": integer in -1000..=1000}.", "invalid_settings", "priority 5000 must be an integer in -1000..=1000"),
                },
            },
        },
        "/v1/workers": {"get": {
            "operationId": "listWorkers", "summary": "Connected worker sessions.",
            "responses": {"200": json_ok("The workers.", "WorkerList", json!({"workers": [worker_example()]})), "401": unauthorized.clone()},
        }},
        "/v1/events": {"get": {
            "operationId": "farmEvents",
            "summary": "Server-Sent Events for the whole farm, the dashboard's feed: on connect `jobs` (a JobList) and `workers` (a WorkerList); then, at most every 250 ms, `job` (a JobStatus) for each job that changed, `deleted` ({\"id\"}) for each job that is gone, and `workers` when the workers changed.",
            "responses": {"200": {"description": "An event stream.", "content": {"text/event-stream": {"schema": {"type": "string"}}}}, "401": unauthorized.clone()},
        }},
        "/metrics": {"get": {
            "operationId": "metrics", "summary": "Prometheus text exposition; series prefixed hemifarm_ (see docs/deploy.md).",
            "responses": {"200": {"description": "Metrics.", "content": {"text/plain": {"schema": {"type": "string"}}}}, "401": unauthorized.clone()},
        }},
        "/openapi.json": {"get": {
            "operationId": "openapi", "summary": "This document.", "security": [],
            "responses": {"200": {"description": "OpenAPI 3.1.", "content": {"application/json": {"schema": {"type": "object"}}}}},
        }},
        "/": {"get": {
            "operationId": "dashboard", "summary": "The web dashboard (HTML; its scripts ask for the token if the farm has one).", "security": [],
            "responses": {"200": {"description": "HTML.", "content": {"text/html": {"schema": {"type": "string"}}}}},
        }},
        "/dashboard/{file}": {"get": {
            "operationId": "dashboardAsset", "summary": "The dashboard's script and style sheet.", "security": [],
            "parameters": [{"name": "file", "in": "path", "required": true, "schema": {"type": "string", "enum": ["app.js", "style.css"]}}],
            "responses": {"200": {"description": "The file."}, "404": error_response("No such file.", "not_found", "no such route")},
        }},
    })
}

/// The whole document.
pub fn spec() -> Value {
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "hemifarm",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "A distributed render farm for the hemisphere-cache renderer. Errors are {\"error\": {\"code\", \"message\"}} with a 4xx/5xx status. With a farm token, every route but /healthz, /openapi.json and the dashboard's files needs Authorization: Bearer <token>.",
        },
        "servers": [{"url": "/"}],
        "security": [{"bearer": []}],
        "paths": paths(),
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": schemas(),
        },
    })
}

/// A JSON Schema validator for the subset this document uses: `$ref` (local), `type` (one or
/// several), `enum`, `properties`, `required`, `additionalProperties: false`, `items`,
/// `minimum`, `maximum`. Returns every violation with its JSON path.
#[cfg(test)]
pub fn validate(doc: &Value, schema: &Value, value: &Value, path: &str, errors: &mut Vec<String>) {
    if let Some(reference) = schema.get("$ref").and_then(Value::as_str) {
        let name = reference.trim_start_matches("#/components/schemas/");
        match doc["components"]["schemas"].get(name) {
            Some(s) => return validate(doc, s, value, path, errors),
            None => return errors.push(format!("{path}: unknown $ref {reference}")),
        }
    }
    if let Some(t) = schema.get("type") {
        let types: Vec<&str> = match t {
            Value::String(s) => vec![s.as_str()],
            Value::Array(a) => a.iter().filter_map(Value::as_str).collect(),
            _ => vec![],
        };
        let ok = types.iter().any(|t| match *t {
            "null" => value.is_null(),
            "string" => value.is_string(),
            "boolean" => value.is_boolean(),
            "integer" => value.is_i64() || value.is_u64(),
            "number" => value.is_number(),
            "array" => value.is_array(),
            "object" => value.is_object(),
            _ => false,
        });
        if !ok {
            return errors.push(format!("{path}: {value} is not of type {t}"));
        }
    }
    if let Some(e) = schema.get("enum").and_then(Value::as_array) {
        if !value.is_null() && !e.contains(value) {
            errors.push(format!("{path}: {value} is not one of {}", Value::Array(e.clone())));
        }
    }
    if let Some(x) = value.as_f64() {
        if schema.get("minimum").and_then(Value::as_f64).is_some_and(|m| x < m) {
            errors.push(format!("{path}: {x} is below the minimum"));
        }
        if schema.get("maximum").and_then(Value::as_f64).is_some_and(|m| x > m) {
            errors.push(format!("{path}: {x} is above the maximum"));
        }
    }
    if let (Some(obj), Some(props)) = (value.as_object(), schema.get("properties").and_then(Value::as_object)) {
        for req in schema.get("required").and_then(Value::as_array).into_iter().flatten() {
            if let Some(k) = req.as_str() {
                if !obj.contains_key(k) {
                    errors.push(format!("{path}: required field {k:?} is missing"));
                }
            }
        }
        for (k, v) in obj {
            match props.get(k) {
                Some(s) => validate(doc, s, v, &format!("{path}.{k}"), errors),
                None if schema.get("additionalProperties") == Some(&Value::Bool(false)) => {
                    errors.push(format!("{path}: field {k:?} is not in the schema"))
                }
                None => {}
            }
        }
    }
    if let (Some(items), Some(arr)) = (schema.get("items"), value.as_array()) {
        for (i, v) in arr.iter().enumerate() {
            validate(doc, items, v, &format!("{path}[{i}]"), errors);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// `(path, methods)` of every `.route("…", …)` in a router's source.
    fn routes_in_source(src: &str) -> Vec<(String, BTreeSet<String>)> {
        let mut out = Vec::new();
        for chunk in src.split(".route(\"").skip(1) {
            let Some((path, rest)) = chunk.split_once('"') else {
                continue;
            };
            // The handler expression runs to the end of the line (rustfmt keeps it there).
            let expr = rest.lines().next().unwrap_or("");
            let methods = ["get", "post", "delete", "put", "patch"]
                .into_iter()
                .filter(|m| expr.contains(&format!("{m}(")))
                .map(String::from)
                .collect();
            out.push((path.to_string(), methods));
        }
        out
    }

    #[test]
    fn every_route_in_the_router_is_documented_with_its_methods() {
        let spec = spec();
        let mut sources = vec![
            ("jobs.rs", include_str!("jobs.rs")),
            ("ops.rs", include_str!("ops.rs")),
            ("dashboard.rs", include_str!("dashboard.rs")),
        ];
        sources.retain(|(_, s)| !s.is_empty());
        let mut seen = 0;
        for (file, src) in sources {
            for (path, methods) in routes_in_source(src) {
                seen += 1;
                let doc = spec["paths"].get(&path).unwrap_or_else(|| panic!("{file}: route {path} is not in /openapi.json"));
                assert!(!methods.is_empty(), "{file}: no method found for {path}");
                for m in &methods {
                    assert!(doc.get(m).is_some(), "{file}: {m} {path} is not in /openapi.json");
                }
            }
        }
        assert!(seen >= 13, "found only {seen} routes: is the source scan broken?");
    }

    #[test]
    fn routes_in_source_finds_methods() {
        let r = routes_in_source(".route(\"/a/{id}\", get(x).delete(y))\n.route(\"/b\", post(z))");
        assert_eq!(r[0].0, "/a/{id}");
        assert_eq!(r[0].1, ["delete", "get"].into_iter().map(String::from).collect());
        assert_eq!(r[1].1, ["post"].into_iter().map(String::from).collect());
    }

    #[test]
    fn settings_schema_lists_exactly_the_render_settings_fields() {
        let default = serde_json::to_value(hemifarm_render::RenderSettings::default()).unwrap();
        let fields: BTreeSet<&String> = default.as_object().unwrap().keys().collect();
        let spec = spec();
        let documented: BTreeSet<&String> =
            spec["components"]["schemas"]["RenderSettings"]["properties"].as_object().unwrap().keys().collect();
        assert_eq!(fields, documented, "RenderSettings and its schema differ");
        // Every documented enum value is accepted by the real type.
        for (field, schema) in spec["components"]["schemas"]["RenderSettings"]["properties"].as_object().unwrap() {
            for v in schema.get("enum").and_then(Value::as_array).into_iter().flatten() {
                let doc = json!({ field.as_str(): v });
                assert!(
                    serde_json::from_value::<hemifarm_render::RenderSettings>(doc.clone()).is_ok(),
                    "documented {field} = {v} is refused by RenderSettings"
                );
            }
        }
        // And the serialized defaults are valid under it.
        let mut errors = Vec::new();
        validate(&spec, &r("RenderSettings"), &default, "$", &mut errors);
        assert!(errors.is_empty(), "{errors:#?}");
    }

    /// Every `example` next to a `schema` in the document, with where it is.
    fn examples(v: &Value, at: &str, out: &mut Vec<(String, Value, Value)>) {
        if let Some(obj) = v.as_object() {
            if let (Some(s), Some(e)) = (obj.get("schema"), obj.get("example")) {
                out.push((at.to_string(), s.clone(), e.clone()));
            }
            for (k, x) in obj {
                examples(x, &format!("{at}/{k}"), out);
            }
        }
    }

    #[test]
    fn every_example_validates_against_its_schema() {
        let spec = spec();
        let mut found = Vec::new();
        examples(&spec["paths"], "paths", &mut found);
        assert!(found.len() >= 20, "only {} examples", found.len());
        for (at, schema, example) in &found {
            let mut errors = Vec::new();
            // The multipart example holds the settings part as JSON.
            validate(&spec, schema, example, "$", &mut errors);
            assert!(errors.is_empty(), "{at}: {errors:#?}");
        }
    }

    #[test]
    fn request_examples_are_accepted_by_the_real_parsers() {
        let spec = spec();
        let submit = &spec["paths"]["/v1/jobs"]["post"]["requestBody"]["content"]["multipart/form-data"]["example"]["settings"];
        let bytes = serde_json::to_vec(submit).unwrap();
        let (s, tile, prio) = crate::http::jobs::parse_settings(Some(&bytes)).expect("submit example");
        assert_eq!((s.width, tile, prio), (Some(256), 32, 0));
        let pr = &spec["paths"]["/v1/jobs/{id}/priority"]["post"]["requestBody"]["content"]["application/json"]["example"];
        assert_eq!(crate::http::ops::parse_priority(pr.to_string().as_bytes()).unwrap(), 10);
        // The status example's settings are real RenderSettings.
        let st = job_status_example();
        let rs: hemifarm_render::RenderSettings = serde_json::from_value(st["settings"].clone()).unwrap();
        assert!(rs.validate().is_ok());
    }

    #[test]
    fn the_validator_catches_what_it_should() {
        let spec = spec();
        let mut bad = job_status_example();
        bad["state"] = json!("exploded");
        bad["tiles"].as_object_mut().unwrap().remove("done");
        bad["surprise"] = json!(1);
        bad["progress"] = json!(1.5);
        let mut errors = Vec::new();
        validate(&spec, &r("JobStatus"), &bad, "$", &mut errors);
        assert_eq!(errors.len(), 4, "{errors:#?}");
    }
}
