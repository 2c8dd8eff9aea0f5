//! The HTTP API (axum): submit, watch, fetch and manage jobs; list workers.
//!
//! Every error is `{"error": {"code", "message"}}` with a 4xx/5xx status. Bad input is
//! refused here, at submission, so no worker ever sees it (ARCHITECTURE.md invariant 4).

use crate::farm::{Farm, NewJob, token_matches};
use crate::job::JobState;
use crate::limits;
use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Multipart, Path, Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{Value, json};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use hemifarm_render::{LoadOptions, RenderSettings, Scene};

#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    code: &'static str,
    message: String,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError { status, code, message: message.into() }
    }

    fn bad_request(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "bad_request", message)
    }

    fn invalid_settings(message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_settings", message)
    }

    fn not_found(id: &str) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not_found", format!("no job {id:?}"))
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = json!({"error": {"code": self.code, "message": self.message}});
        let mut resp = (self.status, Json(body)).into_response();
        // These answer before the request body was read; the server then drops the
        // connection, so tell the client not to reuse it for its next request.
        if matches!(self.status, StatusCode::UNAUTHORIZED | StatusCode::PAYLOAD_TOO_LARGE | StatusCode::BAD_REQUEST) {
            resp.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
        }
        resp
    }
}

type ApiResult<T> = Result<T, ApiError>;

pub fn router(farm: Arc<Farm>) -> Router {
    // Slack above the scene limit for the settings part and multipart framing.
    let body_limit = farm.limits.max_upload_bytes.saturating_add(1 << 20);
    let api = Router::new()
        .route("/v1/jobs", post(submit).get(list_jobs))
        .route("/v1/jobs/{id}", get(job).delete(delete_job))
        .route("/v1/jobs/{id}/events", get(events))
        .route("/v1/jobs/{id}/result", get(result))
        .route("/v1/jobs/{id}/preview.png", get(preview))
        .route("/v1/jobs/{id}/cancel", post(cancel))
        .route("/v1/workers", get(workers))
        .merge(crate::http::ops::api_routes())
        .layer(DefaultBodyLimit::max(body_limit))
        .route_layer(middleware::from_fn_with_state(farm.clone(), require_token));
    Router::new()
        .route("/healthz", get(healthz))
        .merge(crate::http::ops::public_routes())
        .merge(api)
        .fallback(|| async { ApiError::new(StatusCode::NOT_FOUND, "not_found", "no such route") })
        .layer(middleware::from_fn_with_state(farm.metrics.clone(), crate::metrics::track))
        .with_state(farm)
}

/// With a farm token, every route but `/healthz` needs `Authorization: Bearer <token>`.
async fn require_token(State(farm): State<Arc<Farm>>, req: Request, next: Next) -> Response {
    if let Some(t) = &farm.token {
        let given = req.headers().get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "));
        match given {
            Some(g) if token_matches(t, g) => {}
            Some(_) => {
                return ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", "wrong token").into_response();
            }
            None => {
                return ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", "this farm needs 'Authorization: Bearer <token>'")
                    .into_response();
            }
        }
    }
    next.run(req).await
}

async fn healthz() -> Json<Value> {
    Json(json!({"status": "ok", "version": env!("CARGO_PKG_VERSION")}))
}

fn multipart_error(e: axum::extract::multipart::MultipartError, limit: usize) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            format!("the upload exceeds this farm's limit of {limit} bytes (--max-upload-mb)"),
        )
    } else {
        ApiError::bad_request(format!("cannot read the multipart body: {}", e.body_text()))
    }
}

/// The `settings` part: render settings plus the job's own `tile_size` and `priority`.
pub fn parse_settings(bytes: Option<&[u8]>) -> ApiResult<(RenderSettings, u32, i64)> {
    let mut v: Value = match bytes {
        None => json!({}),
        Some(b) if b.iter().all(|c| c.is_ascii_whitespace()) => json!({}),
        Some(b) => serde_json::from_slice(b).map_err(|e| ApiError::invalid_settings(format!("settings is not valid JSON: {e}")))?,
    };
    let Some(obj) = v.as_object_mut() else {
        return Err(ApiError::invalid_settings("settings must be a JSON object"));
    };
    let tile_size = match obj.remove("tile_size") {
        None | Some(Value::Null) => limits::DEFAULT_TILE_SIZE,
        Some(t) => t.as_u64().filter(|&t| limits::tile_size_ok(t)).ok_or_else(|| {
            ApiError::invalid_settings(format!("tile_size {t} must be an integer in {}..={}", limits::MIN_TILE_SIZE, limits::MAX_TILE_SIZE))
        })? as u32,
    };
    let priority = match obj.remove("priority") {
        None | Some(Value::Null) => 0,
        Some(p) => p
            .as_i64()
            .filter(|&p| limits::priority_ok(p))
            .ok_or_else(|| {
                ApiError::invalid_settings(format!("priority {p} must be an integer in {}..={}", limits::MIN_PRIORITY, limits::MAX_PRIORITY))
            })?,
    };
    let settings: RenderSettings = serde_json::from_value(v).map_err(|e| ApiError::invalid_settings(format!("settings: {e}")))?;
    settings.validate().map_err(|e| ApiError::invalid_settings(format!("settings: {e}")))?;
    Ok((settings, tile_size, priority))
}

