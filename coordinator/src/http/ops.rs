//! The routes for running a farm rather than rendering on it: `/metrics`, the farm-wide event
//! stream `/v1/events` (the dashboard's feed), and re-prioritising a job. All need the farm's
//! token like every other API call.

use crate::farm::Farm;
use crate::http::JobId;
use crate::http::error::{ApiResult, RequestError};
use crate::http::types::{ErrorBody, JobStatus, PRIORITY_RANGE, PriorityRequest};
use axum::Json;
use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::http::header;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};
use std::collections::{HashMap, HashSet, VecDeque};
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Routes behind the token check.
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().routes(routes!(metrics)).routes(routes!(farm_events)).routes(routes!(set_priority))
}

/// Prometheus text exposition; series prefixed hemifarm_ (see docs/deploy.md).
#[utoipa::path(get, path = "/metrics", operation_id = "metrics", tag = "ops",
    responses(
        (status = 200, description = "Metrics (OpenMetrics text).", content_type = "application/openmetrics-text", body = String),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
    ))]
async fn metrics(State(farm): State<Arc<Farm>>) -> Response {
    let text = farm.metrics.render(&farm.sched.gauges());
    ([(header::CONTENT_TYPE, crate::metrics::CONTENT_TYPE)], text).into_response()
}

pub fn parse_priority(body: &[u8]) -> Result<i64, RequestError> {
    let r: PriorityRequest = serde_json::from_slice(body)
        .map_err(|e| RequestError::InvalidSettings(format!("the body must be {{\"priority\": <integer in {PRIORITY_RANGE:?}>}}: {e}")))?;
    if !PRIORITY_RANGE.contains(&r.priority) {
        return Err(RequestError::InvalidSettings(format!("priority {} must be an integer in {PRIORITY_RANGE:?}", r.priority)));
    }
    Ok(r.priority)
}

/// Re-prioritise an unfinished job: its queued tiles move in service order now.
#[utoipa::path(post, path = "/v1/jobs/{id}/priority", operation_id = "setPriority", tag = "ops",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs.")),
    request_body = PriorityRequest,
    responses(
        (status = 200, description = "The job's status with its new priority.", body = JobStatus),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not the job's owner (a submitter token) nor an admin.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
        (status = 409, description = "Already finished.", body = ErrorBody),
        (status = 413, description = "The body exceeds the farm's body limit.", body = ErrorBody),
        (status = 422, description = "Not {\"priority\": integer in -1000..=1000}.", body = ErrorBody),
    ))]
async fn set_priority(State(farm): State<Arc<Farm>>, JobId(id): JobId, body: Result<Bytes, BytesRejection>) -> ApiResult<Json<JobStatus>> {
    let priority = parse_priority(&body?)?;
    let not_found = || RequestError::JobNotFound(id.clone());
    let Some(state) = farm.sched.job_state(&id) else {
        return Err(not_found().into());
    };
    if state.is_terminal() {
        return Err(RequestError::AlreadyFinished { id, state: state.name() }.into());
    }
    // Durable first, so a restart keeps what the API answered.
    let store = farm.store.clone();
    let key = id.clone();
    let stored = tokio::task::spawn_blocking(move || store.set_priority_now(&key, priority))
        .await
        .map_err(|_| RequestError::Internal("store panicked".into()))?
        .map_err(|e| RequestError::Storage(format!("cannot store the priority: {e}")))?;
    if !stored {
        return Err(not_found().into());
    }
    Ok(Json(farm.sched.set_priority(&id, priority).map_err(RequestError::from)?))
}

/// The whole farm as Server-Sent Events, for the dashboard. On connect: `jobs` (`{"jobs":
/// […], "total"}`, as `GET /v1/jobs`) and `workers` (as `GET /v1/workers`). Then, at most every 250 ms:
/// `job` (one job's status, as `GET /v1/jobs/{id}`) for each job that changed, `deleted`
/// (`{"id"}`) for each job that is gone, and `workers` when the workers changed. Only changes
/// travel, so a farm with a long history costs a dashboard little.
#[utoipa::path(get, path = "/v1/events", operation_id = "farmEvents", tag = "ops",
    responses(
        (status = 200, description = "An event stream: `jobs` (a JobList), `workers` (a WorkerList), `job` (a JobStatus), `deleted` (a DeletedEvent).", content_type = "text/event-stream", body = String),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
    ))]
