//! Textures: PNG and JPEG images decoded once at load, glTF samplers (wrap modes, filter) and
//! texture references (`TEXCOORD_n` set, `KHR_texture_transform`).
//!
//! Images are kept as 8-bit RGBA (4 bytes a texel) and converted at lookup: sRGB → linear for
//! colour (baseColor, emissive), as stored for data (normal maps, alpha). Filtering is bilinear
//! over the four nearest texels, each converted to linear first, so edges between colours are
//! filtered in linear light. There is no mip-mapping or ray-footprint filter: a texture seen
//! from far away is point-sampled at one bilinear footprint per ray, which the many samples per
//! pixel average (correct in the mean, noisier than a prefiltered lookup). A sampler whose
//! magFilter is NEAREST is sampled nearest-texel.
//!
//! Decompression bombs: an image's size is read from its header and refused before any pixel
//! is decoded when it exceeds [`MAX_IMAGE_TEXELS`], or when the scene's images together would
//! exceed [`MAX_TOTAL_TEXELS`].
//!
//! Decoded once per process: [`decode`] keys each decoded image by the sha256 of its encoded
//! bytes and hands out the same shared pixels (`Arc<[u8]>`) while any loaded scene still
//! holds them. A worker builds a scene once per (scene, camera) and, with animation, per
//! frame; every such build shares one copy of each texture instead of decoding it again and
//! holding it again. The cache keeps only weak references, so it never keeps an image alive
//! after the last scene using it is dropped.

use glam::{Vec2, Vec4};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock, Weak};

/// Largest image accepted: 8192 × 8192 texels (256 MiB as RGBA8).
pub const MAX_IMAGE_TEXELS: u64 = 1 << 26;
/// Largest total over a scene's images (1 GiB as RGBA8).
pub const MAX_TOTAL_TEXELS: u64 = 1 << 28;

/// A decoded image, 8-bit RGBA, rows top to bottom (glTF's UV origin is the top-left corner).
/// The pixels are shared between every scene that uses the same encoded image.
#[derive(Clone)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Arc<[u8]>,
}

impl Image {
    /// The 0×0 placeholder for an image that is not used or did not decode.
    pub fn empty() -> Image {
        Image { width: 0, height: 0, rgba: Arc::from(Vec::new()) }
    }
}

impl std::fmt::Debug for Image {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Image({}x{})", self.width, self.height)
    }
}

/// A sampler's wrap mode along one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrap {
    Repeat,
    Clamp,
    Mirror,
}

impl From<gltf::texture::WrappingMode> for Wrap {
    fn from(w: gltf::texture::WrappingMode) -> Self {
        match w {
            gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
            gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
            gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
        }
    }
}

impl Wrap {
    /// Texel index `i` (any integer) wrapped into 0..n.
    #[inline]
    fn apply(self, i: i64, n: u32) -> u32 {
        let n = n as i64;
        (match self {
            Wrap::Clamp => i.clamp(0, n - 1),
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::Mirror => {
                let m = i.rem_euclid(2 * n);
                if m < n { m } else { 2 * n - 1 - m }
            }
        }) as u32
    }
}

/// A glTF texture: an image and how it is sampled.
#[derive(Clone, Copy, Debug)]
pub struct Texture {
    pub image: u32,
    pub wrap_s: Wrap,
    pub wrap_t: Wrap,
    pub nearest: bool,
}

/// A material's use of a texture: which texture, which UV set, and the UV transform.
#[derive(Clone, Copy, Debug)]
pub struct TexRef {
    pub texture: u32,
    /// The `TEXCOORD_n` set (0 or 1).
    pub set: u8,
    /// `KHR_texture_transform` as a 2×3 affine map: uv' = [a b c; d e f] · (u, v, 1).
    pub transform: [f32; 6],
}

pub const IDENTITY_TRANSFORM: [f32; 6] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];

impl TexRef {
    /// The transformed UV.
    #[inline]
    pub fn uv(&self, uv: Vec2) -> Vec2 {
        let m = &self.transform;
        Vec2::new(m[0] * uv.x + m[1] * uv.y + m[2], m[3] * uv.x + m[4] * uv.y + m[5])
    }
}

