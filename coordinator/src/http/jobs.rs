//! The job routes: submit, watch, fetch and manage jobs; list workers; `/healthz`.
//!
//! Bad input is refused here, at submission, so no worker ever sees it.

use crate::farm::{Farm, NewJob};
use crate::http::JobId;
use crate::http::error::{ApiResult, RequestError};
use crate::http::types::{Binary, ErrorBody, Health, HealthStatus, JobList, JobState, JobStatus, SubmitForm, WorkerList};
use crate::job::JobSpec;
use axum::Json;
use axum::body::Body;
use axum::extract::multipart::MultipartRejection;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Multipart, Query, State};
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use hemifarm_render::{FrameTime, LoadOptions, Scene, SceneError};
use serde::Deserialize;
use serde_json::json;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::{Duration, Instant};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

// The frame routes: a child of the job routes (they share its file streaming).
mod frames;
// `DELETE /v1/jobs`: finished jobs by age.
mod retention;

/// Routes behind the token check.
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new()
        .routes(routes!(submit, list_jobs, retention::delete_finished))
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
    let st = farm.sched.job_status(id).ok_or_else(|| RequestError::JobNotFound(id.to_string()))?;
    Ok(farm.with_webhooks(st))
}

/// Liveness; never needs the token.
#[utoipa::path(get, path = "/healthz", operation_id = "healthz", tag = "jobs", security(()),
    responses((status = 200, description = "Up.", body = Health)))]
async fn healthz() -> Json<Health> {
    Json(Health { status: HealthStatus::Ok, version: env!("CARGO_PKG_VERSION").to_string() })
}

/// A submission's `settings` part as a [`JobSpec`] (parsed once, there), refused with a 422
/// naming the field; a `denoise` job also needs OIDN on this coordinator.
pub fn parse_spec(bytes: Option<&[u8]>) -> ApiResult<JobSpec> {
    let spec = JobSpec::parse(bytes).map_err(RequestError::InvalidSettings)?;
    if let Some(refusal) = crate::denoise::check_available(&spec.render) {
        return Err(RequestError::InvalidSettings(refusal).into());
    }
    Ok(spec)
}

