//! Fetching a scene's bytes from the coordinator (over either [`Link`]): `StreamScene`'s chunks, in order, into one
//! buffer sized from the first chunk, hashed as they arrive and checked against the sha256
//! the scene is named by.
//!
//! The bytes are kept in memory rather than in a cache file: the glTF loader parses from a
//! slice, and without memory-mapping (the workspace denies `unsafe`) a file would only be
//! read back into the same buffer. Sizing the buffer once from `total_size` keeps the peak at
//! the file's size (no doubling growth), where the old single `GetScene` message held the
//! encoded message and its decoded copy at once.

use crate::link::Link;
use futures::StreamExt;
use sha2::{Digest, Sha256};

/// The largest scene a worker accepts: what `total_size` may claim before anything is
/// allocated (a corrupt or hostile first chunk must not make it reserve unbounded memory).
pub const MAX_SCENE_BYTES: u64 = 64 << 30;

/// Fetches scene `hash` and checks its sha256; the error is the message the coordinator
/// records for the tile.
pub async fn fetch(link: &Link, hash: &str) -> Result<Vec<u8>, String> {
    let fail = |m: String| format!("cannot fetch scene {hash}: {m}");
    let mut stream = link.stream_scene(hash).await.map_err(|e| fail(e.message().to_string()))?;
    let mut bytes: Vec<u8> = Vec::new();
    let mut total: Option<u64> = None;
    let mut hasher = Sha256::new();
    while let Some(chunk) = stream.next().await.transpose().map_err(|e| fail(e.message().to_string()))? {
        let size = *total.get_or_insert(chunk.total_size);
        if chunk.total_size != size {
            return Err(fail(format!("the size changed from {size} to {} mid-transfer", chunk.total_size)));
        }
        if size > MAX_SCENE_BYTES {
            return Err(fail(format!("it is {size} bytes, more than a worker accepts ({MAX_SCENE_BYTES})")));
        }
        if bytes.capacity() == 0 {
            bytes.try_reserve_exact(size as usize).map_err(|e| fail(format!("cannot hold {size} bytes: {e}")))?;
        }
        if chunk.offset != bytes.len() as u64 || bytes.len() as u64 + chunk.data.len() as u64 > size {
            return Err(fail(format!(
                "chunk at {} of {} bytes does not follow byte {} of {size}",
                chunk.offset,
                chunk.data.len(),
                bytes.len()
            )));
        }
        hasher.update(&chunk.data);
        bytes.extend_from_slice(&chunk.data);
    }
    let size = total.unwrap_or(0);
    if bytes.len() as u64 != size {
        return Err(fail(format!("the stream ended at byte {} of {size}", bytes.len())));
    }
    let got = hex::encode(hasher.finalize());
    if got != hash {
        return Err(format!("scene {hash} arrived with hash {got}"));
    }
    Ok(bytes)
}
