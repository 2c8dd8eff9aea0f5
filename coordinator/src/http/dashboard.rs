//! The web dashboard at `/`: one HTML page, a script and a style sheet, embedded in the
//! binary (no build step, nothing to install). The script lives on the API: it follows the
//! farm-wide event stream `GET /v1/events` (read with `fetch`, so it can send the token) for
//! the job and worker lists, refreshes the selected job's `preview.png` as tiles land (for a
//! finished `denoise` job the denoised frame next to the raw one, `preview.png?layer=noisy`),
//! and submits, cancels, re-prioritises, pauses, resumes and requeues jobs and drains workers
//! (`dashboard/control.js`) through the same routes as any client.

use crate::farm::Farm;
use crate::http::error::{ApiError, ApiResult, RequestError};
use crate::http::types::ErrorBody;
use axum::extract::Path;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

const INDEX_HTML: &str = include_str!("dashboard/index.html");
const APP_JS: &str = include_str!("dashboard/app.js");
const CONTROL_JS: &str = include_str!("dashboard/control.js");
const STYLE_CSS: &str = include_str!("dashboard/style.css");

/// The page and its files; public (the page asks for the token itself).
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().routes(routes!(index)).routes(routes!(asset))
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

/// The web dashboard (HTML; its scripts ask for the token if the farm has one).
#[utoipa::path(get, path = "/", operation_id = "dashboard", tag = "dashboard", security(()),
    responses((status = 200, description = "HTML.", content_type = "text/html", body = String)))]
async fn index() -> Response {
    file("text/html; charset=utf-8", INDEX_HTML)
}

/// The dashboard's scripts and style sheet. Only these three names are served: the name is
/// never used as a path, so `..` leads nowhere.
#[utoipa::path(get, path = "/dashboard/{file}", operation_id = "dashboardAsset", tag = "dashboard", security(()),
    params(("file" = String, Path, description = "app.js, control.js or style.css.")),
    responses(
        (status = 200, description = "The file.", content((String = "text/javascript"), (String = "text/css"))),
        (status = 404, description = "No such file.", body = ErrorBody),
    ))]
async fn asset(name: Result<Path<String>, axum::extract::rejection::PathRejection>) -> ApiResult<Response> {
    let Path(name) = name.map_err(ApiError::from)?;
    match name.as_str() {
        "app.js" => Ok(file("text/javascript; charset=utf-8", APP_JS)),
        "control.js" => Ok(file("text/javascript; charset=utf-8", CONTROL_JS)),
        "style.css" => Ok(file("text/css; charset=utf-8", STYLE_CSS)),
        _ => Err(RequestError::NoDashboardFile(name).into()),
    }
}
