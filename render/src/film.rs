//! The film: named float channels over a pixel rectangle, written as a linear float32 EXR.
//!
//! A tile's output and the whole frame are the same type, so stitching is [`Film::blit`] and
//! the farm's EXR equals the local one channel for channel. R, G, B hold mean radiance along
//! camera rays through each pixel (box filter); extra channels carry per-pixel statistics.

pub mod exr_stream;

use crate::rect::Rect;
use exr::prelude::*;
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    pub name: String,
    /// Row-major over the film's rectangle.
    pub data: Vec<f32>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    /// The pixels this film covers, in frame coordinates.
    pub rect: Rect,
    pub channels: Vec<Channel>,
}

#[derive(Debug, thiserror::Error)]
pub enum FilmError {
    #[error("EXR: {0}")]
    Exr(#[from] exr::error::Error),
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("PNG: {0}")]
    Png(#[from] png::EncodingError),
    #[error("EXR has no R, G, B channels")]
    NoRgb,
    /// A band given to `exr_stream::write_exr_bands` that does not fit the frame.
    #[error("{0}")]
    Band(String),
}

impl Film {
    pub fn new(rect: Rect, names: &[&str]) -> Film {
        let n = rect.area();
        Film { rect, channels: names.iter().map(|s| Channel { name: s.to_string(), data: vec![0.0; n] }).collect() }
    }

    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels.iter().find(|c| c.name == name).map(|c| c.data.as_slice())
    }

    /// Writes pixel (x, y) (frame coordinates) of channel `c`.
    #[inline]
    /// The film without the channels named in `names`.
    pub fn without(mut self, names: &[&str]) -> Film {
        self.channels.retain(|c| !names.contains(&c.name.as_str()));
        self
    }

    pub fn set(&mut self, c: usize, x: u32, y: u32, v: f32) {
        let i = ((y - self.rect.y) * self.rect.w + (x - self.rect.x)) as usize;
        self.channels[c].data[i] = v;
    }

    /// Copies `tile` into this film where their rectangles overlap, channel by name.
    pub fn blit(&mut self, tile: &Film) {
        let r = self.rect.intersect(&tile.rect);
        for ch in &mut self.channels {
            let Some(src) = tile.channels.iter().find(|c| c.name == ch.name) else {
                continue;
            };
            for y in r.y..r.y + r.h {
                let d0 = ((y - self.rect.y) * self.rect.w + (r.x - self.rect.x)) as usize;
                let s0 = ((y - tile.rect.y) * tile.rect.w + (r.x - tile.rect.x)) as usize;
                ch.data[d0..d0 + r.w as usize].copy_from_slice(&src.data[s0..s0 + r.w as usize]);
            }
        }
    }

    /// Linear float32 EXR, ZIP-compressed scanlines, channels R, G, B and the extras: the film
    /// as one band of [`exr_stream::write_exr_bands`], so a frame written band by band
    /// is the same file.
    pub fn write_exr(&self, path: &Path) -> std::result::Result<(), FilmError> {
        use exr_stream::{BandError, write_exr_bands};
        let names: Vec<&str> = self.channels.iter().map(|c| c.name.as_str()).collect();
        write_exr_bands(path, self.rect, &names, |_| Ok::<_, std::convert::Infallible>(self)).map_err(|e| match e {
            BandError::Exr(e) => e,
            BandError::Source(never) => match never {},
        })
    }

    /// Reads every float channel of an EXR's first layer (R, G, B required).
    pub fn read_exr(path: &Path) -> std::result::Result<Film, FilmError> {
        let image = read().no_deep_data().largest_resolution_level().all_channels().first_valid_layer().all_attributes().from_file(path)?;
        let size = image.layer_data.size;
        let mut channels: Vec<Channel> = image
            .layer_data
            .channel_data
            .list
            .iter()
            .map(|c| Channel { name: c.name.to_string(), data: c.sample_data.values_as_f32().collect() })
            .collect();
        // R, G, B first, the rest in file order.
        let pos = |n: &str| ["R", "G", "B"].iter().position(|&k| k == n).unwrap_or(3);
        channels.sort_by_key(|c| pos(&c.name));
        if channels.len() < 3 || channels[2].name != "B" {
            return Err(FilmError::NoRgb);
        }
        Ok(Film { rect: Rect { x: 0, y: 0, w: size.0 as u32, h: size.1 as u32 }, channels })
    }

