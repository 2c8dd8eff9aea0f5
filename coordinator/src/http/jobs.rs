//! The job routes: submit, watch, fetch and manage jobs; list workers; `/healthz`.
//!
//! Bad input is refused here, at submission, so no worker ever sees it.

use crate::farm::{Farm, NewJob};
use crate::http::JobId;
use crate::http::error::{ApiError, ApiResult, RequestError};
use crate::http::types::{
    Binary, DEFAULT_TILE_SIZE, ErrorBody, Health, HealthStatus, JobList, JobStatus, PRIORITY_RANGE, SubmitForm, TILE_SIZE_RANGE, WorkerList,
};
use axum::Json;
use axum::body::Body;
use axum::extract::multipart::MultipartRejection;
use axum::extract::{Multipart, State};
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use hemifarm_render::{LoadOptions, RenderSettings, Scene};
use serde_json::{Value, json};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Routes behind the token check.
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new()
        .routes(routes!(submit, list_jobs))
        .routes(routes!(job, delete_job))
        .routes(routes!(events))
        .routes(routes!(result))
        .routes(routes!(cancel))
        .routes(routes!(workers))
}

/// Routes anyone may fetch.
pub fn public_routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().routes(routes!(healthz))
}

/// A job's status now, typed.
pub(crate) fn status(farm: &Farm, id: &str) -> ApiResult<JobStatus> {
    Ok(farm.sched.job_status(id).ok_or_else(|| RequestError::JobNotFound(id.to_string()))?)
}

/// Liveness; never needs the token.
#[utoipa::path(get, path = "/healthz", operation_id = "healthz", tag = "jobs", security(()),
    responses((status = 200, description = "Up.", body = Health)))]
async fn healthz() -> Json<Health> {
    Json(Health { status: HealthStatus::Ok, version: env!("CARGO_PKG_VERSION").to_string() })
}

/// The `settings` part: render settings plus the job's own `tile_size` and `priority`.
pub fn parse_settings(bytes: Option<&[u8]>) -> ApiResult<(RenderSettings, u32, i64)> {
    let invalid = |m: String| ApiError::from(RequestError::InvalidSettings(m));
    let mut v: Value = match bytes {
        None => json!({}),
        Some(b) if b.iter().all(|c| c.is_ascii_whitespace()) => json!({}),
        Some(b) => serde_json::from_slice(b).map_err(|e| invalid(format!("settings is not valid JSON: {e}")))?,
    };
    let Some(obj) = v.as_object_mut() else {
        return Err(invalid("settings must be a JSON object".into()));
    };
    let tile_size = match obj.remove("tile_size") {
        None | Some(Value::Null) => DEFAULT_TILE_SIZE,
        Some(t) => t
            .as_u64()
            .and_then(|t| u32::try_from(t).ok())
            .filter(|t| TILE_SIZE_RANGE.contains(t))
            .ok_or_else(|| invalid(format!("tile_size {t} must be an integer in {TILE_SIZE_RANGE:?}")))?,
    };
    let priority = match obj.remove("priority") {
        None | Some(Value::Null) => 0,
        Some(p) => p
            .as_i64()
            .filter(|p| PRIORITY_RANGE.contains(p))
            .ok_or_else(|| invalid(format!("priority {p} must be an integer in {PRIORITY_RANGE:?}")))?,
    };
    let settings: RenderSettings = serde_json::from_value(v).map_err(|e| invalid(format!("settings: {e}")))?;
    settings.validate().map_err(|e| invalid(format!("settings: {e}")))?;
    if let Some(name) = farm_unsupported(&settings) {
        return Err(invalid(format!("settings: {name} is not rendered by the farm yet (only by `hemifarm render`); submit without it")));
    }
    if let Some(refusal) = crate::denoise::check_available(&settings) {
        return Err(invalid(refusal));
    }
    Ok((settings, tile_size, priority))
}

/// Settings the renderer has but the farm does not schedule yet: refused at submission rather
/// than rendered as something else (a frame would render the rest pose, passes one pass).
fn farm_unsupported(s: &RenderSettings) -> Option<&'static str> {
    if s.passes.is_some_and(|p| p > 1) {
        Some("passes")
    } else if s.target_error.is_some() {
        Some("target_error")
    } else if s.time_limit.is_some() {
        Some("time_limit")
    } else if s.frame.is_some() {
        Some("frame")
    } else {
        None
    }
}