/// `KHR_texture_transform` (offset, rotation, scale) as the spec composes it: T · R · S.
pub fn transform_matrix(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> [f32; 6] {
    let (s, c) = rotation.sin_cos();
    // T * R * S with R = [c s; -s c] (the extension rotates UVs clockwise for positive angles).
    [c * scale[0], s * scale[1], offset[0], -s * scale[0], c * scale[1], offset[1]]
}

/// The scene's images and textures, shared by the materials and the BVH's alpha test.
#[derive(Debug, Default)]
pub struct TextureSet {
    pub images: Vec<Image>,
    pub textures: Vec<Texture>,
}

/// sRGB-encoded byte → linear value.
fn srgb_lut() -> &'static [f32; 256] {
    static LUT: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    LUT.get_or_init(|| {
        let mut t = [0.0f32; 256];
        for (i, v) in t.iter_mut().enumerate() {
            let c = i as f32 / 255.0;
            *v = if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) };
        }
        t
    })
}

impl TextureSet {
    /// Samples `tex` at `uv` (already transformed). `srgb`: decode RGB from sRGB to linear
    /// (alpha is always linear). Returns linear RGBA.
    #[inline]
    pub fn sample(&self, tex: u32, uv: Vec2, srgb: bool) -> Vec4 {
        let t = &self.textures[tex as usize];
        let img = &self.images[t.image as usize];
        let texel = |x: i64, y: i64| -> Vec4 {
            let (x, y) = (t.wrap_s.apply(x, img.width), t.wrap_t.apply(y, img.height));
            let o = 4 * (y as usize * img.width as usize + x as usize);
            let p = &img.rgba[o..o + 4];
            if srgb {
                let lut = srgb_lut();
                Vec4::new(lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize], p[3] as f32 / 255.0)
            } else {
                Vec4::new(p[0] as f32, p[1] as f32, p[2] as f32, p[3] as f32) / 255.0
            }
        };
        if !uv.is_finite() {
            return texel(0, 0);
        }
        // Texel centres sit at half-integer coordinates. Far-out UVs are reduced first so the
        // integer conversion cannot saturate (every wrap mode has period 2·size at most).
        let fx = (uv.x as f64 * img.width as f64).rem_euclid(2.0 * img.width as f64 * 1024.0) - 0.5;
        let fy = (uv.y as f64 * img.height as f64).rem_euclid(2.0 * img.height as f64 * 1024.0) - 0.5;
        let fx = if t.wrap_s == Wrap::Clamp { (uv.x as f64 * img.width as f64 - 0.5).clamp(-1.0, img.width as f64) } else { fx };
        let fy = if t.wrap_t == Wrap::Clamp { (uv.y as f64 * img.height as f64 - 0.5).clamp(-1.0, img.height as f64) } else { fy };
        if t.nearest {
            return texel((fx + 0.5).floor() as i64, (fy + 0.5).floor() as i64);
        }
        let (x0, y0) = (fx.floor(), fy.floor());
        let (ax, ay) = ((fx - x0) as f32, (fy - y0) as f32);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let top = texel(x0, y0) * (1.0 - ax) + texel(x0 + 1, y0) * ax;
        let bottom = texel(x0, y0 + 1) * (1.0 - ax) + texel(x0 + 1, y0 + 1) * ax;
        top * (1.0 - ay) + bottom * ay
    }

    /// Bytes held by the decoded images.
    pub fn texel_bytes(&self) -> usize {
        self.images.iter().map(|i| i.rgba.len()).sum()
    }
}

/// The image formats recognised by their signature.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Png,
    Jpeg,
}

fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        Some(Format::Png)
    } else if bytes.starts_with(&[0xff, 0xd8, 0xff]) {
        Some(Format::Jpeg)
    } else {
        None
    }
}

/// Why an image was not decoded.
#[derive(Debug)]
pub enum DecodeError {
    /// Its header claims more texels than allowed (a decompression bomb, or just too big).
    TooLarge(String),
    /// It is not a PNG or JPEG, or it is corrupt.
    Invalid(String),
}

