//! Stitching: finished tiles (from `tiles.bin`) into one film, the same film `hemifarm render`
//! builds ([`Film::blit`] over the same channels), written as EXR atomically.

use crate::store::read_tile;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use hemifarm_render::film::Film;
use hemifarm_render::wire::decode_film;
use hemifarm_render::settings::Method;
use hemifarm_render::Rect;
use hemifarm_render::tile::channel_names;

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
}

/// The frame with every listed tile in place (missing tiles stay zero).
pub fn assemble(input: &StitchInput) -> Result<Film, String> {
    let names = channel_names(input.method);
    let mut film = Film::new(Rect { x: 0, y: 0, w: input.width, h: input.height }, &names);
    if input.tiles.is_empty() {
        return Ok(film);
    }
    let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let file = std::fs::File::open(&input.tiles_path).map_err(|e| format!("{}: {e}", input.tiles_path.display()))?;
    for &(idx, offset, len) in &input.tiles {
        let rect = *input.rects.get(idx as usize).ok_or_else(|| format!("tile {idx} is outside the job"))?;
        let bytes = read_tile(&file, offset, len).map_err(|e| format!("{} tile {idx}: {e}", input.tiles_path.display()))?;
        let tile = decode_film(rect, &names, &bytes).map_err(|e| format!("tile {idx}: {e}"))?;
        film.blit(&tile);
    }
    Ok(film)
}

/// Assembles the whole frame and writes it to `out` via a temporary file and a rename, so a
/// reader (or a crash) never sees half an EXR.
pub fn write_result(input: &StitchInput, out: &Path) -> Result<(), String> {
    if input.tiles.len() != input.rects.len() {
        return Err(format!("{} of {} tiles are finished", input.tiles.len(), input.rects.len()));
    }
    let film = assemble(input)?;
    let tmp = out.with_file_name("result.partial.exr");
    film.write_exr(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, out).map_err(|e| format!("{}: {e}", out.display()))?;
    if let Some(dir) = out.parent() {
        crate::store::sync_dir(dir).map_err(|e| e.to_string())?;
    }
    Ok(())
}
