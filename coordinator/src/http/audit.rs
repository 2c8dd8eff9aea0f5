//! The audit log over HTTP: `GET /v1/audit` (admins only, see `http/policy.rs`), newest
//! first, and [`record`], which `policy::authorize` calls after every mutating call.

use crate::access::Caller;
use crate::farm::Farm;
use crate::http::error::{ApiResult, RequestError};
use crate::http::types::ErrorBody;
use crate::job::now_unix;
use crate::store::AuditRecord;
use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::Method;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Routes behind the token check.
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().routes(routes!(audit))
}

/// Appends one call to the log, before its answer is sent. A log that cannot be written is
/// reported in the coordinator's log; the answer is sent all the same.
pub async fn record(farm: &Arc<Farm>, caller: &Caller, method: &Method, path: &str, status: u16) {
    let r = AuditRecord {
        id: 0,
        at: now_unix(),
        actor: caller.label().to_string(),
        role: caller.role.name().to_string(),
        method: method.to_string(),
        path: path.to_string(),
        status,
    };
    tracing::info!(actor = %r.actor, role = %r.role, status, "{} {}", r.method, r.path);
    let store = farm.store.clone();
    let written = tokio::task::spawn_blocking(move || store.append_audit_now(&r)).await;
    match written {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::error!("cannot write the audit log: {e}"),
        Err(e) => tracing::error!("cannot write the audit log: {e}"),
    }
}

/// A page of the audit log.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct AuditQuery {
    /// At most this many entries (1 to 10000; default 100).
    pub limit: Option<usize>,
    /// Skip this many of the newest first (default 0).
    #[serde(default)]
    pub offset: usize,
}

/// `GET /v1/audit`.
#[derive(Debug, Clone, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AuditList {
    /// Newest first.
    pub entries: Vec<AuditRecord>,
    /// Entries in the whole log.
    pub total: u64,
}

const MAX_LIMIT: usize = 10_000;

/// Every mutating API call, newest first: who (token name and role), what (method and path)
/// and the status it was answered with (403s included; calls without a valid token are not
/// logged).
#[utoipa::path(get, path = "/v1/audit", operation_id = "auditLog", tag = "access",
    params(AuditQuery),
    responses(
        (status = 200, description = "A page of the log.", body = AuditList),
        (status = 400, description = "An unknown parameter or a limit out of range.", body = ErrorBody),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 403, description = "Not an admin token.", body = ErrorBody),
    ))]
async fn audit(State(farm): State<Arc<Farm>>, query: Result<Query<AuditQuery>, QueryRejection>) -> ApiResult<Json<AuditList>> {
    let Query(q) = query.map_err(|e| RequestError::BadRequest(format!("{}; the parameters are limit and offset", e.body_text())))?;
    let limit = q.limit.unwrap_or(100);
    if limit == 0 || limit > MAX_LIMIT {
        return Err(RequestError::BadRequest(format!("limit must be 1 to {MAX_LIMIT}")).into());
    }
    let store = farm.store.clone();
    let (entries, total) = tokio::task::spawn_blocking(move || store.audit_page(limit, q.offset))
        .await
        .map_err(|_| RequestError::Internal("the audit log reader panicked".into()))?
        .map_err(|e| RequestError::storage("cannot read the audit log", &e))?;
    Ok(Json(AuditList { entries, total }))
}
