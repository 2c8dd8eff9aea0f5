//! Who may call which route, in one table ([`need`]), and the middleware every token-checked
//! route runs through ([`authorize`]): it names the caller from the bearer token
//! ([`crate::access`]), refuses what the caller's role or a job's ownership does not allow with
//! a 403 (`forbidden`), hands the caller to the handler as an [`axum::Extension`] of
//! [`Caller`], and writes every mutating call (refusals included) to the audit log.
//!
//! Reads need any caller; a change nobody listed here is for admins only, so a new mutating
//! route is closed until it is given a rule.

use crate::access::{Caller, Role, Unidentified};
use crate::credentials;
use crate::farm::Farm;
use crate::http::error::RequestError;
use axum::extract::{FromRequestParts, MatchedPath, RawPathParams, Request, State};
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// What a route asks of its caller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Need {
    /// Any caller: reading.
    View,
    /// A submitter or an admin: `POST /v1/jobs`.
    Submit,
    /// The job's owner (a submitter) or an admin: a change to the job of the route's `{id}`.
    OwnJob,
    /// An admin.
    Admin,
}

/// The routes that change one job (`{id}`): its owner's or an admin's.
const JOB_CHANGES: &[(&str, &str)] = &[
    ("DELETE", "/v1/jobs/{id}"),
    ("POST", "/v1/jobs/{id}/cancel"),
    ("POST", "/v1/jobs/{id}/priority"),
    ("POST", "/v1/jobs/{id}/pause"),
    ("POST", "/v1/jobs/{id}/resume"),
    ("POST", "/v1/jobs/{id}/frames/{n}/requeue"),
];

/// Reads only an admin may make (these routes and everything under them).
const ADMIN_READS: &[&str] = &["/v1/tokens", "/v1/audit"];

/// What `method` on the route template `route` (as the router and `/openapi.json` write it)
/// asks of its caller.
pub fn need(method: &Method, route: &str) -> Need {
    let m = method.as_str();
    if JOB_CHANGES.contains(&(m, route)) {
        return Need::OwnJob;
    }
    if m == "POST" && route == "/v1/jobs" {
        return Need::Submit;
    }
    let admin_read = ADMIN_READS.iter().any(|p| route == *p || route.strip_prefix(p).is_some_and(|r| r.starts_with('/')));
    if is_read(method) && !admin_read { Need::View } else { Need::Admin }
}

fn is_read(m: &Method) -> bool {
    matches!(*m, Method::GET | Method::HEAD | Method::OPTIONS)
}

/// Why `caller` may not make a request that needs `need` (on job `id`, owned by `owner`).
fn refusal(caller: &Caller, need: Need, job: Option<(&str, Option<&str>)>) -> Option<String> {
    let who = format!("{} is a {} token", caller.label(), caller.role.name());
    match need {
        Need::View => None,
        Need::Submit if caller.role >= Role::Submitter => None,
        Need::Submit => Some(format!("submitting jobs needs a submitter or admin token; {who}")),
        Need::Admin if caller.role == Role::Admin => None,
        Need::Admin => Some(format!("this needs an admin token; {who}")),
        Need::OwnJob => match job {
            // No such job: the handler answers 404.
            None => None,
            Some(_) if caller.role < Role::Submitter => Some(format!("changing jobs needs a submitter or admin token; {who}")),
            Some((_, owner)) if caller.may_manage(owner) => None,
            Some((id, Some(owner))) => Some(format!("job {id} belongs to {owner}: only its owner or an admin may change it ({who})")),
            Some((id, None)) => Some(format!("job {id} has no owner (submitted to an open farm): only an admin may change it ({who})")),
        },
    }
}