    /// (R, G, B) of pixel index i.
    #[inline]
    pub fn rgb(&self, i: usize) -> [f32; 3] {
        [self.channels[0].data[i], self.channels[1].data[i], self.channels[2].data[i]]
    }

    /// Mean over all pixels and the three colour channels.
    pub fn mean_radiance(&self) -> f64 {
        let n = self.rect.area();
        (0..3).map(|c| self.channels[c].data.iter().map(|&v| v as f64).sum::<f64>()).sum::<f64>() / (3 * n) as f64
    }

    /// The fixed tone map the eval kit uses for FLIP and previews: exposure `k`, Reinhard
    /// x/(1+x), sRGB OETF, 8 bits per channel, RGB interleaved.
    pub fn tonemap_srgb8(&self, k: f32) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(self.rect.area() * 3);
        for i in 0..self.rect.area() {
            for v in self.rgb(i) {
                let x = if v.is_finite() { (v * k).max(0.0) } else { 0.0 };
                let x = x / (1.0 + x);
                let s = if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 };
                bytes.push((s.clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
            }
        }
        bytes
    }

    /// Mean luminance over the finite pixels.
    pub fn mean_luminance(&self) -> f64 {
        let n = self.rect.area();
        (0..n).map(|i| luminance(self.rgb(i)) as f64).filter(|v| v.is_finite()).sum::<f64>() / n.max(1) as f64
    }

    /// The exposure that maps the mean luminance to 0.18 (1 for a black film).
    pub fn auto_exposure(&self) -> f32 {
        let lum = self.mean_luminance();
        if lum > 0.0 { (0.18 / lum) as f32 } else { 1.0 }
    }

    /// An sRGB PNG for people: [`Film::tonemap_srgb8`] at [`Film::auto_exposure`].
    pub fn preview_png(&self) -> std::result::Result<Vec<u8>, FilmError> {
        let bytes = self.tonemap_srgb8(self.auto_exposure());
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.rect.w, self.rect.h);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.write_header()?.write_image_data(&bytes)?;
        }
        Ok(out)
    }

    pub fn write_preview_png(&self, path: &Path) -> std::result::Result<(), FilmError> {
        let png = self.preview_png()?;
        std::fs::write(path, png).map_err(|e| FilmError::Io { path: path.display().to_string(), source: e })
    }
}

/// A preview's longest side at most: bigger frames are box-downsampled by a whole factor
/// (`image_metrics::box_downsample`), so a preview of any frame stays small.
pub const PREVIEW_MAX_EDGE: u32 = 2048;

/// The box-downsampling factor that brings `width`×`height` within [`PREVIEW_MAX_EDGE`].
pub fn preview_factor(width: u32, height: u32) -> u32 {
    width.max(height).div_ceil(PREVIEW_MAX_EDGE).max(1)
}

/// Rec. 709 luminance of linear RGB (the one definition; `scene::luminance` takes a vector).
#[inline]
pub fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_keeps_every_channel_bit_for_bit() {
        let rect = Rect { x: 0, y: 0, w: 7, h: 5 };
        let mut f = Film::new(rect, &["R", "G", "B", "samples"]);
        for (c, ch) in f.channels.iter_mut().enumerate() {
            for (i, v) in ch.data.iter_mut().enumerate() {
                *v = (i as f32 * 0.37 + c as f32).sin() * 10.0;
            }
        }
        let dir = std::env::temp_dir().join(format!("hemifarm-film-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.exr");
        f.write_exr(&p).unwrap();
        let g = Film::read_exr(&p).unwrap();
        assert_eq!(g.rect, rect);
        for name in ["R", "G", "B", "samples"] {
            assert_eq!(f.channel(name).unwrap(), g.channel(name).unwrap(), "{name}");
        }
        let png = f.preview_png().unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }

    #[test]
    fn blit_places_tiles() {
        let mut frame = Film::new(Rect { x: 0, y: 0, w: 4, h: 4 }, &["R", "G", "B"]);
        let mut tile = Film::new(Rect { x: 2, y: 1, w: 2, h: 2 }, &["R", "G", "B"]);
        tile.channels[1].data = vec![1.0, 2.0, 3.0, 4.0];
        frame.blit(&tile);
        assert_eq!(frame.channels[1].data, vec![0., 0., 0., 0., 0., 0., 1., 2., 0., 0., 3., 4., 0., 0., 0., 0.]);
    }
}
