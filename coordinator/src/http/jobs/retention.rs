//! `DELETE /v1/jobs?state=done&before=T`: an admin deletes the finished jobs of a state that
//! finished before a time, files and all ([`crate::retention`]; `serve --keep-days` does the
//! same by age).

use crate::farm::Farm;
use crate::http::error::{ApiResult, RequestError};
use crate::http::types::{ErrorBody, JobState};
use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::ToSchema;

/// Which finished jobs `DELETE /v1/jobs` deletes.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct PurgeQuery {
    /// Only jobs in this state: `done`, `failed` or `canceled` (default: all three).
    #[param(value_type = Option<JobState>)]
    pub state: Option<JobState>,
    /// Only jobs that finished before this time, Unix seconds.
    pub before: f64,
}

/// The answer of `DELETE /v1/jobs`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Purged {
    /// The jobs deleted, oldest first.
    pub deleted: Vec<String>,
}

/// Deletes finished jobs, with their files, by state and age (admins only).
#[utoipa::path(delete, path = "/v1/jobs", operation_id = "deleteFinishedJobs", tag = "jobs",
    params(PurgeQuery),
    responses(
        (status = 200, description = "The jobs deleted (committed before this answer).", body = Purged),
        (status = 400, description = "`before` missing or not a time, a state that is not finished, or an unknown parameter.", body = ErrorBody),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not an admin token.", body = ErrorBody),
        (status = 507, description = "The store could not commit a deletion; the jobs listed so far are gone, the rest stay.", body = ErrorBody),
    ))]
pub(super) async fn delete_finished(
    State(farm): State<Arc<Farm>>,
    query: Result<Query<PurgeQuery>, QueryRejection>,
) -> ApiResult<Json<Purged>> {
    let Query(q) = query.map_err(|e| {
        RequestError::BadRequest(format!(
            "{}; the parameters are before (Unix seconds) and state (done, failed or canceled)",
            e.body_text()
        ))
    })?;
    if !q.before.is_finite() {
        return Err(RequestError::BadRequest("before must be a time in Unix seconds".into()).into());
    }
    let finished = [JobState::Done, JobState::Failed, JobState::Canceled];
    let states: Vec<JobState> = match q.state {
        None => finished.to_vec(),
        Some(s) if s.is_terminal() => vec![s],
        Some(s) => return Err(RequestError::BadRequest(format!("state {s} is not finished; give done, failed or canceled")).into()),
    };
    let deleted = crate::retention::delete_finished(&farm, &states, q.before)
        .await
        .map_err(|e| RequestError::storage("cannot delete the jobs", &e))?;
    tracing::info!(jobs = deleted.len(), before = q.before, "finished jobs deleted");
    Ok(Json(Purged { deleted }))
}
