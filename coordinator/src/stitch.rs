//! Stitching: a frame's finished tiles (from `tiles.bin`) into one film, the same film
//! `hemifarm render --frame N [--passes P]` builds — one pass blitted ([`Film::blit`] over the
//! same channels), or with passes the [`PassAccumulator`] fed pass by pass, giving the mean
//! and its `variance` and `passes` channels — written as EXR atomically, one file per frame.
//!
//! A one-pass frame without `denoise` is never whole in memory: [`FrameBands`] reads its tiles
//! band by band (a row of tiles at a time, in `tiles.bin` order of rows) and
//! [`write_exr_bands`] compresses each 16-line block as soon as its rows are there, so an
//! 8192×8192 frame stitches in a few tens of MB (docs/FARM_BENCHMARKS.md, "Memory"). Previews
//! come from the same bands, box-downsampled to at most `film::PREVIEW_MAX_EDGE` pixels a side.
//! Progressive frames (the passes' mean) and denoised ones (OIDN needs the whole frame) are
//! still assembled whole.

use crate::store::check_tile;
use hemifarm_render::Rect;
use hemifarm_render::exr_stream::{BandError, write_exr_bands};
use hemifarm_render::film::{Film, FilmError, preview_factor};
use hemifarm_render::image_metrics::box_downsample;
use hemifarm_render::passes::{BIAS_CHANNELS, PassAccumulator, PassRule};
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
    let rule = PassRule::new(&input.settings);
    let mut film = Film::new(full, &names);
    read_tiles(&input.tiles_path, input.method, &frame.tiles, |pass, tile| match &mut acc {
        // A time-limited frame's passes differ in samples and weigh by them, as locally.
        Some(acc) => acc.add_weighted(&tile, rule.pass_weight(pass)),
        None => film.blit(&tile),
    })?;
    Ok(match acc {
        Some(acc) => (acc.film(), acc.estimated_relmse()),
        None => (film.without(&BIAS_CHANNELS), None),
    })
}

