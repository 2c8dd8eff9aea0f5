//! The web dashboard at `/`: one HTML page, a script and a style sheet, embedded in the
//! binary (no build step, nothing to install). The script lives on the API: it follows the
//! farm-wide event stream `GET /v1/events` (read with `fetch`, so it can send the token) for
//! the job and worker lists, refreshes the selected job's `preview.png` as tiles land, and
//! submits, cancels and re-prioritises jobs through the same routes as any client.

use crate::farm::Farm;
use axum::Router;
use axum::extract::Path;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use std::sync::Arc;

const INDEX_HTML: &str = include_str!("dashboard/index.html");
const APP_JS: &str = include_str!("dashboard/app.js");
const STYLE_CSS: &str = include_str!("dashboard/style.css");

pub fn routes() -> Router<Arc<Farm>> {
    Router::new().route("/", get(index)).route("/dashboard/{file}", get(asset))
}

fn file(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            // Small files; always revalidate so an upgraded coordinator serves its own script.
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

async fn index() -> Response {
    file("text/html; charset=utf-8", INDEX_HTML)
}

async fn asset(Path(name): Path<String>) -> Response {
    match name.as_str() {
        "app.js" => file("text/javascript; charset=utf-8", APP_JS),
        "style.css" => file("text/css; charset=utf-8", STYLE_CSS),
        _ => crate::http::jobs::ApiError::new(StatusCode::NOT_FOUND, "not_found", "no such route").into_response(),
    }
}
