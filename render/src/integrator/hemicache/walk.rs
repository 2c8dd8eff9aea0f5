//! The order a tile's pixels are visited in (ARCHITECTURE.md invariant 2): locality-preserving, so each
//! pixel's neighbours on screen were shaded just before it and their points are in the cache.

use crate::rect::Rect;
use crate::settings::Walk;

pub fn order(rect: Rect, walk: Walk) -> Vec<(u32, u32)> {
    match walk {
        Walk::Serpentine => serpentine(rect),
        Walk::Hilbert => hilbert(rect),
    }
}

fn serpentine(r: Rect) -> Vec<(u32, u32)> {
    let mut v = Vec::with_capacity(r.area());
    for row in 0..r.h {
        for i in 0..r.w {
            let col = if row % 2 == 0 { i } else { r.w - 1 - i };
            v.push((r.x + col, r.y + row));
        }
    }
    v
}

/// A Hilbert curve over the smallest power-of-two square holding the tile, clipped to it.
fn hilbert(r: Rect) -> Vec<(u32, u32)> {
    let side = r.w.max(r.h).max(1).next_power_of_two();
    let mut v = Vec::with_capacity(r.area());
    for d in 0..(side as u64 * side as u64) {
        let (x, y) = d2xy(side, d);
        if x < r.w && y < r.h {
            v.push((r.x + x, r.y + y));
        }
    }
    v
}

/// Index along the Hilbert curve → (x, y) (the classic iterative conversion).
fn d2xy(n: u32, d: u64) -> (u32, u32) {
    let (mut x, mut y) = (0u32, 0u32);
    let mut t = d;
    let mut s = 1u32;
    while s < n {
        let rx = (1 & (t / 2)) as u32;
        let ry = (1 & (t ^ rx as u64)) as u32;
        if ry == 0 {
            if rx == 1 {
                x = s - 1 - x;
                y = s - 1 - y;
            }
            std::mem::swap(&mut x, &mut y);
        }
        x += s * rx;
        y += s * ry;
        t /= 4;
        s *= 2;
    }
    (x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walks_visit_every_pixel_once_and_step_to_neighbours() {
        let r = Rect { x: 3, y: 5, w: 7, h: 6 };
        for w in [Walk::Serpentine, Walk::Hilbert] {
            let o = order(r, w);
            assert_eq!(o.len(), r.area());
            let mut s = o.clone();
            s.sort();
            s.dedup();
            assert_eq!(s.len(), r.area());
            if w == Walk::Serpentine {
                for p in o.windows(2) {
                    let d = (p[0].0 as i32 - p[1].0 as i32).abs() + (p[0].1 as i32 - p[1].1 as i32).abs();
                    assert_eq!(d, 1);
                }
            }
        }
        // On a power-of-two square the Hilbert walk also moves one pixel at a time.
        let o = order(Rect { x: 0, y: 0, w: 8, h: 8 }, Walk::Hilbert);
        for p in o.windows(2) {
            let d = (p[0].0 as i32 - p[1].0 as i32).abs() + (p[0].1 as i32 - p[1].1 as i32).abs();
            assert_eq!(d, 1);
        }
    }
}
