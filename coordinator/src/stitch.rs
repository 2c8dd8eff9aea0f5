//! Stitching: a frame's finished tiles (from `tiles.bin`) into one film, the same film
//! `hemifarm render --frame N [--passes P]` builds — one pass blitted ([`Film::blit`] over the
//! same channels), or with passes the [`PassAccumulator`] fed pass by pass, giving the mean
//! and its `variance` and `passes` channels — written as EXR atomically, one file per frame.

use crate::store::check_tile;
use hemifarm_render::Rect;
use hemifarm_render::film::{Film, FilmError};
use hemifarm_render::passes::{BIAS_CHANNELS, PassAccumulator};
use hemifarm_render::settings::{Method, RenderSettings};
use hemifarm_render::tile::channel_names;
use hemifarm_render::wire::decode_film;
use std::path::{Path, PathBuf};

/// Frames of a job to stitch (or to preview), and where their tiles' pixels are.
#[derive(Clone, Debug)]
pub struct StitchInput {
    pub width: u32,
    pub height: u32,
    pub method: Method,
    /// The job's settings, for what happens to the whole frame ([`crate::denoise::finish_film`]).
    pub settings: RenderSettings,
    /// Frames are the passes' mean with `variance`/`passes` channels, not one pass blitted.
    pub progressive: bool,
    pub frames: Vec<FrameInput>,
    pub tiles_path: PathBuf,
}

/// One frame's finished tiles, in plan order (pass after pass).
#[derive(Clone, Debug)]
pub struct FrameInput {
    /// Position of the frame in the job's frame list.
    pub slot: u32,
    pub frame: Option<u32>,
    pub tiles: Vec<StitchTile>,
    /// Work items the frame has in all (stitching refuses a frame with fewer finished).
    pub total: usize,
    /// Where the finished frame is written.
    pub out: PathBuf,
}

/// A finished tile: its work index, pass, rectangle and where its pixels are in `tiles_path`
/// (with the checksum they must match: `None` for a row stored before checksums existed,
/// which is never trusted).
#[derive(Clone, Copy, Debug)]
pub struct StitchTile {
    pub idx: u32,
    pub pass: u32,
    pub rect: Rect,
    pub offset: u64,
    pub len: u32,
    pub crc: Option<u32>,
}

/// What stitching produced for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Stitched {
    pub slot: u32,
    pub estimated_relmse: Option<f64>,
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
    #[error("denoise: {0}")]
    Denoise(#[from] hemifarm_render::denoise::DenoiseError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StitchError + '_ {
    move |source| StitchError::Io { path: path.display().to_string(), source }
}

/// The frame with every listed tile in place (missing tiles stay zero; with passes, pixels no
/// pass covered yet stay zero), and its estimated relMSE when progressive.
pub fn assemble_frame(input: &StitchInput, frame: &FrameInput) -> Result<(Film, Option<f64>), StitchError> {
    let names = channel_names(input.method);
    let full = Rect { x: 0, y: 0, w: input.width, h: input.height };
    let mut acc = input.progressive.then(|| PassAccumulator::new(full, &names));
    let mut film = Film::new(full, &names);
    read_tiles(&input.tiles_path, input.method, &frame.tiles, |tile| match &mut acc {
        Some(acc) => acc.add(&tile),
        None => film.blit(&tile),
    })?;
    Ok(match acc {
        Some(acc) => (acc.film(), acc.estimated_relmse()),
        None => (film.without(&BIAS_CHANNELS), None),
    })
}

/// Reads, checks and decodes each of `tiles` from `tiles_path` and hands it to `each`, pass
/// by pass as `render_frame` adds them (each pixel sees its passes in order). Tiles that fail
/// verification are all reported in one [`StitchError::Damaged`].
pub fn read_tiles(tiles_path: &Path, method: Method, tiles: &[StitchTile], mut each: impl FnMut(Film)) -> Result<(), StitchError> {
    if tiles.is_empty() {
        return Ok(());
    }
    let owned: Vec<String> = channel_names(method).iter().map(|s| s.to_string()).collect();
    let path = tiles_path.display().to_string();
    // A missing file loses every tile in it: all of them are rendered again.
    let file = std::fs::File::open(tiles_path).map_err(|e| StitchError::Damaged {
        path: path.clone(),
        tiles: tiles.iter().map(|t| t.idx).collect(),
        first: format!("cannot open the file: {e}"),
    })?;
    let file_len = file.metadata().map_err(io(tiles_path))?.len();
    let mut tiles = tiles.to_vec();
    tiles.sort_by_key(|t| (t.pass, t.idx));
    let (mut bad, mut first) = (Vec::new(), None);
    for t in &tiles {
        match check_tile(&file, file_len, t.offset, t.len, t.crc) {
            Ok(bytes) => each(decode_film(t.rect, &owned, &bytes).map_err(|message| StitchError::Decode { idx: t.idx, message })?),
            Err(why) => {
                first.get_or_insert(why);
                bad.push(t.idx);
            }
        }
    }
    match first {
        Some(first) => Err(StitchError::Damaged { path, tiles: bad, first }),
        None => Ok(()),
    }
}

/// Assembles each listed frame and writes it to its `out` via a temporary file and a rename,
/// so a reader (or a crash) never sees half an EXR.
pub fn write_frames(input: &StitchInput) -> Result<Vec<Stitched>, StitchError> {
    let mut done = Vec::with_capacity(input.frames.len());
    for frame in &input.frames {
        if frame.tiles.len() != frame.total {
            return Err(StitchError::Unfinished { done: frame.tiles.len(), total: frame.total });
        }
        let (mut film, estimated_relmse) = assemble_frame(input, frame)?;
        crate::denoise::finish_film(&mut film, &input.settings)?;
        let out = &frame.out;
        let tmp = out.with_extension("partial.exr");
        film.write_exr(&tmp).map_err(|source| StitchError::Exr { path: tmp.display().to_string(), source })?;
        std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(io(&tmp))?;
        // The checksum first: a crash before the rename leaves a checksum the old file fails.
        crate::store::write_result_sum(&tmp, out)?;
        std::fs::rename(&tmp, out).map_err(io(out))?;
        if let Some(dir) = out.parent() {
            crate::store::sync_dir(dir)?;
        }
        done.push(Stitched { slot: frame.slot, estimated_relmse });
    }
    Ok(done)
}

/// The preview PNG of the (first) frame of `input`, tone-mapped to sRGB. With `from_file` it
/// is the R, G, B of the frame's written file (a denoised frame: denoising again per request
/// would cost seconds); otherwise the frame assembled from its tiles so far (the rest black).
pub fn preview_png(input: &StitchInput, from_file: bool) -> Result<Vec<u8>, String> {
    let frame = input.frames.first().ok_or("the job has no frame")?;
    let film = if from_file {
        Film::read_exr(&frame.out).map_err(|e| e.to_string())?
    } else {
        assemble_frame(input, frame).map_err(|e| e.to_string())?.0
    };
    film.preview_png().map_err(|e| e.to_string())
}
