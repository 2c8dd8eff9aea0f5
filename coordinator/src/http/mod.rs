//! The HTTP side of the coordinator: the router and what every route shares.
//!
//! - [`error`]: the one [`error::ApiError`] every handler fails with.
//! - [`types`]: the request and response bodies, from which the OpenAPI schemas are derived.
//! - [`policy`]: who may call which route (roles, job owners), the middleware that says so (the
//!   token comparison is `crate::credentials`', shared with gRPC).
//! - [`tokens`]: the API's users, `/v1/tokens`; [`audit`]: `GET /v1/audit` and its writer
//!   (which `policy` calls after every mutating call).
//! - [`control`]: pause, resume, requeue a frame, drain and undrain a worker.
//! - [`jobs`]: submit, watch, fetch and manage jobs (and their frames); list workers.
//! - [`ops`]: `/metrics`, farm-wide events, re-prioritising.
//! - [`preview`]: a job's preview PNG, beauty (denoised when the job is) or raw.
//! - [`dashboard`]: the embedded web dashboard.
//! - [`openapi`]: `GET /openapi.json`, generated from the handlers' `#[utoipa::path]`s.
//! - [`limits`]: URI and header limits, the request-body timeout, per-client upload limits.
//! - [`server`]: the accept loop (hyper, optionally TLS) with its hard caps on request heads.
//!
//! The route modules depend on this one, `error` and `types`, never on each other.
//! Each hands its routes over as a `utoipa_axum` router, so a route and its documentation are
//! registered by the same call and [`document`] lists exactly what [`router`] serves.

pub mod audit;
pub mod control;
pub mod dashboard;
pub mod error;
pub mod jobs;
pub mod limits;
pub mod openapi;
pub mod ops;
pub mod policy;
pub mod preview;
pub mod server;
#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_access;
#[cfg(test)]
mod tests_limits;
#[cfg(test)]
mod tests_settings;
pub mod tokens;
pub mod types;
pub mod upload;

use crate::farm::Farm;
use crate::http::error::{ApiError, RequestError};
use axum::Router;
use axum::extract::FromRequestParts;
use axum::extract::{DefaultBodyLimit, Request};
use axum::middleware;
use std::sync::{Arc, OnceLock};
use utoipa_axum::router::OpenApiRouter;

/// Routes anyone may fetch: liveness, the document, the dashboard's files (a browser must
/// load the page before it can ask for the token).
fn public_routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().merge(jobs::public_routes()).merge(openapi::routes()).merge(dashboard::routes())
}

/// Routes behind the token check when the farm has a token.
fn api_routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new()
        .merge(jobs::routes())
        .merge(preview::routes())
        .merge(ops::routes())
        .merge(tokens::routes())
        .merge(audit::routes())
        .merge(control::routes())
}

/// The OpenAPI document of every route [`router`] serves.
pub fn document() -> &'static utoipa::openapi::OpenApi {
    static DOC: OnceLock<utoipa::openapi::OpenApi> = OnceLock::new();
    DOC.get_or_init(|| OpenApiRouter::with_openapi(openapi::base()).merge(public_routes()).merge(api_routes()).into_openapi())
}

/// The routes that answer without the farm token, as "METHOD /path" (the path as
/// `/openapi.json` writes it), sorted: what the README's list of open routes must say.
pub fn open_routes() -> Vec<String> {
    let (_, doc) = public_routes().split_for_parts();
    let paths = serde_json::to_value(&doc.paths).unwrap_or_default();
    let mut v = Vec::new();
    for (path, item) in paths.as_object().into_iter().flatten() {
        for method in item.as_object().into_iter().flatten().map(|(m, _)| m) {
            if ["get", "post", "put", "delete", "patch", "head", "options", "trace"].contains(&method.as_str()) {
                v.push(format!("{} {path}", method.to_uppercase()));
            }
        }
    }
    v.sort();
    v
}

/// The router with the default [`limits::HttpLimits`].
pub fn router(farm: Arc<Farm>) -> Router {
    router_with(farm, limits::HttpLimits::default())
}

pub fn router_with(farm: Arc<Farm>, http_limits: limits::HttpLimits) -> Router {
    let uploads = Arc::new(limits::UploadLimiter::new(&http_limits));
    let http_limits = Arc::new(http_limits);
    // Slack above the scene limit for the settings part and multipart framing.
    let body_limit = farm.limits.max_upload_bytes.saturating_add(1 << 20);
    let (api, _) = api_routes().split_for_parts();
    let (public, _) = public_routes().split_for_parts();
    // The upload limits run before the token check (the last route layer runs first), so
    // uploads with a wrong token count against their client's limits too.
    let api = api
        .layer(DefaultBodyLimit::max(body_limit))
        .route_layer(middleware::from_fn_with_state(farm.clone(), policy::authorize))
        .route_layer(middleware::from_fn_with_state(uploads, limits::upload_limits));
    Router::new()
        .merge(public)
        .merge(api)
        .fallback(|| async { RequestError::NoSuchRoute })
        // After every route is in: it applies to the routes registered so far.
        .method_not_allowed_fallback(|req: Request| async move { RequestError::MethodNotAllowed(req.method().to_string()) })
        .layer(middleware::from_fn_with_state(http_limits.clone(), limits::body_timeout))
        .layer(middleware::from_fn_with_state(http_limits, limits::head_limits))
        .layer(middleware::from_fn_with_state(farm.metrics.clone(), crate::metrics::track))
        .with_state(farm)
}

/// The `{id}` of a job route; a path that does not decode answers in the API's error shape.
#[derive(Debug)]
pub struct JobId(pub String);

impl<S: Send + Sync> FromRequestParts<S> for JobId {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut axum::http::request::Parts, state: &S) -> Result<Self, ApiError> {
        let axum::extract::Path(id) = axum::extract::Path::<String>::from_request_parts(parts, state).await?;
        Ok(JobId(id))
    }
}
