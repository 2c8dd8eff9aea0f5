//! The one error type of the HTTP API. Handlers fail with a typed [`RequestError`] (what went
//! wrong, `thiserror`), and `From` maps it to an [`ApiError`]: a status, a machine-readable
//! code and a message, answered as `{"error": {"code", "message"}}`. Extractor rejections
//! (path, body, multipart) and the router's fallbacks (unknown route, wrong method) map here
//! too, so no response of this server carries a plain-text error.

use crate::http::types::{ErrorBody, ErrorDetail};
use axum::Json;
use axum::extract::multipart::{MultipartError, MultipartRejection};
use axum::extract::rejection::{BytesRejection, PathRejection};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

/// What went wrong with a request, in the caller's terms.
#[derive(Debug, thiserror::Error)]
pub enum RequestError {
    #[error("no job {0:?}")]
    JobNotFound(String),
    #[error("no API token named {0:?}")]
    TokenNotFound(String),
    #[error("{0}")]
    WorkerNotFound(String),
    #[error("no such route")]
    NoSuchRoute,
    #[error("no dashboard file {0:?} (there are app.js, control.js and style.css)")]
    NoDashboardFile(String),
    #[error("this route does not take {0}")]
    MethodNotAllowed(String),
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    InvalidSettings(String),
    #[error("scene: {0}")]
    InvalidScene(String),
    #[error("{0}")]
    TooLarge(String),
    #[error("{0}")]
    Unauthorized(&'static str),
    /// A known caller whose role or ownership does not allow the request.
    #[error("{0}")]
    Forbidden(String),
    /// The request contradicts the farm's state (a token name taken, the last admin token).
    #[error("{0}")]
    Conflict(String),
    #[error("{0}")]
    Timeout(String),
    #[error("{0}")]
    UriTooLong(String),
    #[error("{0}")]
    HeadersTooLarge(String),
    #[error("{0}")]
    TooManyRequests(String),
    #[error("job {id} is already {state}")]
    AlreadyFinished { id: String, state: &'static str },
    #[error("job {id} is {state} ({:.0}% of tiles done); its result exists once it is done", .progress * 100.0)]
    NotDone { id: String, state: String, progress: f64 },
    #[error("job {id} has no frame {frame} (its frames: {frames})")]
    FrameNotFound { id: String, frame: String, frames: String },
    #[error("frame {frame} of job {id} is {state}; its result exists once it is done")]
    FrameNotDone { id: String, frame: u32, state: String },
    #[error("frame {frame} of job {id} has no finished tile yet; its preview exists once one is")]
    FrameNotStarted { id: String, frame: u32 },
    #[error("{0}")]
    Storage(String),
    /// The data dir is full (ENOSPC, EDQUOT, SQLITE_FULL): 507, so clients can tell it from a bug.
    #[error("{0}")]
    InsufficientStorage(String),
    #[error("cannot make the preview: {0}")]
    Preview(String),
    #[error("{0}")]
    Internal(String),
}

impl RequestError {
    /// The status and the `code` field (documented on [`ErrorDetail::code`]).
    fn status_and_code(&self) -> (StatusCode, &'static str) {
        use RequestError::*;
        match self {
            JobNotFound(_) | TokenNotFound(_) | WorkerNotFound(_) | FrameNotFound { .. } | NoSuchRoute | NoDashboardFile(_) => {
                (StatusCode::NOT_FOUND, "not_found")
            }
            MethodNotAllowed(_) => (StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed"),
            BadRequest(_) => (StatusCode::BAD_REQUEST, "bad_request"),
            InvalidSettings(_) => (StatusCode::UNPROCESSABLE_ENTITY, "invalid_settings"),
            InvalidScene(_) => (StatusCode::UNPROCESSABLE_ENTITY, "invalid_scene"),
            TooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "too_large"),
            Unauthorized(_) => (StatusCode::UNAUTHORIZED, "unauthorized"),
            Forbidden(_) => (StatusCode::FORBIDDEN, "forbidden"),
            Conflict(_) => (StatusCode::CONFLICT, "conflict"),
            Timeout(_) => (StatusCode::REQUEST_TIMEOUT, "timeout"),
            UriTooLong(_) => (StatusCode::URI_TOO_LONG, "uri_too_long"),
            HeadersTooLarge(_) => (StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE, "headers_too_large"),
            TooManyRequests(_) => (StatusCode::TOO_MANY_REQUESTS, "too_many_requests"),
            AlreadyFinished { .. } => (StatusCode::CONFLICT, "already_finished"),
            NotDone { .. } | FrameNotDone { .. } | FrameNotStarted { .. } => (StatusCode::CONFLICT, "not_done"),
            Storage(_) => (StatusCode::INTERNAL_SERVER_ERROR, "storage"),
            InsufficientStorage(_) => (StatusCode::INSUFFICIENT_STORAGE, "insufficient_storage"),
            Preview(_) => (StatusCode::INTERNAL_SERVER_ERROR, "preview"),
            Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
        }
    }
}

impl RequestError {
    /// A store failure while doing `what`: 507 if the data dir is full, else 500.
    pub fn storage(what: &str, e: &crate::store::StoreError) -> RequestError {
        if e.is_disk_full() {
            RequestError::InsufficientStorage(format!("{what}: the data dir is full ({e}); free space there and retry"))
        } else {
            RequestError::Storage(format!("{what}: {e}"))
        }
    }
}

/// An error response: status, code and message.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

pub type ApiResult<T> = Result<T, ApiError>;

impl From<RequestError> for ApiError {
    fn from(e: RequestError) -> Self {
        let (status, code) = e.status_and_code();
        ApiError { status, code, message: e.to_string() }
    }
}

impl ApiError {
    /// A multipart body that cannot be read: over the body limit (413) or malformed (400).
    pub fn multipart(e: MultipartError, limit: usize) -> Self {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            RequestError::TooLarge(format!("the upload exceeds this farm's limit of {limit} bytes (--max-upload-mb)")).into()
        } else {
            RequestError::BadRequest(format!("cannot read the multipart body: {}", e.body_text())).into()
        }
    }
}

/// A rejection keeps its status (400, 413, 415, …) but answers in the API's shape.
fn rejection(status: StatusCode, text: String) -> ApiError {
    let code = match status {
        StatusCode::PAYLOAD_TOO_LARGE => "too_large",
        s if s.is_server_error() => "internal",
        _ => "bad_request",
    };
    ApiError { status, code, message: text }
}

impl From<PathRejection> for ApiError {
    fn from(r: PathRejection) -> Self {
        rejection(r.status(), r.body_text())
    }
}

impl From<BytesRejection> for ApiError {
    fn from(r: BytesRejection) -> Self {
        rejection(r.status(), format!("cannot read the body: {}", r.body_text()))
    }
}

impl From<MultipartRejection> for ApiError {
    fn from(r: MultipartRejection) -> Self {
        rejection(r.status(), format!("the body must be multipart/form-data with a 'scene' part: {}", r.body_text()))
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = ErrorBody { error: ErrorDetail { code: self.code.to_string(), message: self.message } };
        let mut resp = (self.status, Json(body)).into_response();
        // These answer before the request body was read; the server then drops the
        // connection, so tell the client not to reuse it for its next request.
        // Likewise after a head refused as too large, a body cut for stalling, an upload
        // refused for its client's rate, or a call refused by role or ownership.
        if matches!(
            self.status,
            StatusCode::UNAUTHORIZED
                | StatusCode::FORBIDDEN
                | StatusCode::PAYLOAD_TOO_LARGE
                | StatusCode::BAD_REQUEST
                | StatusCode::REQUEST_TIMEOUT
                | StatusCode::URI_TOO_LONG
                | StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE
                | StatusCode::TOO_MANY_REQUESTS
        ) {
            resp.headers_mut().insert(header::CONNECTION, header::HeaderValue::from_static("close"));
        }
        resp
    }
}

impl IntoResponse for RequestError {
    fn into_response(self) -> Response {
        ApiError::from(self).into_response()
    }
}

impl From<crate::scheduler::SchedulerError> for RequestError {
    fn from(e: crate::scheduler::SchedulerError) -> Self {
        use crate::scheduler::SchedulerError;
        match e {
            SchedulerError::NotFound(id) => RequestError::JobNotFound(id),
            SchedulerError::AlreadyFinished { id, state } => RequestError::AlreadyFinished { id, state: state.name() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_error_maps_to_its_status_and_code() {
        let cases: Vec<(RequestError, u16, &str)> = vec![
            (RequestError::JobNotFound("x".into()), 404, "not_found"),
            (RequestError::NoSuchRoute, 404, "not_found"),
            (RequestError::NoDashboardFile("x".into()), 404, "not_found"),
            (RequestError::MethodNotAllowed("PUT".into()), 405, "method_not_allowed"),
            (RequestError::BadRequest("b".into()), 400, "bad_request"),
            (RequestError::InvalidSettings("s".into()), 422, "invalid_settings"),
            (RequestError::InvalidScene("s".into()), 422, "invalid_scene"),
            (RequestError::TooLarge("t".into()), 413, "too_large"),
            (RequestError::Unauthorized("u"), 401, "unauthorized"),
            (RequestError::Forbidden("f".into()), 403, "forbidden"),
            (RequestError::Conflict("c".into()), 409, "conflict"),
            (RequestError::Timeout("t".into()), 408, "timeout"),
            (RequestError::UriTooLong("u".into()), 414, "uri_too_long"),
            (RequestError::HeadersTooLarge("h".into()), 431, "headers_too_large"),
            (RequestError::TooManyRequests("r".into()), 429, "too_many_requests"),
            (RequestError::AlreadyFinished { id: "j".into(), state: "done" }, 409, "already_finished"),
            (RequestError::NotDone { id: "j".into(), state: "running".into(), progress: 0.25 }, 409, "not_done"),
            (RequestError::Storage("s".into()), 500, "storage"),
            (RequestError::InsufficientStorage("s".into()), 507, "insufficient_storage"),
            (RequestError::Preview("p".into()), 500, "preview"),
            (RequestError::Internal("i".into()), 500, "internal"),
        ];
        for (e, status, code) in cases {
            let a = ApiError::from(e);
            assert_eq!((a.status.as_u16(), a.code), (status, code), "{}", a.message);
        }
        let a = ApiError::from(RequestError::NotDone { id: "j".into(), state: "running".into(), progress: 0.25 });
        assert_eq!(a.message, "job j is running (25% of tiles done); its result exists once it is done");
        assert_eq!(ApiError::from(RequestError::JobNotFound("nope".into())).message, "no job \"nope\"");
    }
}