/// Images decoded so far, by the sha256 of their encoded bytes: (width, height, pixels).
type DecodedCache = Mutex<HashMap<[u8; 32], (u32, u32, Weak<[u8]>)>>;

fn decoded_cache() -> &'static DecodedCache {
    static CACHE: OnceLock<DecodedCache> = OnceLock::new();
    CACHE.get_or_init(Default::default)
}

/// Decodes a PNG or JPEG into RGBA8, refusing it from its header when it has more than
/// `budget` texels (the smaller of the per-image limit and what the scene has left). An image
/// whose bytes were decoded before and are still held by some scene is not decoded again:
/// its pixels are shared.
pub fn decode(bytes: &[u8], budget: u64) -> Result<Image, DecodeError> {
    let key: [u8; 32] = Sha256::digest(bytes).into();
    let cached = decoded_cache().lock().unwrap().get(&key).and_then(|(w, h, px)| Some((*w, *h, px.upgrade()?)));
    if let Some((width, height, rgba)) = cached {
        if width as u64 * height as u64 > budget {
            return Err(too_large(width as u64, height as u64, budget));
        }
        return Ok(Image { width, height, rgba });
    }
    let img = decode_uncached(bytes, budget)?;
    let mut cache = decoded_cache().lock().unwrap();
    // Another load may have decoded the same bytes meanwhile: keep one copy, theirs.
    if let Some(rgba) = cache.get(&key).and_then(|(_, _, px)| px.upgrade()) {
        return Ok(Image { rgba, ..img });
    }
    cache.retain(|_, (_, _, px)| px.strong_count() > 0);
    cache.insert(key, (img.width, img.height, Arc::downgrade(&img.rgba)));
    Ok(img)
}

fn too_large(w: u64, h: u64, budget: u64) -> DecodeError {
    DecodeError::TooLarge(format!(
        "is {w}×{h} = {} texels, more than the {} allowed (at most {MAX_IMAGE_TEXELS} per image and {MAX_TOTAL_TEXELS} per scene)",
        w * h,
        budget
    ))
}