async fn submit(State(farm): State<Arc<Farm>>, mut form: Multipart) -> ApiResult<(StatusCode, Json<Value>)> {
    let limit = farm.limits.max_upload_bytes;
    let mut scene: Option<Vec<u8>> = None;
    let mut settings: Option<Vec<u8>> = None;
    while let Some(field) = form.next_field().await.map_err(|e| multipart_error(e, limit))? {
        let name = field.name().unwrap_or("").to_string();
        let bytes = field.bytes().await.map_err(|e| multipart_error(e, limit))?;
        match name.as_str() {
            "scene" => scene = Some(bytes.to_vec()),
            "settings" => settings = Some(bytes.to_vec()),
            other => {
                return Err(ApiError::bad_request(format!(
                    "unknown part {other:?}: the parts are 'scene' (.gltf or .glb) and 'settings' (JSON)"
                )));
            }
        }
    }
    let Some(scene_bytes) = scene else {
        return Err(ApiError::bad_request("the 'scene' part (a .gltf or .glb file) is missing"));
    };
    if scene_bytes.len() > limit {
        return Err(ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_large",
            format!("the scene is {} bytes; this farm's limit is {limit} (--max-upload-mb)", scene_bytes.len()),
        ));
    }
    let (settings, tile_size, priority) = parse_settings(settings.as_deref())?;
    if settings.spp() > farm.limits.max_spp {
        return Err(ApiError::invalid_settings(format!(
            "spp {} exceeds this farm's limit of {} (--max-spp)",
            settings.spp(),
            farm.limits.max_spp
        )));
    }

    // Validate the scene the way a worker will load it: no base dir, so buffers must be
    // embedded; then store it by content hash.
    let opts = LoadOptions { camera: settings.camera.map(|c| c as usize), max_triangles: farm.limits.max_triangles };
    let store = farm.store.clone();
    let checked = tokio::task::spawn_blocking(move || {
        let scene = Scene::from_gltf_slice(&scene_bytes, None, &opts)?;
        Ok::<_, hemifarm_render::SceneError>((scene, scene_bytes))
    })
    .await
    .map_err(|_| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_scene", "the scene loader failed on this file"))?;
    let (scene, scene_bytes) =
        checked.map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "invalid_scene", format!("scene: {e}")))?;
    let (width, height) = settings.resolve_size(&scene);
    let pixels = width as u64 * height as u64;
    if pixels > farm.limits.max_pixels {
        return Err(ApiError::invalid_settings(format!(
            "{width}x{height} = {pixels} pixels exceeds this farm's limit of {} (--max-pixels)",
            farm.limits.max_pixels
        )));
    }
    let hash = tokio::task::spawn_blocking(move || store.put_scene(&scene_bytes))
        .await
        .map_err(|_| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", "scene store panicked"))?
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "storage", format!("cannot store the scene: {e}")))?;

    let id = farm
        .create_job(NewJob {
            scene_hash: hash,
            triangles: scene.triangle_count as u64,
            warnings: scene.warnings.clone(),
            settings,
            tile_size,
            priority,
            width,
            height,
        })
        .await
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "storage", e.to_string()))?;
    let status = farm.sched.job_status(&id).map(|s| json!(s)).unwrap_or(json!({"id": id}));
    Ok((StatusCode::CREATED, Json(status)))
}

async fn list_jobs(State(farm): State<Arc<Farm>>) -> Json<Value> {
    Json(json!({"jobs": farm.sched.list_jobs()}))
}

async fn job(State(farm): State<Arc<Farm>>, Path(id): Path<String>) -> ApiResult<Json<crate::job::JobStatus>> {
    farm.sched.job_status(&id).map(Json).ok_or_else(|| ApiError::not_found(&id))
}