/// Submit a scene with settings.
#[utoipa::path(post, path = "/v1/jobs", operation_id = "submitJob", tag = "jobs",
    request_body(content = SubmitForm, content_type = "multipart/form-data",
        description = "Parts: `scene` (the file) and optionally `settings` (JSON, a SubmitSettings)."),
    responses(
        (status = 201, description = "Accepted and queued: the job's status.", body = JobStatus),
        (status = 400, description = "Malformed multipart body, unknown part, or no scene.", body = ErrorBody),
        (status = 401, description = "The farm has a token and the request lacks it or has a wrong one.", body = ErrorBody),
        (status = 413, description = "The upload exceeds --max-upload-mb.", body = ErrorBody),
        (status = 422, description = "Bad settings (unknown field, out of range, over a limit) or a scene that does not load.", body = ErrorBody),
    ))]
async fn submit(State(farm): State<Arc<Farm>>, form: Result<Multipart, MultipartRejection>) -> ApiResult<(StatusCode, Json<JobStatus>)> {
    let mut form = form?;
    let limit = farm.limits.max_upload_bytes;
    let mut scene: Option<Vec<u8>> = None;
    let mut settings: Option<Vec<u8>> = None;
    while let Some(field) = form.next_field().await.map_err(|e| ApiError::multipart(e, limit))? {
        let name = field.name().unwrap_or("").to_string();
        let bytes = field.bytes().await.map_err(|e| ApiError::multipart(e, limit))?;
        match name.as_str() {
            "scene" => scene = Some(bytes.to_vec()),
            "settings" => settings = Some(bytes.to_vec()),
            other => {
                return Err(RequestError::BadRequest(format!(
                    "unknown part {other:?}: the parts are 'scene' (.gltf or .glb) and 'settings' (JSON)"
                ))
                .into());
            }
        }
    }
    let Some(scene_bytes) = scene else {
        return Err(RequestError::BadRequest("the 'scene' part (a .gltf or .glb file) is missing".into()).into());
    };
    if scene_bytes.len() > limit {
        return Err(RequestError::TooLarge(format!(
            "the scene is {} bytes; this farm's limit is {limit} (--max-upload-mb)",
            scene_bytes.len()
        ))
        .into());
    }
    let (settings, tile_size, priority) = parse_settings(settings.as_deref())?;
    if settings.spp() > farm.limits.max_spp {
        return Err(RequestError::InvalidSettings(format!(
            "spp {} exceeds this farm's limit of {} (--max-spp)",
            settings.spp(),
            farm.limits.max_spp
        ))
        .into());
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
    .map_err(|_| RequestError::InvalidScene("the scene loader failed on this file".into()))?;
    let (scene, scene_bytes) = checked.map_err(|e| RequestError::InvalidScene(e.to_string()))?;
    let (width, height) = settings.resolve_size(&scene);
    let pixels = width as u64 * height as u64;
    if pixels > farm.limits.max_pixels {
        return Err(RequestError::InvalidSettings(format!(
            "{width}x{height} = {pixels} pixels exceeds this farm's limit of {} (--max-pixels)",
            farm.limits.max_pixels
        ))
        .into());
    }
    let hash = tokio::task::spawn_blocking(move || store.put_scene(&scene_bytes))
        .await
        .map_err(|_| RequestError::Internal("scene store panicked".into()))?
        .map_err(|e| RequestError::Storage(format!("cannot store the scene: {e}")))?;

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
        .map_err(|e| RequestError::Storage(e.to_string()))?;
    Ok((StatusCode::CREATED, Json(status(&farm, &id)?)))
}

/// Every job, newest first.
#[utoipa::path(get, path = "/v1/jobs", operation_id = "listJobs", tag = "jobs",
    responses(
        (status = 200, description = "The jobs.", body = JobList),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
    ))]
async fn list_jobs(State(farm): State<Arc<Farm>>) -> ApiResult<Json<JobList>> {
    let jobs = farm.sched.list_jobs();
    Ok(Json(JobList { jobs }))
}

/// A job's status.
#[utoipa::path(get, path = "/v1/jobs/{id}", operation_id = "getJob", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 200, description = "The status.", body = JobStatus),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
    ))]