fn decode_uncached(bytes: &[u8], budget: u64) -> Result<Image, DecodeError> {
    let too_big = |w: u64, h: u64| too_large(w, h, budget);
    match sniff(bytes) {
        Some(Format::Png) => {
            let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
            // Expand palettes and low bit depths, strip 16-bit to 8.
            dec.set_transformations(png::Transformations::normalize_to_color8());
            let (w, h) = {
                let info = dec.read_header_info().map_err(|e| DecodeError::Invalid(format!("is not a readable PNG: {e}")))?;
                (info.width as u64, info.height as u64)
            };
            if w * h > budget || w == 0 || h == 0 {
                return Err(if w == 0 || h == 0 { DecodeError::Invalid("has zero size".into()) } else { too_big(w, h) });
            }
            // The decoder's own allocation limit, set above what this image needs.
            dec.set_limits(png::Limits { bytes: (w * h * 8 + (1 << 20)) as usize });
            let mut reader = dec.read_info().map_err(|e| DecodeError::Invalid(format!("is not a readable PNG: {e}")))?;
            let size = reader.output_buffer_size().ok_or_else(|| DecodeError::Invalid("is too large to decode".into()))?;
            let mut buf = vec![0u8; size];
            let out = reader.next_frame(&mut buf).map_err(|e| DecodeError::Invalid(format!("does not decode as PNG: {e}")))?;
            let data = &buf[..out.buffer_size()];
            let n = (out.width as usize) * (out.height as usize);
            let rgba = match out.color_type {
                png::ColorType::Rgba => {
                    data.chunks_exact(out.line_size).flat_map(|r| r[..4 * out.width as usize].iter().copied()).collect()
                }
                png::ColorType::Rgb => expand(data, out.line_size, out.width, 3, |p| [p[0], p[1], p[2], 255]),
                png::ColorType::GrayscaleAlpha => expand(data, out.line_size, out.width, 2, |p| [p[0], p[0], p[0], p[1]]),
                png::ColorType::Grayscale => expand(data, out.line_size, out.width, 1, |p| [p[0], p[0], p[0], 255]),
                png::ColorType::Indexed => return Err(DecodeError::Invalid("is an indexed PNG that did not expand".into())),
            };
            finish(out.width, out.height, rgba, n).map_err(DecodeError::Invalid)
        }
        Some(Format::Jpeg) => {
            let mut dec = jpeg_decoder::Decoder::new(std::io::Cursor::new(bytes));
            dec.read_info().map_err(|e| DecodeError::Invalid(format!("is not a readable JPEG: {e}")))?;
            let info = dec.info().ok_or_else(|| DecodeError::Invalid("is not a readable JPEG: no frame header".into()))?;
            let (w, h) = (info.width as u64, info.height as u64);
            if w * h > budget || w == 0 || h == 0 {
                return Err(if w == 0 || h == 0 { DecodeError::Invalid("has zero size".into()) } else { too_big(w, h) });
            }
            dec.set_max_decoding_buffer_size((w * h * 4 + (1 << 20)) as usize);
            let data = dec.decode().map_err(|e| DecodeError::Invalid(format!("does not decode as JPEG: {e}")))?;
            let (w32, h32) = (info.width as u32, info.height as u32);
            let line = |bpp: usize| w32 as usize * bpp;
            let rgba = match info.pixel_format {
                jpeg_decoder::PixelFormat::RGB24 => expand(&data, line(3), w32, 3, |p| [p[0], p[1], p[2], 255]),
                jpeg_decoder::PixelFormat::L8 => expand(&data, line(1), w32, 1, |p| [p[0], p[0], p[0], 255]),
                // Big-endian 16-bit grey: keep the high byte.
                jpeg_decoder::PixelFormat::L16 => expand(&data, line(2), w32, 2, |p| [p[0], p[0], p[0], 255]),
                jpeg_decoder::PixelFormat::CMYK32 => expand(&data, line(4), w32, 4, |p| {
                    let k = p[3] as u32;
                    let c = |x: u8| ((255 - x as u32) * (255 - k) / 255) as u8;
                    [c(p[0]), c(p[1]), c(p[2]), 255]
                }),
            };
            finish(w32, h32, rgba, (w * h) as usize).map_err(DecodeError::Invalid)
        }
        None => Err(DecodeError::Invalid("is neither PNG nor JPEG (only image/png and image/jpeg are supported)".into())),
    }
}

fn expand(data: &[u8], line: usize, width: u32, bpp: usize, f: impl Fn(&[u8]) -> [u8; 4]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() / bpp * 4);
    for row in data.chunks_exact(line) {
        for p in row[..width as usize * bpp].chunks_exact(bpp) {
            out.extend_from_slice(&f(p));
        }
    }
    out
}