async fn farm_events(State(farm): State<Arc<Farm>>) -> Sse<impl futures::Stream<Item = Result<Event, Infallible>>> {
    struct Feed {
        farm: Arc<Farm>,
        diff: FeedDiff,
        pending: VecDeque<(&'static str, String)>,
        first: bool,
    }
    let feed = Feed { farm, diff: FeedDiff::default(), pending: VecDeque::new(), first: true };
    let stream = futures::stream::unfold(feed, |mut f| async move {
        loop {
            if let Some((name, data)) = f.pending.pop_front() {
                return Some((Ok(Event::default().event(name).data(data)), f));
            }
            if !f.first {
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
            f.first = false;
            let jobs =
                f.farm.sched.list_jobs().into_iter().map(|j| serde_json::to_value(f.farm.with_webhooks(j)).unwrap_or_default()).collect();
            let workers = f.farm.sched.workers().iter().map(|w| serde_json::to_value(w).unwrap_or_default()).collect();
            f.pending.extend(f.diff.next(jobs, workers));
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}

/// What a feed has sent, to send only what changed.
#[derive(Default)]
struct FeedDiff {
    started: bool,
    jobs: HashMap<String, String>,
    workers: String,
}

impl FeedDiff {
    /// The events that bring a client from the last look to this one, in sending order.
    fn next(&mut self, jobs: Vec<Value>, workers: Vec<Value>) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        let texts: Vec<(String, String)> = jobs.iter().map(|j| (j["id"].as_str().unwrap_or("").to_string(), j.to_string())).collect();
        let workers = json!({ "workers": workers }).to_string();
        if !self.started {
            self.started = true;
            out.push(("jobs", json!({ "total": jobs.len(), "jobs": jobs }).to_string()));
            out.push(("workers", workers.clone()));
        } else {
            for (id, text) in &texts {
                if self.jobs.get(id) != Some(text) {
                    out.push(("job", text.clone()));
                }
            }
            let now: HashSet<&String> = texts.iter().map(|(id, _)| id).collect();
            let mut gone: Vec<&String> = self.jobs.keys().filter(|id| !now.contains(id)).collect();
            gone.sort();
            for id in gone {
                out.push(("deleted", json!({ "id": id }).to_string()));
            }
            if workers != self.workers {
                out.push(("workers", workers.clone()));
            }
        }
        self.jobs = texts.into_iter().collect();
        self.workers = workers;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_feed_sends_a_snapshot_then_only_changes() {
        let job = |id: &str, done: u64| json!({"id": id, "tiles": {"done": done}});
        let w = |busy: u64| vec![json!({"id": "w", "busy": busy})];
        let mut d = FeedDiff::default();
        let first = d.next(vec![job("a", 0), job("b", 0)], w(0));
        assert_eq!(first.iter().map(|e| e.0).collect::<Vec<_>>(), ["jobs", "workers"]);
        assert!(first[0].1.contains("\"a\"") && first[0].1.contains("\"b\""));
        // Nothing changed: nothing sent.
        assert!(d.next(vec![job("a", 0), job("b", 0)], w(0)).is_empty());
        // b progressed, a was deleted, c is new, a worker got busy.
        let ev = d.next(vec![job("b", 3), job("c", 0)], w(1));
        let names: Vec<&str> = ev.iter().map(|e| e.0).collect();
        assert_eq!(names, ["job", "job", "deleted", "workers"]);
        assert!(ev[0].1.contains("\"b\"") && ev[0].1.contains('3'));
        assert!(ev[1].1.contains("\"c\""));
        assert_eq!(ev[2].1, r#"{"id":"a"}"#);
    }

    #[test]
    fn priority_bodies_are_checked() {
        assert_eq!(parse_priority(br#"{"priority": 7}"#).unwrap(), 7);
        assert_eq!(parse_priority(br#"{"priority": -1000}"#).unwrap(), -1000);
        for bad in [&br#"{"priority": 1001}"#[..], br#"{"priority": 1.5}"#, br#"{"prio": 1}"#, b"", b"[]", br#"{"priority": 1, "x": 2}"#] {
            assert!(parse_priority(bad).is_err(), "{}", String::from_utf8_lossy(bad));
        }
    }
}