/// Server-Sent Events: the job's status whenever it changes (`progress`), then one final
/// event named after the terminal state (`done`, `failed`, `canceled`), then the stream ends.
async fn events(
    State(farm): State<Arc<Farm>>,
    Path(id): Path<String>,
) -> ApiResult<Sse<impl futures::Stream<Item = Result<Event, Infallible>>>> {
    if farm.sched.job_status(&id).is_none() {
        return Err(ApiError::not_found(&id));
    }
    let stream = futures::stream::unfold((farm, id, None::<String>, false), |(farm, id, last, finished)| async move {
        if finished {
            return None;
        }
        loop {
            let Some(status) = farm.sched.job_status(&id) else {
                let ev = Event::default().event("deleted").data(json!({"id": id}).to_string());
                return Some((Ok(ev), (farm, id, last, true)));
            };
            let state = status.state.name().to_string();
            let terminal = status.state.is_terminal();
            let text = json!(status).to_string();
            if last.as_deref() != Some(text.as_str()) {
                let name = if terminal { state } else { "progress".into() };
                let ev = Event::default().event(name).data(text.clone());
                return Some((Ok(ev), (farm, id, Some(text), terminal)));
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

async fn result(State(farm): State<Arc<Farm>>, Path(id): Path<String>) -> ApiResult<Response> {
    let status = farm.sched.job_status(&id).ok_or_else(|| ApiError::not_found(&id))?;
    if status.state != JobState::Done {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "not_done",
            format!(
                "job {id} is {} ({:.0}% of tiles done); its result exists once it is done",
                status.state,
                status.progress * 100.0
            ),
        ));
    }
    let path = farm.store.result_path(&id);
    let file = tokio::fs::File::open(&path)
        .await
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "storage", format!("cannot read the result: {e}")))?;
    let len = file.metadata().await.map(|m| m.len()).unwrap_or(0);
    let body = Body::from_stream(tokio_util_stream(file));
    Ok((
        [
            (header::CONTENT_TYPE, "image/x-exr".to_string()),
            (header::CONTENT_LENGTH, len.to_string()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{id}.exr\"")),
        ],
        body,
    )
        .into_response())
}

/// A file as a stream of chunks, so a large EXR is not read into memory at once.
fn tokio_util_stream(file: tokio::fs::File) -> impl futures::Stream<Item = std::io::Result<Vec<u8>>> {
    use tokio::io::AsyncReadExt;
    futures::stream::unfold(Some(file), |file| async move {
        let mut file = file?;
        let mut buf = vec![0u8; 1 << 20];
        match file.read(&mut buf).await {
            Ok(0) => None,
            Ok(n) => {
                buf.truncate(n);
                Some((Ok(buf), Some(file)))
            }
            Err(e) => Some((Err(e), None)),
        }
    })
}

/// The frame so far, tone-mapped: finished tiles in place, the rest black.
async fn preview(State(farm): State<Arc<Farm>>, Path(id): Path<String>) -> ApiResult<Response> {
    let input = farm.sched.stitch_input(&id).ok_or_else(|| ApiError::not_found(&id))?;
    let png = tokio::task::spawn_blocking(move || crate::stitch::assemble(&input).map_err(|e| e.to_string()).and_then(|f| f.preview_png().map_err(|e| e.to_string())))
        .await
        .map_err(|_| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", "preview panicked"))?
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "preview", e))?;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}

async fn cancel(State(farm): State<Arc<Farm>>, Path(id): Path<String>) -> ApiResult<Json<crate::job::JobStatus>> {
    use crate::scheduler::SchedulerError;
    match farm.sched.cancel(&id) {
        Err(SchedulerError::NotFound(_)) => Err(ApiError::not_found(&id)),
        Ok(status) => Ok(Json(status)),
        Err(e @ SchedulerError::AlreadyFinished { .. }) => Err(ApiError::new(StatusCode::CONFLICT, "already_finished", e.to_string())),
    }
}

async fn delete_job(State(farm): State<Arc<Farm>>, Path(id): Path<String>) -> ApiResult<StatusCode> {
    if farm.sched.delete(&id) { Ok(StatusCode::NO_CONTENT) } else { Err(ApiError::not_found(&id)) }
}

async fn workers(State(farm): State<Arc<Farm>>) -> Json<Value> {
    Json(json!({"workers": farm.sched.workers()}))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_take_job_fields_and_refuse_unknown_ones() {
        let (s, t, p) = parse_settings(Some(br#"{"width":64,"spp":2,"tile_size":16,"priority":5}"#)).unwrap();
        assert_eq!((s.width, s.spp(), t, p), (Some(64), 2, 16, 5));
        let e = parse_settings(Some(br#"{"sppp":2}"#)).unwrap_err();
        assert_eq!(e.status, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(e.message.contains("sppp"), "{}", e.message);
        assert!(parse_settings(Some(br#"{"tile_size":0}"#)).is_err());
        assert!(parse_settings(Some(b"[1]")).is_err());
        assert!(parse_settings(Some(b"{")).is_err());
        assert!(parse_settings(Some(br#"{"spp":0}"#)).is_err());
        let (d, t, p) = parse_settings(None).unwrap();
        assert_eq!((d, t, p), (RenderSettings::default(), 32, 0));
    }
}
