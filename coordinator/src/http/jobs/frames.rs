//! The frame routes of a job of several frames: one frame's EXR and its preview (so far, like
//! the job's), and the tar of every frame that `GET /v1/jobs/{id}/result` answers with for
//! such a job.
//!
//! The tar is written by the `tar` crate (ustar headers, names, sizes, padding) on a blocking
//! thread into a channel that the response streams from, so frames are never all in memory.

use crate::farm::Farm;
use crate::http::error::{ApiError, ApiResult, RequestError};
use crate::http::types::{Binary, ErrorBody};
use crate::scheduler::FrameLookup;
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::sync::mpsc;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// The frame routes (behind the token check, like the other job routes).
pub fn routes() -> OpenApiRouter<Arc<Farm>> {
    OpenApiRouter::new().routes(routes!(frame_result)).routes(routes!(frame_preview))
}

/// Frame `n` of job `id`: (slot, whether written, state, file), or the 404 naming the job's frames.
fn lookup(farm: &Farm, id: &str, n: &str) -> ApiResult<(usize, bool, &'static str, PathBuf)> {
    let not_in = |frames: String| ApiError::from(RequestError::FrameNotFound { id: id.to_string(), frame: n.to_string(), frames });
    let frame: u32 = n.parse().map_err(|_| not_in("frame numbers are non-negative integers".into()))?;
    match farm.sched.frame_lookup(id, frame) {
        FrameLookup::NoJob => Err(RequestError::JobNotFound(id.to_string()).into()),
        FrameLookup::NotInJob(frames) => {
            let list: Vec<String> = frames.iter().map(|f| f.map_or("the rest pose".to_string(), |f| f.to_string())).collect();
            Err(not_in(list.join(", ")))
        }
        FrameLookup::Found { slot, written, state, out } => Ok((slot, written, state, out)),
    }
}

/// Frame `n` of job `id` once it is written: (slot, file); else the 404 or the 409.
fn written_frame(farm: &Farm, id: &str, n: &str) -> ApiResult<(usize, PathBuf)> {
    let (slot, written, state, out) = lookup(farm, id, n)?;
    if !written {
        return Err(RequestError::FrameNotDone { id: id.to_string(), frame: n.parse().unwrap_or(0), state: state.to_string() }.into());
    }
    Ok((slot, out))
}

/// One finished frame: the linear EXR `hemifarm render --frame N` writes with the same settings.
#[utoipa::path(get, path = "/v1/jobs/{id}/frames/{n}/result", operation_id = "getFrameResult", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs."),
           ("n" = u32, Path, description = "A frame number of the job's frames.")),
    responses(
        (status = 200, description = "The frame's EXR.", content_type = "image/x-exr", body = Binary),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job, or the job does not render this frame.", body = ErrorBody),
        (status = 409, description = "The frame is not finished yet.", body = ErrorBody),
        (status = 500, description = "The stored frame fails its checksum: the job runs again to stitch it anew.", body = ErrorBody),
    ))]
async fn frame_result(State(farm): State<Arc<Farm>>, Path((id, n)): Path<(String, String)>) -> ApiResult<Response> {
    let (_, out) = written_frame(&farm, &id, &n)?;
    super::verify_stored(&farm, &id, &out).await?;
    let name = out.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
    super::exr_download(&out, &format!("{id}_{name}")).await
}

/// One frame tone-mapped to sRGB, as far as it is: its finished tiles stitched in place (the
/// rest black), the written frame once it is done (denoised, for a `denoise` job) — what the
/// job's preview is for its current frame, so the dashboard's frame strip can show every frame.
#[utoipa::path(get, path = "/v1/jobs/{id}/frames/{n}/preview.png", operation_id = "getFramePreview", tag = "jobs",
    params(("id" = String, Path, description = "The job id returned by POST /v1/jobs."),
           ("n" = u32, Path, description = "A frame number of the job's frames.")),
    responses(
        (status = 200, description = "A PNG.", content_type = "image/png", body = Binary),
        (status = 401, description = "Missing or wrong token.", body = ErrorBody),
        (status = 404, description = "No such job, or the job does not render this frame.", body = ErrorBody),
        (status = 409, description = "The frame has no finished tile yet.", body = ErrorBody),
    ))]
async fn frame_preview(State(farm): State<Arc<Farm>>, Path((id, n)): Path<(String, String)>) -> ApiResult<Response> {
    let (slot, _, state, _) = lookup(&farm, &id, &n)?;
    if state == "queued" {
        return Err(RequestError::FrameNotStarted { id, frame: n.parse().unwrap_or(0) }.into());
    }
    let input = farm.sched.preview_input(&id, Some(slot)).ok_or_else(|| RequestError::JobNotFound(id.clone()))?;
    crate::http::preview::frame_png(input, crate::http::preview::PreviewLayer::Beauty).await
}

/// Chunks written by the tar builder, sent to the response as they fill.
struct ChannelWriter(mpsc::Sender<std::io::Result<Vec<u8>>>);

impl Write for ChannelWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.blocking_send(Ok(buf.to_vec())).map_err(|_| std::io::Error::new(std::io::ErrorKind::BrokenPipe, "the client went away"))?;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A tar of the frames' EXRs (`frame_####.exr`), streamed as it is written.
pub(crate) fn tar_response(id: &str, frames: Vec<(Option<u32>, PathBuf)>) -> Response {
    let (tx, rx) = mpsc::channel::<std::io::Result<Vec<u8>>>(4);
    let err_tx = tx.clone();
    tokio::task::spawn_blocking(move || {
        let write = || -> std::io::Result<()> {
            let mut b = tar::Builder::new(std::io::BufWriter::with_capacity(1 << 20, ChannelWriter(tx)));
            b.mode(tar::HeaderMode::Deterministic);
            for (_, path) in &frames {
                let name = path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
                b.append_path_with_name(path, &name)?;
            }
            b.into_inner()?.flush()
        };
        if let Err(e) = write() {
            // The stream ends with an error, so the client sees a broken download, not a short tar.
            let _ = err_tx.blocking_send(Err(e));
        }
    });
    (
        [
            (header::CONTENT_TYPE, "application/x-tar".to_string()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{id}.tar\"")),
        ],
        Body::from_stream(tokio_stream::wrappers::ReceiverStream::new(rx)),
    )
        .into_response()
}
