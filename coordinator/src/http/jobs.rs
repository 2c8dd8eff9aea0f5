//! The job routes: submit, watch, fetch and manage jobs; list workers; `/healthz`.
//!
//! Bad input is refused here, at submission, so no worker ever sees it.

use crate::farm::{Farm, NewJob};
use crate::http::JobId;
use crate::http::error::{ApiError, ApiResult, RequestError};
use crate::http::types::{
    Binary, DEFAULT_TILE_SIZE, ErrorBody, Health, HealthStatus, JobList, JobState, JobStatus, PRIORITY_RANGE, SubmitForm, TILE_SIZE_RANGE,
    WorkerList,
};
use axum::Json;
use axum::body::Body;
use axum::extract::multipart::MultipartRejection;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Multipart, Query, State};
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use hemifarm_render::frames::FrameList;
use hemifarm_render::{FrameTime, LoadOptions, RenderSettings, Scene};
use serde::Deserialize;
use serde_json::{Value, json};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

// The frame routes: a child of the job routes (they share its file streaming).
mod frames;

/// Routes behind the token check.
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new()
        .routes(routes!(submit, list_jobs))
        .routes(routes!(job, delete_job))
        .routes(routes!(events))
        .routes(routes!(result))
        .routes(routes!(cancel))
        .routes(routes!(workers))
        .merge(frames::routes())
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
    let p = parse_submit_settings(bytes)?;
    Ok((p.settings, p.tile_size, p.priority))
}

/// A submission's `settings` part, split into what the renderer and the job take.
#[derive(Debug)]
pub struct SubmitParts {
    pub settings: RenderSettings,
    pub tile_size: u32,
    pub priority: i64,
    /// `frames` when it lists more than one frame (one frame becomes the settings' `frame`).
    pub frames: Option<FrameList>,
}

/// [`parse_settings`] plus the job's `frames` ("1-48", "1-48:2", "1,5,9"; `frame` N is one).
pub fn parse_submit_settings(bytes: Option<&[u8]>) -> ApiResult<SubmitParts> {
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
    let frames = match obj.remove("frames") {
        None | Some(Value::Null) => None,
        Some(Value::String(f)) => Some(FrameList::parse(&f).map_err(|e| invalid(format!("settings: frames: {e}")))?),
        Some(Value::Number(n)) => Some(FrameList::parse(&n.to_string()).map_err(|e| invalid(format!("settings: frames: {e}")))?),
        Some(other) => return Err(invalid(format!("settings: frames {other} must be a string such as \"1-48\", \"1-48:2\" or \"1,5,9\""))),
    };
    let mut settings: RenderSettings =
        serde_json::from_value(v.clone()).map_err(|e| invalid(format!("settings: {}", name_the_field(&v, e))))?;
    settings.validate().map_err(|e| invalid(format!("settings: {e}")))?;
    if let Some(refusal) = crate::denoise::check_available(&settings) {
        return Err(invalid(refusal));
    }
    let frames = match frames {
        Some(_) if settings.frame.is_some() => {
            return Err(invalid("settings: frames and frame both given; give frames (a list) or frame (one frame)".into()));
        }
        // One frame is a job of one frame, exactly as `frame` N.
        Some(list) if list.len() == 1 => {
            settings.frame = Some(list.frames()[0]);
            None
        }
        other => other,
    };
    Ok(SubmitParts { settings, tile_size, priority, frames })
}

/// A settings object's deserialisation error, prefixed with the field it is about: serde's
/// type errors ("invalid type: string \"NaN\", expected f64") do not say, so each field is
/// tried alone and the first one that fails by itself is named.
fn name_the_field(v: &Value, e: serde_json::Error) -> String {
    let Some(obj) = v.as_object() else {
        return e.to_string();
    };
    for (k, x) in obj {
        let alone = Value::Object([(k.clone(), x.clone())].into_iter().collect());
        if let Err(e) = serde_json::from_value::<RenderSettings>(alone) {
            return if e.to_string().contains(&format!("`{k}`")) { e.to_string() } else { format!("{k}: {e}") };
        }
    }
    e.to_string()
}

/// Submit a scene with settings.
#[utoipa::path(post, path = "/v1/jobs", operation_id = "submitJob", tag = "jobs",
    request_body(content = SubmitForm, content_type = "multipart/form-data",
        description = "Parts: `scene` (the file) and optionally `settings` (JSON, a SubmitSettings)."),
    responses(
        (status = 201, description = "Accepted and queued: the job's status.", body = JobStatus),
        (status = 400, description = "Malformed multipart body, unknown part, or no scene.", body = ErrorBody),
        (status = 401, description = "The farm has a token and the request lacks it or has a wrong one.", body = ErrorBody),
        (status = 403, description = "A viewer token: submitting needs a submitter or admin token.", body = ErrorBody),
        (status = 413, description = "The upload exceeds --max-upload-mb.", body = ErrorBody),
        (status = 422, description = "Bad settings (unknown field, out of range, over a limit) or a scene that does not load.", body = ErrorBody),
        (status = 507, description = "The data dir is full: the job could not be stored.", body = ErrorBody),
    ))]