fn finish(width: u32, height: u32, rgba: Vec<u8>, n: usize) -> Result<Image, String> {
    if rgba.len() != 4 * n {
        return Err(format!("decoded to {} bytes, expected {} for {width}×{height}", rgba.len(), 4 * n));
    }
    Ok(Image { width, height, rgba: rgba.into() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(width: u32, height: u32, rgba: Vec<u8>, wrap: Wrap) -> TextureSet {
        TextureSet {
            images: vec![Image { width, height, rgba: rgba.into() }],
            textures: vec![Texture { image: 0, wrap_s: wrap, wrap_t: wrap, nearest: false }],
        }
    }

    #[test]
    fn wrap_modes() {
        assert_eq!(Wrap::Repeat.apply(-1, 4), 3);
        assert_eq!(Wrap::Repeat.apply(5, 4), 1);
        assert_eq!(Wrap::Clamp.apply(-3, 4), 0);
        assert_eq!(Wrap::Clamp.apply(9, 4), 3);
        assert_eq!(Wrap::Mirror.apply(4, 4), 3);
        assert_eq!(Wrap::Mirror.apply(-1, 4), 0);
        assert_eq!(Wrap::Mirror.apply(8, 4), 0);
    }

    #[test]
    fn bilinear_is_linear_light_and_exact_at_texel_centres() {
        // 2×1: black | white (sRGB 255 = linear 1).
        let s = set(2, 1, vec![0, 0, 0, 255, 255, 255, 255, 255], Wrap::Clamp);
        assert!((s.sample(0, Vec2::new(0.25, 0.5), true).x - 0.0).abs() < 1e-6);
        assert!((s.sample(0, Vec2::new(0.75, 0.5), true).x - 1.0).abs() < 1e-6);
        // Half way between the centres: the mean of the linear values, not of the bytes.
        assert!((s.sample(0, Vec2::new(0.5, 0.5), true).x - 0.5).abs() < 1e-6);
        // sRGB 128 decodes to about 0.2158.
        let g = set(1, 1, vec![128, 128, 128, 255], Wrap::Repeat);
        assert!((g.sample(0, Vec2::new(0.3, 0.9), true).x - 0.2158).abs() < 1e-3);
        assert!((g.sample(0, Vec2::new(0.3, 0.9), false).x - 128.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn repeat_wraps_between_the_last_and_first_texel() {
        let s = set(2, 1, vec![0, 0, 0, 255, 255, 255, 255, 255], Wrap::Repeat);
        // u = 1.0 is between texel 1's centre (0.75) and texel 0's next centre (1.25).
        assert!((s.sample(0, Vec2::new(1.0, 0.5), true).x - 0.5).abs() < 1e-6);
        assert!((s.sample(0, Vec2::new(3.25, 0.5), true).x - 0.0).abs() < 1e-6);
        assert!((s.sample(0, Vec2::new(-0.25, 0.5), true).x - 1.0).abs() < 1e-6);
    }

    #[test]
    fn texture_transform_composes_offset_rotation_scale() {
        let r = TexRef { texture: 0, set: 0, transform: transform_matrix([0.5, 0.0], 0.0, [2.0, 3.0]) };
        assert_eq!(r.uv(Vec2::new(1.0, 1.0)), Vec2::new(2.5, 3.0));
        let r = TexRef { texture: 0, set: 0, transform: transform_matrix([0.0, 0.0], std::f32::consts::FRAC_PI_2, [1.0, 1.0]) };
        let uv = r.uv(Vec2::new(1.0, 0.0));
        assert!((uv - Vec2::new(0.0, -1.0)).length() < 1e-6, "{uv}");
    }

    fn png(w: u32, h: u32, rgba: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().unwrap();
        wr.write_image_data(rgba).unwrap();
        wr.finish().unwrap();
        out
    }

    #[test]
    fn the_same_image_is_decoded_once_while_it_is_held() {
        // Bytes no other test decodes (the cache is per process).
        let bytes = png(3, 1, &[1, 2, 3, 255, 4, 5, 6, 255, 7, 8, 9, 254]);
        let a = decode(&bytes, MAX_IMAGE_TEXELS).unwrap();
        let b = decode(&bytes, MAX_IMAGE_TEXELS).unwrap();
        assert!(Arc::ptr_eq(&a.rgba, &b.rgba), "a second decode must share the first one's pixels");
        assert_eq!((b.width, b.height, &b.rgba[..4]), (3, 1, &[1u8, 2, 3, 255][..]));
        // A hit still answers to the caller's budget.
        assert!(matches!(decode(&bytes, 2), Err(DecodeError::TooLarge(_))));
        // Once nothing holds it, it is decoded afresh (the cache holds no pixels itself).
        let weak = Arc::downgrade(&a.rgba);
        drop((a, b));
        assert!(weak.upgrade().is_none(), "the cache must not keep pixels alive");
        let c = decode(&bytes, MAX_IMAGE_TEXELS).unwrap();
        assert_eq!(&c.rgba[8..12], &[7, 8, 9, 254]);
    }

    #[test]
    fn scenes_built_twice_share_their_decoded_textures() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/scenes/textured.gltf");
        let opts = crate::scene::LoadOptions::default();
        let a = crate::scene::Scene::load(&path, &opts).unwrap();
        let b = crate::scene::Scene::load(&path, &opts).unwrap();
        let used: Vec<_> = a.textures.images.iter().zip(&b.textures.images).filter(|(x, _)| x.width > 0).collect();
        assert!(!used.is_empty(), "textured.gltf has decoded images");
        for (x, y) in used {
            assert!(Arc::ptr_eq(&x.rgba, &y.rgba), "an image was decoded twice");
        }
    }
}