/// Reads, checks and decodes each of `tiles` from `tiles_path` and hands it to `each` with
/// its pass, pass by pass as `render_frame` adds them (each pixel sees its passes in order).
/// Tiles that fail verification are all reported in one [`StitchError::Damaged`].
pub fn read_tiles(tiles_path: &Path, method: Method, tiles: &[StitchTile], mut each: impl FnMut(u32, Film)) -> Result<(), StitchError> {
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
            Ok(bytes) => each(t.pass, decode_film(t.rect, &owned, &bytes).map_err(|message| StitchError::Decode { idx: t.idx, message })?),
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
        let out = &frame.out;
        let tmp = out.with_extension("partial.exr");
        let exr_error = |source| StitchError::Exr { path: tmp.display().to_string(), source };
        let mut estimated_relmse = None;
        if input.progressive || input.settings.denoise {
            let (mut film, relmse) = assemble_frame(input, frame)?;
            estimated_relmse = relmse;
            crate::denoise::finish_film(&mut film, &input.settings)?;
            film.write_exr(&tmp).map_err(exr_error)?;
        } else {
            let mut bands = FrameBands::open(input, frame, 1)?;
            let names = bands.names.clone();
            let full = Rect { x: 0, y: 0, w: input.width, h: input.height };
            write_exr_bands(&tmp, full, &names, |y| bands.band(y)).map_err(|e| match e {
                BandError::Source(e) => e,
                BandError::Exr(source) => exr_error(source),
            })?;
            if let Err(e) = bands.finish() {
                let _ = std::fs::remove_file(&tmp);
                return Err(e);
            }
        }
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

/// The preview PNG of the (first) frame of `input`, tone-mapped to sRGB, box-downsampled by
/// [`preview_factor`]. With `from_file` it is the R, G, B of the frame's written file (a
/// denoised frame: denoising again per request would cost seconds); otherwise the frame
/// assembled from its tiles so far (the rest black), band by band for a one-pass frame.
pub fn preview_png(input: &StitchInput, from_file: bool) -> Result<Vec<u8>, String> {
    let frame = input.frames.first().ok_or("the job has no frame")?;
    let k = preview_factor(input.width, input.height);
    let film = if from_file {
        box_downsample(&Film::read_exr(&frame.out).map_err(|e| e.to_string())?, k)
    } else if input.progressive {
        box_downsample(&assemble_frame(input, frame).map_err(|e| e.to_string())?.0, k)
    } else {
        let mut bands = FrameBands::open(input, frame, k).map_err(|e| e.to_string())?;
        let mut small = Film::new(Rect { x: 0, y: 0, w: input.width / k, h: input.height / k }, &["R", "G", "B"]);
        let mut y = 0;
        while y < input.height {
            let band = bands.band(y).map_err(|e| e.to_string())?;
            let mut part = box_downsample(&band, k);
            part.rect.y = y / k;
            small.blit(&part);
            y += band.rect.h;
        }
        bands.finish().map_err(|e| e.to_string())?;
        small
    };
    film.preview_png().map_err(|e| e.to_string())
}

/// A one-pass frame's tiles read band by band from the top: each band is a whole number of
/// tile rows (and of preview rows), each tile is read, checked and decoded once, and only the
/// tiles reaching below the current band are kept. Damaged tiles leave their pixels black and
/// are all reported by [`FrameBands::finish`], as [`read_tiles`] reports them.
pub struct FrameBands {
    /// `tiles_path`'s length and the open file (None: no tile is finished yet).
    file: Option<(u64, std::fs::File)>,
    path: PathBuf,
    /// The frame's tiles sorted by row, then column.
    tiles: Vec<StitchTile>,
    next: usize,
    /// Decoded tiles that reach below the last band.
    held: Vec<Film>,
    owned: Vec<String>,
    /// The band's channels: the job's, without the bias probes (as a one-pass frame has them).
    pub names: Vec<&'static str>,
    width: u32,
    height: u32,
    band_rows: u32,
    bad: Vec<u32>,
    first: Option<String>,
}

impl FrameBands {
    /// Bands of `frame` whose heights are multiples of `multiple` (the preview's factor).
    pub fn open(input: &StitchInput, frame: &FrameInput, multiple: u32) -> Result<FrameBands, StitchError> {
        let path = input.tiles_path.clone();
        // A missing file loses every tile in it: all of them are rendered again. (A frame with
        // no finished tile yet may have no file.)
        let file = match std::fs::File::open(&path) {
            Ok(f) => Some((f.metadata().map_err(io(&path))?.len(), f)),
            Err(_) if frame.tiles.is_empty() => None,
            Err(e) => {
                return Err(StitchError::Damaged {
                    path: path.display().to_string(),
                    tiles: frame.tiles.iter().map(|t| t.idx).collect(),
                    first: format!("cannot open the file: {e}"),
                });
            }
        };
        let mut tiles = frame.tiles.clone();
        tiles.sort_by_key(|t| (t.rect.y, t.rect.x));
        let tile_rows = tiles.iter().map(|t| t.rect.h).max().unwrap_or(32).max(16);
        let multiple = multiple.max(1);
        let names: Vec<&'static str> = channel_names(input.method).into_iter().filter(|n| !BIAS_CHANNELS.contains(n)).collect();
        Ok(FrameBands {
            file,
            path,
            tiles,
            next: 0,
            held: Vec::new(),
            owned: channel_names(input.method).iter().map(|s| s.to_string()).collect(),
            names,
            width: input.width,
            height: input.height,
            band_rows: tile_rows.div_ceil(multiple) * multiple,
            bad: Vec::new(),
            first: None,
        })
    }

    /// Rows `y..` of the frame (one band, to the frame's bottom at most), every tile that
    /// reaches into them blitted in place.
    pub fn band(&mut self, y: u32) -> Result<Film, StitchError> {
        let end = (y + self.band_rows).min(self.height);
        while let (Some(t), Some((len, file))) = (self.tiles.get(self.next).copied().filter(|t| t.rect.y < end), &self.file) {
            self.next += 1;
            match check_tile(file, *len, t.offset, t.len, t.crc) {
                Ok(bytes) => {
                    self.held.push(decode_film(t.rect, &self.owned, &bytes).map_err(|message| StitchError::Decode { idx: t.idx, message })?)
                }
                Err(why) => {
                    self.first.get_or_insert(why);
                    self.bad.push(t.idx);
                }
            }
        }
        let mut band = Film::new(Rect { x: 0, y, w: self.width, h: end - y }, &self.names);
        for tile in &self.held {
            band.blit(tile);
        }
        self.held.retain(|t| t.rect.y + t.rect.h > end);
        Ok(band)
    }

    /// Every tile that failed verification, in one [`StitchError::Damaged`].
    pub fn finish(self) -> Result<(), StitchError> {
        match self.first {
            Some(first) => Err(StitchError::Damaged { path: self.path.display().to_string(), tiles: self.bad, first }),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hemifarm_render::wire::encode_film;

    /// A 40×24 one-pass path frame in 16-pixel tiles written to `tiles.bin` (in a scrambled
    /// order), and the whole film the tiles make.
    fn frame(dir: &Path) -> (StitchInput, Film) {
        let names = channel_names(Method::Path);
        let full = Rect { x: 0, y: 0, w: 40, h: 24 };
        let mut whole = Film::new(full, &names);
        let mut bin = Vec::new();
        let mut tiles = Vec::new();
        let rects = hemifarm_render::plan_tiles(40, 24, 16);
        for (idx, &rect) in rects.iter().enumerate().rev() {
            let mut t = Film::new(rect, &names);
            for (c, ch) in t.channels.iter_mut().enumerate() {
                for (i, v) in ch.data.iter_mut().enumerate() {
                    *v = (idx * 1000 + c * 100 + i) as f32 * 0.25;
                }
            }
            whole.blit(&t);
            let (_, bytes) = encode_film(&t);
            let crc = Some(crate::store::verify::checksum(&bytes));
            tiles.push(StitchTile { idx: idx as u32, pass: 0, rect, offset: bin.len() as u64, len: bytes.len() as u32, crc });
            bin.extend_from_slice(&bytes);
        }
        std::fs::write(dir.join("tiles.bin"), bin).unwrap();
        let frames = vec![FrameInput { slot: 0, frame: None, total: tiles.len(), tiles, out: dir.join("result.exr") }];
        let input = StitchInput {
            width: 40,
            height: 24,
            method: Method::Path,
            settings: RenderSettings::default(),
            progressive: false,
            frames,
            tiles_path: dir.join("tiles.bin"),
        };
        (input, whole)
    }

    #[test]
    fn a_frame_stitched_in_bands_is_the_bytes_of_the_whole_film_and_damage_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let (mut input, whole) = frame(dir.path());
        write_frames(&input).unwrap();
        whole.write_exr(&dir.path().join("whole.exr")).unwrap();
        assert_eq!(std::fs::read(dir.path().join("result.exr")).unwrap(), std::fs::read(dir.path().join("whole.exr")).unwrap());
        crate::store::verify_result(&dir.path().join("result.exr")).unwrap();
        // The preview of a small frame is the whole film's (no downsampling).
        assert_eq!(preview_png(&input, false).unwrap(), whole.preview_png().unwrap());
        // Two damaged tiles: both named, nothing written over the result.
        for t in input.frames[0].tiles.iter_mut().filter(|t| t.idx == 1 || t.idx == 4) {
            t.crc = t.crc.map(|c| c ^ 1);
        }
        input.frames[0].out = dir.path().join("again.exr");
        match write_frames(&input) {
            Err(StitchError::Damaged { mut tiles, .. }) => {
                tiles.sort();
                assert_eq!(tiles, vec![1, 4]);
            }
            other => panic!("{other:?}"),
        }
        assert!(!dir.path().join("again.exr").exists() && !dir.path().join("again.partial.exr").exists());
    }

    #[test]
    fn previews_of_big_frames_are_box_downsampled_within_the_edge() {
        assert_eq!(preview_factor(1280, 720), 1);
        assert_eq!(preview_factor(2048, 100), 1);
        assert_eq!(preview_factor(2049, 100), 2);
        assert_eq!(preview_factor(8192, 8192), 4);
        assert_eq!(preview_factor(16384, 9000), 8);
        for (w, h) in [(8192, 8192), (16384, 16384), (5000, 300)] {
            let k = preview_factor(w, h);
            assert!(w / k <= hemifarm_render::film::PREVIEW_MAX_EDGE && h / k <= hemifarm_render::film::PREVIEW_MAX_EDGE);
        }
    }
}
