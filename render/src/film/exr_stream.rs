//! A frame written to EXR band by band: rows of pixels come from a closure, top to bottom, and
//! only the bands the current 16-line block needs are in memory, so a frame of any size is
//! written in bounded memory (docs/FARM_BENCHMARKS.md, "Memory").
//!
//! The file is exactly what [`Film::write_exr`] writes (which is this function over one band):
//! the same header, inferred by the `exr` crate from the same channel list; ZIP16 scanline
//! blocks in increasing order; each block's bytes collected line by line and channel by
//! channel in the header's (sorted) order, as the crate's own `AnyChannels` writer does; and the
//! same parallel compressor. So `hemifarm render`, the farm's stitcher and a film in memory all
//! give the same bytes for the same pixels (`tests/tests/farm_render.rs` compares them).

use super::{Film, FilmError};
use crate::rect::Rect;
use exr::block::UncompressedBlock;
use exr::block::writer::ChunksWriter;
use exr::prelude::*;
use std::borrow::Borrow;
use std::collections::VecDeque;
use std::path::Path;

/// Why a banded write failed: the band source's own error, or the EXR's.
#[derive(Debug, thiserror::Error)]
pub enum BandError<E> {
    #[error(transparent)]
    Source(E),
    /// Writing failed, or a band was not what the frame needs (`FilmError::Band`).
    #[error(transparent)]
    Exr(#[from] FilmError),
}

/// A band held while blocks still need its rows, with each header channel's index in it.
struct Held<B> {
    band: B,
    channel_of: Vec<usize>,
}

/// Writes the `frame.w`×`frame.h` EXR with channels `names` (every band must have them).
/// `next_band(y)` is called with the first row not yet supplied (frame coordinates, from
/// `frame.y` down) and returns a film of the full frame width starting at that row, of any
/// height ≥ 1; it is called in increasing order and never twice for a row. The file is removed
/// if the write fails.
pub fn write_exr_bands<B: Borrow<Film>, E>(
    path: &Path,
    frame: Rect,
    names: &[&str],
    mut next_band: impl FnMut(u32) -> std::result::Result<B, E>,
) -> std::result::Result<(), BandError<E>> {
    // The header as the crate infers it for these channels (sample data is not looked at).
    let list: SmallVec<[AnyChannel<FlatSamples>; 4]> = names.iter().map(|n| AnyChannel::new(*n, FlatSamples::F32(Vec::new()))).collect();
    let encoding = Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
    let size = (frame.w as usize, frame.h as usize);
    let layer = Layer::new(size, LayerAttributes::default(), encoding, AnyChannels::sort(list));
    let headers = Image::from_layer(layer).write().infer_meta_data();
    let sorted: Vec<String> = headers[0].channels.list.iter().map(|c| c.name.to_string()).collect();

    let mut held: VecDeque<Held<B>> = VecDeque::new();
    let mut supplied = frame.y; // first row no band has covered yet
    let mut failure: Option<BandError<E>> = None;
    let file = std::fs::File::create(path).map_err(|source| FilmError::Io { path: path.display().to_string(), source })?;
    let written = exr::block::write(std::io::BufWriter::new(file), headers, true, |meta, chunks| {
        let blocks = meta.enumerate_ordered_header_block_indices().map_while(|(index, block)| {
            let y0 = frame.y + block.pixel_position.y() as u32;
            let y1 = y0 + block.pixel_size.height() as u32;
            // Bands wholly above this block are done with.
            while held.front().is_some_and(|h| {
                let r = h.band.borrow().rect;
                r.y + r.h <= y0
            }) {
                held.pop_front();
            }
            while supplied < y1 {
                match next_band(supplied).map_err(BandError::Source).and_then(|b| check_band(b, frame, supplied, &sorted)) {
                    Ok(h) => {
                        let r = h.band.borrow().rect;
                        supplied = r.y + r.h;
                        held.push_back(h);
                    }
                    Err(e) => {
                        failure = Some(e);
                        return None;
                    }
                }
            }
            let data = UncompressedBlock::collect_block_data_from_lines(&meta.headers[0].channels, block, |line| {
                let y = frame.y + line.location.position.y() as u32;
                let x = line.location.position.x();
                let h = held.iter().find(|h| (h.band.borrow().rect.y..h.band.borrow().rect.y + h.band.borrow().rect.h).contains(&y));
                let h = h.expect("the bands cover every row of the block");
                let band = h.band.borrow();
                let start = (y - band.rect.y) as usize * band.rect.w as usize + x;
                let row = &band.channels[h.channel_of[line.location.channel]].data[start..start + line.location.sample_count];
                line.write_samples_from_slice(row).expect("a line holds as many samples as the band's row");
            });
            Some((index, UncompressedBlock { index: block, data }))
        });
        chunks.on_progress(|_| {}).compress_all_blocks_parallel(&meta, blocks)
    });
    match (failure, written) {
        (None, Ok(())) => Ok(()),
        (failure, written) => {
            let _ = std::fs::remove_file(path);
            Err(failure.unwrap_or_else(|| BandError::Exr(FilmError::Exr(written.unwrap_err()))))
        }
    }
}

/// The band, if it starts at row `y`, spans the frame's width and has every header channel.
fn check_band<B: Borrow<Film>, E>(band: B, frame: Rect, y: u32, sorted: &[String]) -> std::result::Result<Held<B>, BandError<E>> {
    let r = band.borrow().rect;
    let shape = |why: String| Err(BandError::Exr(FilmError::Band(format!("band at row {y}: {why}"))));
    if r.y > y || r.y + r.h <= y || r.x != frame.x || r.w != frame.w {
        return shape(format!(
            "the band covers {}x{} at ({}, {}), not rows from {y} over the frame's width {}",
            r.w, r.h, r.x, r.y, frame.w
        ));
    }
    let mut channel_of = Vec::with_capacity(sorted.len());
    for name in sorted {
        match band.borrow().channels.iter().position(|c| c.name == *name) {
            Some(c) => channel_of.push(c),
            None => return shape(format!("the band has no channel {name}")),
        }
    }
    Ok(Held { band, channel_of })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn film(rect: Rect) -> Film {
        let mut f = Film::new(rect, &["R", "G", "B", "samples", "albedo.R"]);
        for (c, ch) in f.channels.iter_mut().enumerate() {
            for (i, v) in ch.data.iter_mut().enumerate() {
                let (x, y) = (i as u32 % rect.w + rect.x, i as u32 / rect.w + rect.y);
                *v = ((x * 7 + y * 13) as f32 * 0.11 + c as f32).sin() * 3.0;
            }
        }
        f
    }

    /// The bands of `full` cut at the given heights.
    fn cut(full: &Film, heights: &[u32]) -> Vec<Film> {
        let mut y = 0;
        heights
            .iter()
            .map(|&h| {
                let r = Rect { x: 0, y, w: full.rect.w, h };
                let mut b = Film::new(r, &full.channels.iter().map(|c| c.name.as_str()).collect::<Vec<_>>());
                b.blit(full);
                y += h;
                b
            })
            .collect()
    }

    #[test]
    fn bands_of_any_height_give_the_bytes_of_the_whole_film() {
        let dir = std::env::temp_dir().join(format!("hemifarm-exr-bands-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let full = film(Rect { x: 0, y: 0, w: 37, h: 53 });
        // The whole film through the crate's own writer, as Film::write_exr wrote it before.
        let list: SmallVec<[AnyChannel<FlatSamples>; 4]> =
            full.channels.iter().map(|c| AnyChannel::new(c.name.as_str(), FlatSamples::F32(c.data.clone()))).collect();
        let encoding = Encoding { compression: Compression::ZIP16, blocks: Blocks::ScanLines, line_order: LineOrder::Increasing };
        let layer = Layer::new((37, 53), LayerAttributes::default(), encoding, AnyChannels::sort(list));
        Image::from_layer(layer).write().to_file(dir.join("crate.exr")).unwrap();
        let reference = std::fs::read(dir.join("crate.exr")).unwrap();
        full.write_exr(&dir.join("film.exr")).unwrap();
        assert_eq!(std::fs::read(dir.join("film.exr")).unwrap(), reference, "Film::write_exr");
        for heights in [vec![53], vec![16, 16, 16, 5], vec![1; 53], vec![7, 30, 9, 7], vec![32, 21]] {
            let mut bands = cut(&full, &heights).into_iter();
            let p = dir.join("bands.exr");
            write_exr_bands(&p, full.rect, &["R", "G", "B", "samples", "albedo.R"], |_| bands.next().ok_or("out of bands")).unwrap();
            assert_eq!(std::fs::read(&p).unwrap(), reference, "bands {heights:?}");
        }
        assert_eq!(Film::read_exr(&dir.join("bands.exr")).unwrap().channel("albedo.R"), full.channel("albedo.R"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_failing_or_misshapen_band_is_an_error_and_leaves_no_file() {
        let dir = std::env::temp_dir().join(format!("hemifarm-exr-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let full = film(Rect { x: 0, y: 0, w: 20, h: 40 });
        let p = dir.join("bad.exr");
        let mut bands = cut(&full, &[16, 24]).into_iter();
        let r =
            write_exr_bands(&p, full.rect, &["R", "G", "B"], |y| if y == 0 { Ok(bands.next().unwrap()) } else { Err("tile 7 is damaged") });
        assert!(matches!(r, Err(BandError::Source("tile 7 is damaged"))), "{r:?}");
        assert!(!p.exists());
        let narrow = film(Rect { x: 0, y: 0, w: 19, h: 40 });
        let r = write_exr_bands(&p, full.rect, &["R", "G", "B"], |_| Ok::<_, ()>(&narrow));
        assert!(matches!(&r, Err(BandError::Exr(FilmError::Band(why))) if why.contains("row 0") && why.contains("width 20")), "{r:?}");
        let r = write_exr_bands(&p, full.rect, &["R", "G", "B", "depth"], |_| Ok::<_, ()>(&full));
        assert!(matches!(&r, Err(BandError::Exr(FilmError::Band(why))) if why.contains("no channel depth")), "{r:?}");
        assert!(!p.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
