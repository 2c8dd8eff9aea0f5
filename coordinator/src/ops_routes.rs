//! The routes for running a farm rather than rendering on it: `/metrics`, `/openapi.json`,
//! the dashboard at `/`, the farm-wide event stream `/v1/events`, and re-prioritising a job.
//! [`crate::api::router`] mounts them; the dashboard's page and the OpenAPI document are
//! public (a browser must load the page before it can ask for the token), the rest need the
//! farm's token like every other API call.

use crate::api::ApiError;
use crate::farm::Farm;
use axum::Json;
use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

/// Routes behind the token check.
pub fn api_routes() -> Router<Arc<Farm>> {
    Router::new().route("/metrics", get(metrics)).route("/v1/events", get(farm_events)).route("/v1/jobs/{id}/priority", post(set_priority))
}

/// Routes anyone may fetch.
pub fn public_routes() -> Router<Arc<Farm>> {
    Router::new().route("/openapi.json", get(openapi)).merge(crate::dashboard::routes())
}

async fn metrics(State(farm): State<Arc<Farm>>) -> Response {
    let text = crate::metrics::render(&farm.sched.gauges());
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text).into_response()
}

async fn openapi() -> Json<Value> {
    Json(crate::openapi::spec())
}

/// The body of `POST /v1/jobs/{id}/priority`.
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PriorityRequest {
    /// Higher first; the same range as a submission's `priority`.
    pub priority: i64,
}

pub fn parse_priority(body: &[u8]) -> Result<i64, ApiError> {
    let r: PriorityRequest = serde_json::from_slice(body).map_err(|e| {
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_settings",
            format!("the body must be {{\"priority\": <integer in -1000..=1000>}}: {e}"),
        )
    })?;
    if !(-1000..=1000).contains(&r.priority) {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_settings",
            format!("priority {} must be an integer in -1000..=1000", r.priority),
        ));
    }
    Ok(r.priority)
}

async fn set_priority(State(farm): State<Arc<Farm>>, Path(id): Path<String>, body: Bytes) -> Result<Json<Value>, ApiError> {
    let priority = parse_priority(&body)?;
    let not_found = || ApiError::new(StatusCode::NOT_FOUND, "not_found", format!("no job {id:?}"));
    let Some(state) = farm.sched.job_state(&id) else {
        return Err(not_found());
    };
    if state.is_terminal() {
        return Err(ApiError::new(StatusCode::CONFLICT, "already_finished", format!("job {id} is already {}", state.name())));
    }
    // Durable first, so a restart keeps what the API answered.
    let store = farm.store.clone();
    let key = id.clone();
    let stored = tokio::task::spawn_blocking(move || store.set_priority_now(&key, priority))
        .await
        .map_err(|_| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", "store panicked"))?
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "storage", format!("cannot store the priority: {e}")))?;
    if !stored {
        return Err(not_found());
    }
    match farm.sched.set_priority(&id, priority) {
        None => Err(not_found()),
        Some(Ok(status)) => Ok(Json(status)),
        Some(Err(state)) => Err(ApiError::new(StatusCode::CONFLICT, "already_finished", format!("job {id} is already {}", state.name()))),
    }
}

/// The whole farm as Server-Sent Events, for the dashboard: a `jobs` event (`{"jobs": […]}`,
/// as `GET /v1/jobs`) whenever any job's status changes and a `workers` event (as
/// `GET /v1/workers`) whenever the workers change; both are sent once on connect.
async fn farm_events(State(farm): State<Arc<Farm>>) -> Sse<impl futures::Stream<Item = Result<Event, Infallible>>> {
    // At most one snapshot per tick: a running job's status changes at every look (its
    // elapsed time), so this is also the stream's rate while anything runs.
    struct Feed {
        farm: Arc<Farm>,
        last_jobs: Option<String>,
        last_workers: Option<String>,
        pending: Vec<Event>,
        first: bool,
    }
    let feed = Feed { farm, last_jobs: None, last_workers: None, pending: Vec::new(), first: true };
    let stream = futures::stream::unfold(feed, |mut f| async move {
        loop {
            if let Some(ev) = f.pending.pop() {
                return Some((Ok(ev), f));
            }
            if !f.first {
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
            f.first = false;
            let jobs = json!({"jobs": f.farm.sched.list_jobs()}).to_string();
            let workers = json!({"workers": f.farm.sched.workers()}).to_string();
            // `pending` is a stack: push workers first so jobs go out first.
            if f.last_workers.as_deref() != Some(workers.as_str()) {
                f.pending.push(Event::default().event("workers").data(workers.clone()));
                f.last_workers = Some(workers);
            }
            if f.last_jobs.as_deref() != Some(jobs.as_str()) {
                f.pending.push(Event::default().event("jobs").data(jobs.clone()));
                f.last_jobs = Some(jobs);
            }
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priority_bodies_are_checked() {
        assert_eq!(parse_priority(br#"{"priority": 7}"#).unwrap(), 7);
        assert_eq!(parse_priority(br#"{"priority": -1000}"#).unwrap(), -1000);
        for bad in [&br#"{"priority": 1001}"#[..], br#"{"priority": 1.5}"#, br#"{"prio": 1}"#, b"", b"[]", br#"{"priority": 1, "x": 2}"#] {
            assert!(parse_priority(bad).is_err(), "{}", String::from_utf8_lossy(bad));
        }
    }
}