async fn submit(
    State(farm): State<Arc<Farm>>,
    caller: Option<axum::Extension<crate::access::Caller>>,
    form: Result<Multipart, MultipartRejection>,
) -> ApiResult<(StatusCode, Json<JobStatus>)> {
    let limit = farm.limits.max_upload_bytes;
    // The scene streams to a temporary file while it is hashed (http/upload.rs).
    let upload = crate::http::upload::read_form(form?, &farm.store.upload_dir(), limit).await?;
    let settings = upload.settings;
    let Some(staged) = upload.scene else {
        return Err(RequestError::BadRequest("the 'scene' part (a .gltf or .glb file) is missing".into()).into());
    };
    let SubmitParts { settings, tile_size, priority, frames } = parse_submit_settings(settings.as_deref())?;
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
    // The rest pose, with the settings' fps: it knows the animation's extent, and a frame past
    // the end is refused below naming `frames`/`frame` rather than failing to load.
    let at = FrameTime { frame: None, fps: settings.fps };
    let checked = tokio::task::spawn_blocking(move || {
        let bytes = std::fs::read(staged.file.path()).map_err(|e| RequestError::Storage(format!("cannot read the staged upload: {e}")))?;
        let scene = Scene::from_gltf_slice_frame(&bytes, None, &opts, at).map_err(|e| RequestError::InvalidScene(e.to_string()))?;
        Ok::<_, RequestError>((scene, staged))
    })
    .await
    .map_err(|_| RequestError::InvalidScene("the scene loader failed on this file".into()))?;
    let (scene, staged) = checked?;
    match (&frames, settings.frame) {
        (Some(list), _) => {
            list.check_animation(scene.animation.as_ref()).map_err(|e| RequestError::InvalidSettings(format!("settings: frames: {e}")))?
        }
        (None, Some(f)) => FrameList::single(f)
            .check_animation(scene.animation.as_ref())
            .map_err(|e| RequestError::InvalidSettings(format!("settings: frame: {e}")))?,
        (None, None) => {}
    }
    let (width, height) = settings.resolve_size(&scene);
    let pixels = width as u64 * height as u64;
    if pixels > farm.limits.max_pixels {
        return Err(RequestError::InvalidSettings(format!(
            "{width}x{height} = {pixels} pixels exceeds this farm's limit of {} (--max-pixels)",
            farm.limits.max_pixels
        ))
        .into());
    }
    let hash = staged.hash.clone();
    tokio::task::spawn_blocking(move || store.put_scene_file(staged.file, &staged.hash))
        .await
        .map_err(|_| RequestError::Internal("scene store panicked".into()))?
        .map_err(|e| RequestError::storage("cannot store the scene", &e))?;

    // The job belongs to the token that submitted it (http/policy.rs gives the caller).
    let owner = caller.and_then(|c| c.0.name);
    let id = farm
        .create_owned_job(NewJob {
            scene_hash: hash,
            triangles: scene.triangle_count as u64,
            warnings: scene.warnings.clone(),
            settings,
            tile_size,
            priority,
            width,
            height,
            frames: frames.map(|f| f.frames().to_vec()),
        }, owner)
        .await
        .map_err(|e| match e {
            crate::farm::FarmError::Store(e) => RequestError::storage("cannot store the job", &e),
            e => RequestError::Storage(e.to_string()),
        })?;
    Ok((StatusCode::CREATED, Json(status(&farm, &id)?)))
}

/// Which jobs `GET /v1/jobs` lists: a state filter and a page (a farm keeps every job it has
/// not deleted, so a client that polls wants a page, not the whole history).
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Only jobs in this state (`queued`, `running`, `done`, `failed`, `canceled`).
    #[param(value_type = Option<JobState>)]
    pub state: Option<JobState>,
    /// At most this many jobs (1 to 10000; default all).
    pub limit: Option<usize>,
    /// Skip this many of the matching jobs first (default 0).
    #[serde(default)]
    pub offset: usize,
}

/// The largest page `GET /v1/jobs?limit=` serves.
const MAX_LIST_LIMIT: usize = 10_000;

/// The jobs, newest first: all of them, or a page of those in one state.
#[utoipa::path(get, path = "/v1/jobs", operation_id = "listJobs", tag = "jobs",
    params(ListQuery),
    responses(
        (status = 200, description = "The jobs; `total` counts every job matching `state`.", body = JobList),
        (status = 400, description = "An unknown query parameter, state or a limit out of range.", body = ErrorBody),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
    ))]
