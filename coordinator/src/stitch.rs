//! Stitching: finished tiles (from `tiles.bin`) into one film, the same film `hemifarm render`
//! builds ([`Film::blit`] over the same channels), written as EXR atomically.

use crate::store::read_tile;
use hemifarm_render::Rect;
use hemifarm_render::film::{Film, FilmError};
use hemifarm_render::settings::{Method, RenderSettings};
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
    /// (tile index, offset, length) in `tiles_path`.
    pub tiles: Vec<(u32, u64, u32)>,
    pub tiles_path: PathBuf,
    /// The job's settings, for what happens to the whole frame ([`crate::denoise::finish_film`]).
    pub settings: RenderSettings,
}

/// Why a frame could not be stitched.
#[derive(Debug, thiserror::Error)]
pub enum StitchError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path} tile {idx}: {source}")]
    ReadTile { path: String, idx: u32, source: std::io::Error },
    #[error("tile {0} is outside the job")]
    OutsideJob(u32),
    #[error("tile {idx}: {message}")]
    Decode { idx: u32, message: String },
    #[error("{done} of {total} tiles are finished")]
    Unfinished { done: usize, total: usize },
    #[error("{path}: {source}")]
    Exr { path: String, source: FilmError },
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    #[error("denoise: {0}")]
    Denoise(#[from] hemifarm_render::denoise::DenoiseError),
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
    let file = std::fs::File::open(&input.tiles_path).map_err(io(&input.tiles_path))?;
    for &(idx, offset, len) in &input.tiles {
        let rect = *input.rects.get(idx as usize).ok_or(StitchError::OutsideJob(idx))?;
        let bytes = read_tile(&file, offset, len).map_err(|source| StitchError::ReadTile {
            path: input.tiles_path.display().to_string(),
            idx,
            source,
        })?;
        let tile = decode_film(rect, &names, &bytes).map_err(|message| StitchError::Decode { idx, message })?;
        film.blit(&tile);
    }
    Ok(film)
}

/// Assembles the whole frame and writes it to `out` via a temporary file and a rename, so a
/// reader (or a crash) never sees half an EXR.
pub fn write_result(input: &StitchInput, out: &Path) -> Result<(), StitchError> {
    if input.tiles.len() != input.rects.len() {
        return Err(StitchError::Unfinished { done: input.tiles.len(), total: input.rects.len() });
    }
    let mut film = assemble(input)?;
    crate::denoise::finish_film(&mut film, &input.settings)?;
    let tmp = out.with_file_name("result.partial.exr");
    film.write_exr(&tmp).map_err(|source| StitchError::Exr { path: tmp.display().to_string(), source })?;
    std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(io(&tmp))?;
    std::fs::rename(&tmp, out).map_err(io(out))?;
    if let Some(dir) = out.parent() {
        crate::store::sync_dir(dir)?;
    }
    Ok(())
}