async fn job(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<Json<JobStatus>> {
    Ok(Json(status(&farm, &id)?))
}

/// Server-Sent Events: `progress` (a JobStatus) on every change, then one event named after
/// the terminal state (`done`, `failed`, `canceled`; or `deleted`, a DeletedEvent), then the
/// stream ends.
#[utoipa::path(get, path = "/v1/jobs/{id}/events", operation_id = "jobEvents", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 200, description = "An event stream whose data are JobStatus documents.", content_type = "text/event-stream", body = String),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
    ))]
async fn events(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<Sse<impl futures::Stream<Item = Result<Event, Infallible>>>> {
    status(&farm, &id)?;
    let stream = futures::stream::unfold((farm, id, None::<String>, false), |(farm, id, last, finished)| async move {
        if finished {
            return None;
        }
        loop {
            let st = match status(&farm, &id) {
                Ok(st) => st,
                Err(e) if e.status == StatusCode::NOT_FOUND => {
                    let ev = Event::default().event("deleted").data(json!({"id": id}).to_string());
                    return Some((Ok(ev), (farm, id, last, true)));
                }
                Err(e) => {
                    tracing::error!(job = %id, "{}", e.message);
                    return None;
                }
            };
            let terminal = st.state.is_terminal();
            let text = serde_json::to_string(&st).unwrap_or_default();
            if last.as_deref() != Some(text.as_str()) {
                let name = if terminal { st.state.name() } else { "progress" };
                let ev = Event::default().event(name).data(text.clone());
                return Some((Ok(ev), (farm, id, Some(text), terminal)));
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// The finished frame: a linear EXR with the same channels `hemifarm render` writes.
#[utoipa::path(get, path = "/v1/jobs/{id}/result", operation_id = "getResult", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 200, description = "The EXR.", content_type = "image/x-exr", body = Binary),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
        (status = 409, description = "The job is not done yet.", body = ErrorBody),
    ))]
async fn result(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<Response> {
    let st = status(&farm, &id)?;
    if st.state != crate::job::JobState::Done {
        return Err(RequestError::NotDone { id, state: st.state.name().to_string(), progress: st.progress }.into());
    }
    let path = farm.store.result_path(&id);
    let file = tokio::fs::File::open(&path).await.map_err(|e| RequestError::Storage(format!("cannot read the result: {e}")))?;
    let len = file.metadata().await.map(|m| m.len()).unwrap_or(0);
    let body = Body::from_stream(file_chunks(file));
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
fn file_chunks(file: tokio::fs::File) -> impl futures::Stream<Item = std::io::Result<Vec<u8>>> {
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

/// Cancel an unfinished job; its leased tiles are canceled on their workers.
#[utoipa::path(post, path = "/v1/jobs/{id}/cancel", operation_id = "cancelJob", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 200, description = "Canceled: the job's status.", body = JobStatus),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
        (status = 409, description = "Already finished.", body = ErrorBody),
    ))]
async fn cancel(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<Json<JobStatus>> {
    Ok(Json(farm.sched.cancel(&id).map_err(RequestError::from)?))
}

/// Cancel (if running) and forget a job and its files.
#[utoipa::path(delete, path = "/v1/jobs/{id}", operation_id = "deleteJob", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 204, description = "Deleted."),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
    ))]
async fn delete_job(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<StatusCode> {
    if farm.sched.delete(&id) { Ok(StatusCode::NO_CONTENT) } else { Err(RequestError::JobNotFound(id).into()) }
}

/// Connected worker sessions.
#[utoipa::path(get, path = "/v1/workers", operation_id = "listWorkers", tag = "jobs",
    responses(
        (status = 200, description = "The workers.", body = WorkerList),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
    ))]
async fn workers(State(farm): State<Arc<Farm>>) -> ApiResult<Json<WorkerList>> {
    let workers = farm.sched.workers();
    Ok(Json(WorkerList { workers }))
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
        assert!(parse_settings(Some(br#"{"tile_size":4294967312}"#)).is_err());
        assert!(parse_settings(Some(br#"{"priority":1001}"#)).is_err());
        assert!(parse_settings(Some(b"[1]")).is_err());
        assert!(parse_settings(Some(b"{")).is_err());
        assert!(parse_settings(Some(br#"{"spp":0}"#)).is_err());
        let (d, t, p) = parse_settings(None).unwrap();
        assert_eq!((d, t, p), (RenderSettings::default(), 32, 0));
    }
}