/// Submit a scene with settings.
#[utoipa::path(post, path = "/v1/jobs", operation_id = "submitJob", tag = "jobs",
    request_body(content = SubmitForm, content_type = "multipart/form-data",
        description = "Parts: `scene` (the file) and optionally `settings` (JSON, a SubmitSettings)."),
    responses(
        (status = 201, description = "Accepted and queued: the job's status.", body = JobStatus),
        (status = 400, description = "Malformed multipart body, unknown part, or no scene; `after` names a job that does not exist, failed or was canceled; or a `notify_url` that is not http(s) or resolves to a loopback/private address (without serve --webhook-allow-private).", body = ErrorBody),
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
    let spec = parse_spec(settings.as_deref())?;
    // The jobs it runs after exist and may still be done (scheduler/dependencies.rs).
    farm.sched.check_after(&spec.constraints.after).map_err(|e| RequestError::BadRequest(e.to_string()))?;
    let notify_url = match &spec.notify_url {
        Some(u) => Some(farm.webhooks.check_notify_url(u).await.map_err(RequestError::BadRequest)?),
        None => None,
    };
    let settings = &spec.render;
    if settings.spp() > farm.limits.max_spp {
        return Err(RequestError::InvalidSettings(format!(
            "spp {} exceeds this farm's limit of {} (--max-spp)",
            settings.spp(),
            farm.limits.max_spp
        ))
        .into());
    }

    // Validate the scene the way a worker will load it: no base dir, so buffers must be
    // embedded; then store it by content hash. It is built at the job's first frame (the
    // rest pose for a still job), as `hemifarm render` probes it, so its warnings are the
    // job's own; a frame the animation does not have is refused naming `frames`/`frame`.
    let opts = LoadOptions { camera: settings.camera.map(|c| c as usize), max_triangles: farm.limits.max_triangles };
    let store = farm.store.clone();
    let frame_list = spec.frame_list();
    let field = if spec.frames.is_some() { "frames" } else { "frame" };
    let at = FrameTime { frame: frame_list.as_ref().map(|l| l.frames()[0]), fps: settings.fps };
    let checked = tokio::task::spawn_blocking(move || {
        let bytes = std::fs::read(staged.file.path()).map_err(|e| RequestError::Storage(format!("cannot read the staged upload: {e}")))?;
        let scene = Scene::from_gltf_slice_frame(&bytes, None, &opts, at).map_err(|e| match e {
            SceneError::Frame(m) => RequestError::InvalidSettings(format!("settings: {field}: {m}")),
            e => RequestError::InvalidScene(e.to_string()),
        })?;
        Ok::<_, RequestError>((scene, staged))
    })
    .await
    .map_err(|_| RequestError::InvalidScene("the scene loader failed on this file".into()))?;
    let (scene, staged) = checked?;
    if let Some(list) = &frame_list {
        list.check_animation(scene.animation.as_ref()).map_err(|e| RequestError::InvalidSettings(format!("settings: {field}: {e}")))?;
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
    let offered = (hash.clone(), spec.render.clone(), spec.frames.is_none());
    tokio::task::spawn_blocking(move || store.put_scene_file(staged.file, &staged.hash))
        .await
        .map_err(|_| RequestError::Internal("scene store panicked".into()))?
        .map_err(|e| RequestError::storage("cannot store the scene", &e))?;

    // The job belongs to the token that submitted it (http/policy.rs gives the caller).
    let owner = caller.and_then(|c| c.0.name);
    let id = farm
        .create_submitted_job(
            NewJob {
                scene_hash: hash,
                triangles: scene.triangle_count as u64,
                warnings: scene.warnings.clone(),
                settings: spec.render.clone(),
                tile_size: spec.tile_size,
                priority: spec.priority,
                width,
                height,
                frames: spec.frames.as_ref().map(|f| f.frames().to_vec()),
            },
            owner,
            &spec.constraints,
            notify_url,
        )
        .await
        .map_err(|e| match e {
            crate::farm::FarmError::Store(e) => RequestError::storage("cannot store the job", &e),
            e => RequestError::Storage(e.to_string()),
        })?;
    farm.offer_scene(&offered.0, &offered.1, offered.2, scene);
    Ok((StatusCode::CREATED, Json(status(&farm, &id)?)))
}

/// Which jobs `GET /v1/jobs` lists: a state filter and a page (a farm keeps every job it has
/// not deleted, so a client that polls wants a page, not the whole history).
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Only jobs in this state (`waiting`, `queued`, `running`, `paused`, `done`, `failed`, `canceled`).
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
            "{}; the parameters are state (waiting, queued, running, paused, done, failed, canceled), limit and offset",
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
    let jobs = jobs.into_iter().skip(q.offset).take(q.limit.unwrap_or(usize::MAX)).map(|j| farm.with_webhooks(j)).collect();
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

/// The least time between two `progress` events of one job's event stream.
const PROGRESS_EVERY: Duration = Duration::from_millis(250);

/// Server-Sent Events: `progress` (a JobStatus) on every change (at most every 250 ms), then one event named after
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
    let stream =
        futures::stream::unfold((farm, id, None::<String>, false, None::<Instant>), |(farm, id, last, finished, sent)| async move {
            if finished {
                return None;
            }
            loop {
                // Progress at most every PROGRESS_EVERY (a job of thousands of small tiles would
                // otherwise cost a status per tile for every listener); the end as soon as it comes.
                let wait = sent.map_or(Duration::ZERO, |t| PROGRESS_EVERY.saturating_sub(t.elapsed()));
                if !wait.is_zero() && farm.sched.job_state(&id).is_some_and(|s| !s.is_terminal()) {
                    tokio::time::sleep(wait.min(Duration::from_millis(50))).await;
                    continue;
                }
                let st = match status(&farm, &id) {
                    Ok(st) => st,
                    Err(e) if e.status == StatusCode::NOT_FOUND => {
                        let ev = Event::default().event("deleted").data(json!({"id": id}).to_string());
                        return Some((Ok(ev), (farm, id, last, true, sent)));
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
                    return Some((Ok(ev), (farm, id, Some(text), terminal, Some(Instant::now()))));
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
