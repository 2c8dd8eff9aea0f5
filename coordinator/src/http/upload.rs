//! Reading a job submission's multipart body without holding the scene in memory.
//!
//! The `scene` part streams to a temporary file in the store's upload folder while its sha256
//! is computed, and is refused with the JSON 413 the moment it passes `--max-upload-mb` (the
//! body limit has 1 MiB of slack for the settings part and the framing, so the handler's own
//! count is what enforces the scene's limit). Each upload gets its own uniquely named
//! temporary file (`tempfile`), so any number of concurrent uploads of the same scene never
//! write to one file; the first to finish is renamed into place by its hash and the others
//! find it there ([`crate::store::Store::put_scene_file`]). A request that fails or is dropped
//! midway deletes its temporary file. Tested end to end in `tests/tests/farm_big_scene.rs`.

use crate::http::error::{ApiError, ApiResult, RequestError};
use axum::extract::Multipart;
use sha2::{Digest, Sha256};
use std::path::Path;
use tokio::io::AsyncWriteExt;

/// A scene written to a temporary file, hashed, not yet stored.
#[derive(Debug)]
pub struct StagedScene {
    pub file: tempfile::NamedTempFile,
    /// The file's sha256, lower-case hex (its name in the store).
    pub hash: String,
    pub len: u64,
}

/// The parts of a submission.
#[derive(Debug, Default)]
pub struct Upload {
    pub scene: Option<StagedScene>,
    pub settings: Option<Vec<u8>>,
}

/// Largest `settings` part: it is a small JSON object; the body limit's slack is 1 MiB.
const MAX_SETTINGS_BYTES: usize = 1 << 20;

/// Reads every part of `form`; the scene goes to a temporary file in `dir`.
pub async fn read_form(mut form: Multipart, dir: &Path, limit: usize) -> ApiResult<Upload> {
    let mut upload = Upload::default();
    while let Some(mut field) = form.next_field().await.map_err(|e| ApiError::multipart(e, limit))? {
        let name = field.name().unwrap_or("").to_string();
        match name.as_str() {
            "scene" => {
                // A second scene part replaces the first (as it did when parts were buffered);
                // the first one's temporary file is deleted when it is dropped here.
                upload.scene = Some(stage_scene(&mut field, dir, limit).await?);
            }
            "settings" => {
                let mut buf = Vec::new();
                while let Some(chunk) = field.chunk().await.map_err(|e| ApiError::multipart(e, limit))? {
                    if buf.len() + chunk.len() > MAX_SETTINGS_BYTES {
                        return Err(RequestError::TooLarge(format!("the settings part exceeds {MAX_SETTINGS_BYTES} bytes")).into());
                    }
                    buf.extend_from_slice(&chunk);
                }
                upload.settings = Some(buf);
            }
            other => {
                return Err(RequestError::BadRequest(format!(
                    "unknown part {other:?}: the parts are 'scene' (.gltf or .glb) and 'settings' (JSON)"
                ))
                .into());
            }
        }
    }
    Ok(upload)
}

async fn stage_scene(field: &mut axum::extract::multipart::Field<'_>, dir: &Path, limit: usize) -> ApiResult<StagedScene> {
    // A full data dir is a 507 (the client can retry elsewhere or later), anything else a 500.
    let storage = |what: &str, e: std::io::Error| {
        let full = matches!(e.kind(), std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded);
        ApiError::from(if full {
            RequestError::InsufficientStorage(format!("cannot {what} the upload: the data dir is full ({e}); free space there and retry"))
        } else {
            RequestError::Storage(format!("cannot {what} the upload: {e}"))
        })
    };
    let file = tempfile::Builder::new().prefix(".upload-").suffix(".tmp").tempfile_in(dir).map_err(|e| storage("stage", e))?;
    let mut out = tokio::io::BufWriter::with_capacity(1 << 20, tokio::fs::File::from_std(file.reopen().map_err(|e| storage("stage", e))?));
    let mut hasher = Sha256::new();
    let mut len: u64 = 0;
    while let Some(chunk) = field.chunk().await.map_err(|e| ApiError::multipart(e, limit))? {
        len += chunk.len() as u64;
        if len > limit as u64 {
            return Err(RequestError::TooLarge(format!("the scene is more than {limit} bytes, this farm's limit (--max-upload-mb)")).into());
        }
        hasher.update(&chunk);
        out.write_all(&chunk).await.map_err(|e| storage("write", e))?;
    }
    out.flush().await.map_err(|e| storage("write", e))?;
    Ok(StagedScene { file, hash: hex::encode(hasher.finalize()), len })
}
