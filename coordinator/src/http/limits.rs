//! Limits on what one request or one client may hold, each answered with the API's JSON error:
//!
//! - [`head_limits`]: a URI over [`HttpLimits::max_uri_bytes`] is a 414, a head over
//!   [`HttpLimits::max_header_bytes`] or [`HttpLimits::max_headers`] lines a 431 (hyper's own
//!   caps in [`super::server`] sit above these, as the backstop);
//! - [`body_timeout`]: a request body that stops arriving for [`HttpLimits::body_timeout`] is
//!   cut (`tower-http`'s `TimeoutBody`) and answered 408, and the connection is closed;
//! - [`upload_limits`]: per client (peer IP) at most [`HttpLimits::uploads_per_client`]
//!   uploads (`POST /v1/jobs`) at once and [`HttpLimits::upload_rate`] a minute (GCRA, the
//!   `governor` crate, with a burst of [`HttpLimits::upload_burst`]); over either, a 429 with
//!   `Retry-After`. In-flight uploads are counted in a small map rather than by a rate
//!   limiter, since an upload's cost is how long it holds a connection and a parser, not how
//!   often it starts. Both maps forget idle clients, so many addresses cannot grow them
//!   without bound.

use crate::http::error::RequestError;
use crate::limits;
use axum::body::Body;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use governor::clock::Clock;
use governor::{DefaultKeyedRateLimiter, Quota};
use http_body_util::BodyExt;
use std::collections::HashMap;
use std::net::IpAddr;
use std::num::NonZeroU32;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tower_http::timeout::{TimeoutBody, TimeoutError};

/// The route the upload limits apply to.
pub const UPLOAD_ROUTE: &str = "/v1/jobs";

#[derive(Clone, Debug)]
pub struct HttpLimits {
    /// Longest accepted request target (path and query), bytes.
    pub max_uri_bytes: usize,
    /// Largest accepted request head (names, values, two bytes of separator and two of line
    /// end per header), bytes.
    pub max_header_bytes: usize,
    /// Most header lines in one request.
    pub max_headers: usize,
    /// Longest wait for the next piece of a request body.
    pub body_timeout: Duration,
    /// Uploads one client may have in flight (0: no limit).
    pub uploads_per_client: u32,
    /// Uploads one client may start per minute, sustained (0: no limit).
    pub upload_rate: u32,
    /// Uploads one client may start at once above the sustained rate.
    pub upload_burst: u32,
}

impl Default for HttpLimits {
    fn default() -> Self {
        HttpLimits {
            max_uri_bytes: 8 * 1024,
            max_header_bytes: 64 * 1024,
            max_headers: 128,
            body_timeout: Duration::from_secs_f64(limits::DEFAULT_BODY_TIMEOUT_SECS),
            uploads_per_client: limits::DEFAULT_UPLOADS_PER_CLIENT,
            upload_rate: limits::DEFAULT_UPLOAD_RATE,
            upload_burst: limits::DEFAULT_UPLOAD_BURST,
        }
    }
}

/// 414 and 431 in the API's shape, before anything else looks at the request.
pub async fn head_limits(State(l): State<Arc<HttpLimits>>, req: Request, next: Next) -> Response {
    let uri = req.uri().path_and_query().map(|p| p.as_str().len()).unwrap_or(0);
    if uri > l.max_uri_bytes {
        return RequestError::UriTooLong(format!("the request target is {uri} bytes, more than this farm's {}", l.max_uri_bytes))
            .into_response();
    }
    let lines = req.headers().len();
    let bytes: usize = req.headers().iter().map(|(k, v)| k.as_str().len() + v.len() + 4).sum();
    if lines > l.max_headers || bytes > l.max_header_bytes {
        return RequestError::HeadersTooLarge(format!(
            "the request has {lines} header lines in {bytes} bytes; this farm takes at most {} lines and {} bytes",
            l.max_headers, l.max_header_bytes
        ))
        .into_response();
    }
    next.run(req).await
}