/// Names the caller (401 without a valid token), applies [`need`] (403), then runs the route
/// with the caller in its extensions; every call that is not a read is audited.
pub async fn authorize(State(farm): State<Arc<Farm>>, req: Request, next: Next) -> Response {
    let bearer = credentials::bearer(req.headers().get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()));
    // A worker credential opens the worker endpoint only, whatever the farm's API tokens.
    if bearer.is_some_and(|g| farm.credentials.is_worker_secret(g)) {
        return RequestError::Unauthorized("that is a worker credential; the API needs the API token (--token)").into_response();
    }
    let caller = match farm.access.identify(bearer) {
        Ok(c) => c,
        Err(Unidentified::Missing) => return RequestError::Unauthorized("this farm needs 'Authorization: Bearer <token>'").into_response(),
        Err(Unidentified::Wrong) => return RequestError::Unauthorized("wrong token").into_response(),
    };
    let method = req.method().clone();
    let path = req.uri().path().to_string();
    let route = req.extensions().get::<MatchedPath>().map(|p| p.as_str().to_string()).unwrap_or_default();
    let need = need(&method, &route);
    let (mut parts, body) = req.into_parts();
    let job_id = match need {
        Need::OwnJob => RawPathParams::from_request_parts(&mut parts, &())
            .await
            .ok()
            .and_then(|p| p.iter().find(|(k, _)| *k == "id").map(|(_, v)| v.to_string())),
        _ => None,
    };
    let owner = job_id.as_deref().and_then(|id| farm.sched.job_owner(id));
    let job = job_id.as_deref().zip(owner.as_ref()).map(|(id, o)| (id, o.as_deref()));
    let response = match refusal(&caller, need, job) {
        Some(why) => RequestError::Forbidden(why).into_response(),
        None => {
            let mut req = Request::from_parts(parts, body);
            req.extensions_mut().insert(caller.clone());
            next.run(req).await
        }
    };
    if !is_read(&method) {
        crate::http::audit::record(&farm, &caller, &method, &path, response.status().as_u16()).await;
    }
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every route of the document has a rule, and no route that changes anything is open to viewers.
    #[test]
    fn every_route_has_a_rule_and_changes_are_never_a_viewers() {
        let doc = serde_json::to_value(&crate::http::document().paths).unwrap();
        let mut seen = 0;
        for (path, item) in doc.as_object().unwrap() {
            for m in item.as_object().unwrap().keys() {
                let Ok(method) = m.to_uppercase().parse::<Method>() else { continue };
                let n = need(&method, path);
                if !is_read(&method) {
                    assert_ne!(n, Need::View, "{m} {path}");
                }
                seen += 1;
            }
        }
        assert!(seen > 10, "{seen} routes");
        assert_eq!(need(&Method::POST, "/v1/jobs"), Need::Submit);
        assert_eq!(need(&Method::POST, "/v1/jobs/{id}/cancel"), Need::OwnJob);
        assert_eq!(need(&Method::GET, "/v1/jobs/{id}"), Need::View);
        assert_eq!(need(&Method::POST, "/v1/jobs/{id}/frames/{n}/requeue"), Need::OwnJob);
        assert_eq!(need(&Method::POST, "/v1/workers/{id}/drain"), Need::Admin);
        assert_eq!(need(&Method::GET, "/v1/tokens"), Need::Admin);
        assert_eq!(need(&Method::GET, "/v1/audit"), Need::Admin);
        assert_eq!(need(&Method::GET, "/v1/tokensmith"), Need::View, "a prefix is not a route under it");
        assert_eq!(need(&Method::PUT, "/v1/anything"), Need::Admin);
    }

    #[test]
    fn refusals_say_who_is_refused_and_why() {
        let c = |name: &str, role| Caller { name: Some(name.into()), role };
        let viewer = c("val", Role::Viewer);
        let ann = c("ann", Role::Submitter);
        assert!(refusal(&viewer, Need::View, None).is_none());
        assert!(refusal(&viewer, Need::Submit, None).unwrap().contains("val is a viewer token"));
        assert!(refusal(&ann, Need::Submit, None).is_none());
        assert!(refusal(&ann, Need::OwnJob, Some(("j1", Some("ann")))).is_none());
        let e = refusal(&ann, Need::OwnJob, Some(("j1", Some("bob")))).unwrap();
        assert!(e.contains("job j1 belongs to bob") && e.contains("ann is a submitter token"), "{e}");
        assert!(refusal(&ann, Need::OwnJob, Some(("j1", None))).unwrap().contains("only an admin"));
        assert!(refusal(&viewer, Need::OwnJob, Some(("j1", Some("val")))).is_some(), "a viewer changes no job, not even its own");
        assert!(refusal(&ann, Need::OwnJob, None).is_none(), "no such job: the handler's 404");
        assert!(refusal(&ann, Need::Admin, None).is_some());
        assert!(refusal(&c("root", Role::Admin), Need::OwnJob, Some(("j1", Some("bob")))).is_none());
    }
}
