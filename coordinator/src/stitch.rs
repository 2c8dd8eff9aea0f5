//! Stitching: finished tiles (from `tiles.bin`) into one film, the same film `hemifarm render`
//! builds ([`Film::blit`] over the same channels), written as EXR atomically.

use crate::store::check_tile;
use hemifarm_render::Rect;
use hemifarm_render::film::{Film, FilmError};
use hemifarm_render::settings::Method;
use hemifarm_render::tile::channel_names;
use hemifarm_render::wire::decode_film;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A job's finished tiles and where their pixels are.
#[derive(Clone, Debug)]
pub struct StitchInput {
    pub width: u32,
    pub height: u32,
    pub method: Method,
    pub rects: Arc<Vec<Rect>>,
    /// (tile index, offset, length, checksum) in `tiles_path`.
    pub tiles: Vec<(u32, u64, u32, Option<u32>)>,
    pub tiles_path: PathBuf,
}

/// Why a frame could not be stitched.
#[derive(Debug, thiserror::Error)]
pub enum StitchError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("tile {0} is outside the job")]
    OutsideJob(u32),
    #[error("tile {idx}: {message}")]
    Decode { idx: u32, message: String },
    /// Stored tiles whose bytes are missing or wrong: they are rendered again, never stitched.
    #[error("{path}: {} stored tile(s) fail verification (tile {}: {first})", .tiles.len(), .tiles[0])]
    Damaged { path: String, tiles: Vec<u32>, first: String },
    #[error("{done} of {total} tiles are finished")]
    Unfinished { done: usize, total: usize },
    #[error("{path}: {source}")]
    Exr { path: String, source: FilmError },
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StitchError + '_ {
    move |source| StitchError::Io { path: path.display().to_string(), source }
}

/// The frame with every listed tile in place (missing tiles stay zero).
pub fn assemble(input: &StitchInput) -> Result<Film, StitchError> {
    let names = channel_names(input.method);
    let mut film = Film::new(Rect { x: 0, y: 0, w: input.width, h: input.height }, &names);
    if input.tiles.is_empty() {
        return Ok(film);
    }
    let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let path = input.tiles_path.display().to_string();
    let damaged_all =
        |why: String| StitchError::Damaged { path: path.clone(), tiles: input.tiles.iter().map(|t| t.0).collect(), first: why };
    // A missing file loses every tile in it: all of them are rendered again.
    let file = std::fs::File::open(&input.tiles_path).map_err(|e| damaged_all(format!("cannot open the file: {e}")))?;
    let file_len = file.metadata().map_err(io(&input.tiles_path))?.len();
    let (mut bad, mut first) = (Vec::new(), None);
    for &(idx, offset, len, crc) in &input.tiles {
        let rect = *input.rects.get(idx as usize).ok_or(StitchError::OutsideJob(idx))?;
        match check_tile(&file, file_len, offset, len, crc) {
            Ok(bytes) => {
                let tile = decode_film(rect, &names, &bytes).map_err(|message| StitchError::Decode { idx, message })?;
                film.blit(&tile);
            }
            Err(why) => {
                first.get_or_insert(why);
                bad.push(idx);
            }
        }
    }
    match first {
        None => Ok(film),
        Some(first) => Err(StitchError::Damaged { path, tiles: bad, first }),
    }
}

/// Assembles the whole frame and writes it to `out` via a temporary file and a rename, so a
/// reader (or a crash) never sees half an EXR.
pub fn write_result(input: &StitchInput, out: &Path) -> Result<(), StitchError> {
    if input.tiles.len() != input.rects.len() {
        return Err(StitchError::Unfinished { done: input.tiles.len(), total: input.rects.len() });
    }
    let film = assemble(input)?;
    let tmp = out.with_file_name("result.partial.exr");
    film.write_exr(&tmp).map_err(|source| StitchError::Exr { path: tmp.display().to_string(), source })?;
    std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(io(&tmp))?;
    // The checksum first: a crash before the rename leaves a checksum the old file fails.
    crate::store::write_result_sum(&tmp, out)?;
    std::fs::rename(&tmp, out).map_err(io(out))?;
    if let Some(dir) = out.parent() {
        crate::store::sync_dir(dir)?;
    }
    Ok(())
}