/// Cuts a body that stalls; whatever the handler made of the broken body, the answer is 408.
pub async fn body_timeout(State(l): State<Arc<HttpLimits>>, req: Request, next: Next) -> Response {
    let fired = Arc::new(AtomicBool::new(false));
    let flag = fired.clone();
    let (parts, body) = req.into_parts();
    let body = TimeoutBody::new(l.body_timeout, body).map_err(move |e| {
        if e.is::<TimeoutError>() {
            flag.store(true, Ordering::Relaxed);
        }
        e
    });
    let resp = next.run(Request::from_parts(parts, Body::new(body))).await;
    if fired.load(Ordering::Relaxed) {
        return RequestError::Timeout(format!("no part of the request body arrived for {} s", l.body_timeout.as_secs_f64()))
            .into_response();
    }
    resp
}

/// The state of [`upload_limits`].
pub struct UploadLimiter {
    per_client: u32,
    rate: Option<DefaultKeyedRateLimiter<IpAddr>>,
    in_flight: Mutex<HashMap<IpAddr, u32>>,
    checks: AtomicU64,
}

impl UploadLimiter {
    pub fn new(l: &HttpLimits) -> Self {
        let rate = NonZeroU32::new(l.upload_rate).and_then(|per_min| {
            let burst = NonZeroU32::new(l.upload_burst).unwrap_or(NonZeroU32::MIN);
            Quota::with_period(Duration::from_secs(60) / per_min.get()).map(|q| DefaultKeyedRateLimiter::keyed(q.allow_burst(burst)))
        });
        UploadLimiter { per_client: l.uploads_per_client, rate, in_flight: Mutex::new(HashMap::new()), checks: AtomicU64::new(0) }
    }

    /// Takes an in-flight slot and a rate token for `ip`, or says when to come back.
    fn admit(self: &Arc<Self>, ip: IpAddr) -> Result<Option<InFlight>, (String, u64)> {
        let slot = if self.per_client > 0 {
            let mut m = self.in_flight.lock().unwrap();
            let n = m.entry(ip).or_insert(0);
            if *n >= self.per_client {
                return Err((format!("{ip} already has {} uploads in flight, this farm's limit per client", self.per_client), 1));
            }
            *n += 1;
            Some(InFlight { limiter: self.clone(), ip })
        } else {
            None
        };
        if let Some(rate) = &self.rate {
            if self.checks.fetch_add(1, Ordering::Relaxed) % 1024 == 1023 {
                rate.retain_recent();
            }
            if let Err(not_until) = rate.check_key(&ip) {
                let wait = not_until.wait_time_from(rate.clock().now());
                let secs = wait.as_secs() + u64::from(wait.subsec_nanos() > 0);
                return Err((format!("{ip} started more uploads than this farm takes per client and minute"), secs.max(1)));
            }
        }
        // A refusal above dropped `slot`, giving the in-flight count back.
        Ok(slot)
    }
}

/// An upload in flight; dropping it frees the slot (and forgets a client with none left).
struct InFlight {
    limiter: Arc<UploadLimiter>,
    ip: IpAddr,
}

impl Drop for InFlight {
    fn drop(&mut self) {
        let mut m = self.limiter.in_flight.lock().unwrap();
        if let Some(n) = m.get_mut(&self.ip) {
            *n -= 1;
            if *n == 0 {
                m.remove(&self.ip);
            }
        }
    }
}

/// 429 with `Retry-After` for a client over its upload limits. Requests without a peer
/// address (not from [`super::server::serve`]) are not limited.
pub async fn upload_limits(State(limiter): State<Arc<UploadLimiter>>, req: Request, next: Next) -> Response {
    let is_upload = req.method() == Method::POST && req.extensions().get::<MatchedPath>().is_some_and(|p| p.as_str() == UPLOAD_ROUTE);
    let Some(peer) = super::server::peer(&req).filter(|_| is_upload) else {
        return next.run(req).await;
    };
    match limiter.admit(peer.ip()) {
        Ok(slot) => {
            let resp = next.run(req).await;
            drop(slot);
            resp
        }
        Err((message, retry_after)) => {
            tracing::info!(peer = %peer, "upload refused: {message}");
            let mut resp = RequestError::TooManyRequests(message).into_response();
            resp.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(retry_after));
            resp
        }
    }
}