async fn list_jobs(State(farm): State<Arc<Farm>>, query: Result<Query<ListQuery>, QueryRejection>) -> ApiResult<Json<JobList>> {
    let Query(q) = query.map_err(|e| {
        RequestError::BadRequest(format!(
            "{}; the parameters are state (queued, running, done, failed, canceled), limit and offset",
            e.body_text()
        ))
    })?;
    if q.limit.is_some_and(|l| l == 0 || l > MAX_LIST_LIMIT) {
        return Err(RequestError::BadRequest(format!("limit must be 1 to {MAX_LIST_LIMIT}")).into());
    }
    let mut jobs = farm.sched.list_jobs();
    if let Some(state) = q.state {
        jobs.retain(|j| j.state == state);
    }
    let total = jobs.len();
    let jobs = jobs.into_iter().skip(q.offset).take(q.limit.unwrap_or(usize::MAX)).collect();
    Ok(Json(JobList { jobs, total }))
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

/// Never a 200 with bad bytes: a stored result (or frame) of job `id` that fails its checksum
/// is refused with a 500 naming the problem, and the job runs again to stitch it anew.
async fn verify_stored(farm: &Farm, id: &str, path: &std::path::Path) -> ApiResult<()> {
    let checked = path.to_path_buf();
    let verdict = tokio::task::spawn_blocking(move || crate::store::verify_result(&checked))
        .await
        .map_err(|_| RequestError::Internal("result verification panicked".into()))?;
    verdict.map_err(|why| {
        farm.sched.result_damaged(id, &why);
        RequestError::Storage(format!(
            "the stored result of job {id} is damaged ({why}); the job is running again to stitch it anew from its tiles"
        ))
        .into()
    })
}

/// A stored EXR streamed as a download named `name` (its checksum already checked).
async fn exr_download(path: &std::path::Path, name: &str) -> ApiResult<Response> {
    let file = tokio::fs::File::open(path).await.map_err(|e| RequestError::Storage(format!("cannot read {}: {e}", path.display())))?;
    let len = file.metadata().await.map(|m| m.len()).unwrap_or(0);
    Ok((
        [
            (header::CONTENT_TYPE, "image/x-exr".to_string()),
            (header::CONTENT_LENGTH, len.to_string()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{name}\"")),
        ],
        Body::from_stream(file_chunks(file)),
    )
        .into_response())
}

/// The finished frame: a linear EXR with the same channels `hemifarm render` writes. A job of
/// several frames answers with a tar of their EXRs, named `frame_####.exr`.
#[utoipa::path(get, path = "/v1/jobs/{id}/result", operation_id = "getResult", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 200, description = "The EXR (a tar of one EXR per frame, `frame_####.exr`, for a job of several frames).", content_type = "image/x-exr", body = Binary),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
        (status = 409, description = "The job is not done yet.", body = ErrorBody),
        (status = 500, description = "The stored result fails its checksum: the job runs again to stitch it anew.", body = ErrorBody),
    ))]
async fn result(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<Response> {
    let st = status(&farm, &id)?;
    if st.state != JobState::Done {
        return Err(RequestError::NotDone { id, state: st.state.name().to_string(), progress: st.progress }.into());
    }
    let outputs = farm.sched.frame_outputs(&id).ok_or_else(|| RequestError::JobNotFound(id.clone()))?;
    if outputs.len() > 1 {
        for (_, path) in &outputs {
            verify_stored(&farm, &id, path).await?;
        }
        return Ok(frames::tar_response(&id, outputs));
    }
    let path = farm.store.result_path(&id);
    verify_stored(&farm, &id, &path).await?;
    exr_download(&path, &format!("{id}.exr")).await
}

/// A file as a stream of chunks, so a large EXR is not read into memory at once.
pub(crate) fn file_chunks(file: tokio::fs::File) -> impl futures::Stream<Item = std::io::Result<Vec<u8>>> {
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
        (status = 403, description = "Not the job's owner (a submitter token) nor an admin.", body = ErrorBody),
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
        (status = 403, description = "Not the job's owner (a submitter token) nor an admin.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
        (status = 500, description = "The deletion could not be committed; the job is still there.", body = ErrorBody),
        (status = 507, description = "The data dir is full: the deletion could not be committed; the job is still there.", body = ErrorBody),
    ))]
async fn delete_job(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<StatusCode> {
    match farm.sched.delete(&id).await {
        Ok(true) => Ok(StatusCode::NO_CONTENT),
        Ok(false) => Err(RequestError::JobNotFound(id).into()),
        Err(e) => Err(RequestError::storage(&format!("cannot delete job {id}"), &e).into()),
    }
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
