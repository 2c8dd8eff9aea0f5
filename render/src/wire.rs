//! The wire form of a film (a rendered tile): channel names and planar little-endian f32
//! pixels. Workers encode, the coordinator decodes and stores; the decoder refuses any byte
//! count that does not match the rectangle, so a torn or hostile message cannot mis-stitch.

use crate::film::{Channel, Film};
use crate::rect::Rect;

/// Channel names and planar little-endian f32 pixels.
pub fn encode_film(film: &Film) -> (Vec<String>, Vec<u8>) {
    let names = film.channels.iter().map(|c| c.name.clone()).collect();
    let mut bytes = Vec::with_capacity(film.channels.len() * film.rect.area() * 4);
    for c in &film.channels {
        for v in &c.data {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    (names, bytes)
}

/// The inverse of [`encode_film`]; refuses a byte count that does not match.
pub fn decode_film(rect: Rect, names: &[String], bytes: &[u8]) -> Result<Film, String> {
    let n = rect.area();
    // A zero-area tile is never planned; the fuzzer found that one made `chunks_exact(0)` panic.
    if n == 0 {
        return Err(format!("tile {}x{} has no pixels", rect.w, rect.h));
    }
    // Checked: a hostile rectangle must not wrap the expected size around to the actual one,
    // nor (with no channels, found by the fuzzer) wrap one channel's size to a zero chunk.
    let sizes = n.checked_mul(4).and_then(|c| Some((c, names.len().checked_mul(c)?)));
    let per_channel = match sizes {
        Some((per_channel, total)) if total == bytes.len() => per_channel,
        _ => {
            return Err(format!(
                "tile {}x{} with {} channels needs {} bytes, got {}",
                rect.w,
                rect.h,
                names.len(),
                sizes.map(|(_, t)| t.to_string()).unwrap_or_else(|| "more than usize::MAX".into()),
                bytes.len()
            ));
        }
    };
    let channels = names
        .iter()
        .zip(bytes.chunks_exact(per_channel).chain(std::iter::repeat(&[][..])))
        .map(|(name, chunk)| Channel {
            name: name.clone(),
            data: chunk.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
        })
        .collect();
    Ok(Film { rect, channels })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn film_wire_form_round_trips_bit_for_bit() {
        let rect = Rect { x: 3, y: 5, w: 4, h: 2 };
        let mut f = Film::new(rect, &["R", "G", "B", "samples"]);
        for (c, ch) in f.channels.iter_mut().enumerate() {
            for (i, v) in ch.data.iter_mut().enumerate() {
                *v = (i as f32 - 3.5) * (c as f32 + 0.1);
            }
        }
        f.channels[0].data[1] = f32::NAN;
        let (names, bytes) = encode_film(&f);
        let g = decode_film(rect, &names, &bytes).unwrap();
        for (a, b) in f.channels.iter().zip(&g.channels) {
            assert_eq!(a.name, b.name);
            let bits = |v: &Vec<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.data), bits(&b.data));
        }
        assert!(decode_film(rect, &names, &bytes[1..]).is_err());
        // Found by fuzzing: zero-area tiles, and sizes that overflow.
        assert!(decode_film(Rect { w: 0, ..rect }, &names, &[]).unwrap_err().contains("no pixels"));
        assert!(decode_film(Rect { x: 0, y: 0, w: 1 << 31, h: 1 << 31 }, &names, &[]).is_err());
        assert!(decode_film(Rect { x: 0, y: 0, w: 1 << 31, h: 1 << 31 }, &[], &[]).is_err());
    }
}
