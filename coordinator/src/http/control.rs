//! Control of running work over HTTP: pause and resume a job, render one of its frames again,
//! drain a worker and undrain it (the scheduler's side is `scheduler/control.rs`). A job's
//! owner or an admin may change a job; draining is an admin's (`http/policy.rs`).

use crate::farm::Farm;
use crate::http::JobId;
use crate::http::error::{ApiResult, RequestError};
use crate::http::types::{ErrorBody, JobStatus, WorkerList};
use crate::scheduler::ControlError;
use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, State};
use std::sync::Arc;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Routes behind the token check.
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new()
        .routes(routes!(pause))
        .routes(routes!(resume))
        .routes(routes!(requeue_frame))
        .routes(routes!(drain))
        .routes(routes!(undrain))
}

impl From<ControlError> for RequestError {
    fn from(e: ControlError) -> Self {
        match e {
            ControlError::Job(e) => e.into(),
            ControlError::NoFrame { id, frame, frames } => RequestError::FrameNotFound { id, frame: frame.to_string(), frames },
            e @ ControlError::FrameBusy { .. } => RequestError::Conflict(e.to_string()),
            e @ ControlError::NoWorker(_) => RequestError::WorkerNotFound(e.to_string()),
        }
    }
}

/// Answers once the state change the scheduler queued for the store is committed, so a restart
/// keeps what the API answered.
async fn durable(farm: &Farm, status: JobStatus) -> ApiResult<Json<JobStatus>> {
    match farm.store.barrier().await {
        Ok(Ok(())) => Ok(Json(status)),
        Ok(Err(e)) => Err(RequestError::Storage(format!("cannot store the job's state: {e}")).into()),
        Err(_) => Err(RequestError::Storage("cannot store the job's state: the store's writer has stopped".into()).into()),
    }
}

/// Pause an unfinished job: tiles already leased finish, no new ones are leased; its state is
/// `paused` (kept across a restart) until it is resumed. Pausing a paused job changes nothing.
#[utoipa::path(post, path = "/v1/jobs/{id}/pause", operation_id = "pauseJob", tag = "control",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 200, description = "Paused: the job's status.", body = JobStatus),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not the job's owner (a submitter token) nor an admin.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
        (status = 409, description = "Already finished.", body = ErrorBody),
    ))]
async fn pause(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<Json<JobStatus>> {
    let status = farm.sched.pause(&id).map_err(RequestError::from)?;
    durable(&farm, status).await
}

/// Resume a paused job: its tiles are leased again (state `running`, or `queued` if none ever
/// was). Resuming a job that is not paused changes nothing.
#[utoipa::path(post, path = "/v1/jobs/{id}/resume", operation_id = "resumeJob", tag = "control",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    responses(
        (status = 200, description = "Resumed: the job's status.", body = JobStatus),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not the job's owner (a submitter token) nor an admin.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
        (status = 409, description = "Already finished.", body = ErrorBody),
    ))]
async fn resume(State(farm): State<Arc<Farm>>, JobId(id): JobId) -> ApiResult<Json<JobStatus>> {
    let status = farm.sched.resume(&id).map_err(RequestError::from)?;
    durable(&farm, status).await
}

/// Render frame `n` again: its finished tiles are queued anew (tiles leased now finish as they
/// are) and the frame is written again; a finished job runs again until it is. The renderer is
/// deterministic, so this is for a frame whose stored tiles are not trusted (say, from a worker
/// later found faulty). Only the job's own frames, and not while the frame's passes are still
/// being decided (`target_error`/`time_limit`) or it is being written (409).
#[utoipa::path(post, path = "/v1/jobs/{id}/frames/{n}/requeue", operation_id = "requeueFrame", tag = "control",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs."),
           ("n" = u32, Path, description = "A frame number of the job's frames.")),
    responses(
        (status = 200, description = "Requeued: the job's status.", body = JobStatus),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not the job's owner (a submitter token) nor an admin.", body = ErrorBody),
        (status = 404, description = "No such job, or the job does not render this frame.", body = ErrorBody),
        (status = 409, description = "The job failed or was canceled, or the frame is still deciding its passes or being written.", body = ErrorBody),
    ))]
async fn requeue_frame(State(farm): State<Arc<Farm>>, path: Result<Path<(String, String)>, PathRejection>) -> ApiResult<Json<JobStatus>> {
    let Path((id, n)) = path?;
    let Ok(frame) = n.parse::<u32>() else {
        let frames = "frame numbers are non-negative integers".to_string();
        return Err(RequestError::FrameNotFound { id, frame: n, frames }.into());
    };
    let status = farm.sched.requeue_frame(&id, frame).map_err(RequestError::from)?;
    durable(&farm, status).await
}

/// Drain a worker before maintenance: it finishes its leases and gets no new ones (its
/// `draining` is true; once its `busy` is 0 it may be stopped). Lasts until undrained or the
/// coordinator restarts, across the worker's reconnects.
#[utoipa::path(post, path = "/v1/workers/{id}/drain", operation_id = "drainWorker", tag = "control",
    params(("id" = String, Path, description = "The worker's id, as GET /v1/workers lists it.")),
    responses(
        (status = 200, description = "Draining: the worker's sessions.", body = WorkerList),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not an admin token.", body = ErrorBody),
        (status = 404, description = "No connected worker of that id.", body = ErrorBody),
    ))]
async fn drain(State(farm): State<Arc<Farm>>, path: Result<Path<String>, PathRejection>) -> ApiResult<Json<WorkerList>> {
    let Path(id) = path?;
    Ok(Json(WorkerList { workers: farm.sched.drain(&id).map_err(RequestError::from)? }))
}

/// End a worker's drain: its free slots take tiles again.
#[utoipa::path(post, path = "/v1/workers/{id}/undrain", operation_id = "undrainWorker", tag = "control",
    params(("id" = String, Path, description = "The worker's id, as GET /v1/workers lists it.")),
    responses(
        (status = 200, description = "Taking tiles again: the worker's sessions.", body = WorkerList),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not an admin token.", body = ErrorBody),
        (status = 404, description = "No such worker, connected or draining.", body = ErrorBody),
    ))]
async fn undrain(State(farm): State<Arc<Farm>>, path: Result<Path<String>, PathRejection>) -> ApiResult<Json<WorkerList>> {
    let Path(id) = path?;
    Ok(Json(WorkerList { workers: farm.sched.undrain(&id).map_err(RequestError::from)? }))
}
