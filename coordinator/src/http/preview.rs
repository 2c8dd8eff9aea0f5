//! `GET /v1/jobs/{id}/preview.png[?layer=beauty|noisy]`: a job's frame tone-mapped to sRGB.
//!
//! The beauty is what the result EXR's R, G, B will be: the tiles finished so far stitched in
//! place (the rest black), and for a finished `denoise` job the denoised frame, read from the
//! result (denoising again per request would cost seconds). `noisy` is the raw frame stitched
//! from the tiles — for a denoised job exactly the result's `noisy.R/G/B` — so the dashboard can
//! show both side by side. For a job without `denoise` the two layers are the same image.

use crate::farm::Farm;
use crate::http::JobId;
use crate::http::error::{ApiResult, RequestError};
use crate::http::types::{Binary, ErrorBody};
use crate::stitch::StitchInput;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::sync::Arc;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().routes(routes!(preview))
}

/// Which image of the frame a preview shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum PreviewLayer {
    /// R, G, B of the result: denoised once a `denoise` job is done.
    #[default]
    Beauty,
    /// The raw beauty (before denoising): the result's `noisy.R/G/B` for a denoised job.
    Noisy,
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct PreviewQuery {
    /// `beauty` (the default) or `noisy`.
    #[param(inline)]
    #[serde(default)]
    pub layer: PreviewLayer,
}

/// The frame so far, tone-mapped to sRGB: finished tiles in place, the rest black; a finished
/// `denoise` job's beauty is the denoised frame and `layer=noisy` its raw one.
#[utoipa::path(get, path = "/v1/jobs/{id}/preview.png", operation_id = "getPreview", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs."), PreviewQuery),
    responses(
        (status = 200, description = "A PNG.", content_type = "image/png", body = Binary),
        (status = 400, description = "An unknown query parameter or layer.", body = ErrorBody),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job.", body = ErrorBody),
    ))]
async fn preview(
    State(farm): State<Arc<Farm>>,
    JobId(id): JobId,
    query: Result<Query<PreviewQuery>, QueryRejection>,
) -> ApiResult<Response> {
    let Query(q) = query.map_err(|e| RequestError::BadRequest(format!("{}; layer is beauty or noisy", e.body_text())))?;
    let input = farm.sched.preview_input(&id, None).ok_or_else(|| RequestError::JobNotFound(id.clone()))?;
    frame_png(input, q.layer).await
}

/// The PNG of the (one) frame of `input` in `layer`, made off the async threads: a denoised
/// frame's beauty comes from its written file once there is one.
pub(crate) async fn frame_png(input: StitchInput, layer: PreviewLayer) -> ApiResult<Response> {
    let written = input.frames.first().is_some_and(|f| f.out.exists());
    let from_file = layer == PreviewLayer::Beauty && input.settings.denoise && written;
    let png = tokio::task::spawn_blocking(move || crate::stitch::preview_png(&input, from_file))
        .await
        .map_err(|_| RequestError::Internal("preview panicked".into()))?
        .map_err(RequestError::Preview)?;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}
