//! Pixel rectangles and the tile grid of a frame.

use serde::{Deserialize, Serialize};

/// A pixel rectangle in frame coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Rect {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

impl Rect {
    pub fn area(&self) -> usize {
        self.w as usize * self.h as usize
    }

    pub fn intersect(&self, o: &Rect) -> Rect {
        let x0 = self.x.max(o.x);
        let y0 = self.y.max(o.y);
        let x1 = (self.x + self.w).min(o.x + o.w);
        let y1 = (self.y + self.h).min(o.y + o.h);
        Rect { x: x0, y: y0, w: x1.saturating_sub(x0), h: y1.saturating_sub(y0) }
    }
}

/// Splits a frame into `tile`-sized rectangles, row by row (edge tiles are smaller).
pub fn plan_tiles(width: u32, height: u32, tile: u32) -> Vec<Rect> {
    let tile = tile.max(1);
    let mut out = Vec::new();
    for y in (0..height).step_by(tile as usize) {
        for x in (0..width).step_by(tile as usize) {
            out.push(Rect { x, y, w: tile.min(width - x), h: tile.min(height - y) });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_the_frame_once() {
        let tiles = plan_tiles(70, 33, 16);
        assert_eq!(tiles.len(), 5 * 3);
        let mut seen = vec![0u8; 70 * 33];
        for t in &tiles {
            for y in t.y..t.y + t.h {
                for x in t.x..t.x + t.w {
                    seen[(y * 70 + x) as usize] += 1;
                }
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
    }
}
