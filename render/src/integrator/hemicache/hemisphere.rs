//! The hemisphere of cells at a first diffuse hit: Nz × Nφ cells uniform in z = cos θ and in
//! azimuth, so every cell subtends Ω = 2π / (Nz·Nφ) (paper §1; ESTIMATOR.md "Cells").

use glam::{Vec2, Vec3A};
use std::f32::consts::TAU;

#[derive(Clone, Copy, Debug)]
pub struct CellGrid {
    pub nz: u32,
    pub nphi: u32,
    /// Super-cell edge in cells.
    pub s: u32,
}

impl CellGrid {
    pub fn cells(&self) -> usize {
        (self.nz * self.nphi) as usize
    }

    pub fn supercells(&self) -> usize {
        self.cells() / (self.s * self.s) as usize
    }

    #[inline(always)]
    pub fn cell_index(&self, k: u32, j: u32) -> usize {
        (k * self.nphi + j) as usize
    }

    /// The super-cell holding cell (k, j).
    #[inline(always)]
    pub fn supercell_of(&self, k: u32, j: u32) -> usize {
        ((k / self.s) * (self.nphi / self.s) + j / self.s) as usize
    }

    /// A jittered direction inside super-cell `sc` (local frame, z up), and the cell it lands in:
    /// z = (k + u1)/Nz, φ = 2π (j + u2)/Nφ over the super-cell's range.
    #[inline]
    pub fn sample_supercell(&self, sc: usize, u: Vec2) -> (Vec3A, u32, u32) {
        let per_row = self.nphi / self.s;
        let (sk, sj) = ((sc as u32) / per_row, (sc as u32) % per_row);
        let zf = (sk * self.s) as f32 + u.x * self.s as f32;
        let pf = (sj * self.s) as f32 + u.y * self.s as f32;
        let k = (zf as u32).min(sk * self.s + self.s - 1);
        let j = (pf as u32).min(sj * self.s + self.s - 1);
        let z = (zf / self.nz as f32).min(1.0);
        let phi = TAU * pf / self.nphi as f32;
        let r = (1.0 - z * z).max(0.0).sqrt();
        (Vec3A::new(r * phi.cos(), r * phi.sin(), z), k, j)
    }

    /// The cell of a unit direction with local z = `z` > 0 and azimuth `phi` ∈ [0, 2π).
    #[inline(always)]
    pub fn cell_of(&self, z: f32, phi: f32) -> (u32, u32) {
        let k = ((z * self.nz as f32) as u32).min(self.nz - 1);
        let j = ((phi * (self.nphi as f32 / TAU)) as u32).min(self.nphi - 1);
        (k, j)
    }
}

/// φ = atan2(y, x) mapped to [0, 2π), exactly (the paper's projection).
#[inline(always)]
pub fn azimuth_exact(y: f32, x: f32) -> f32 {
    let a = y.atan2(x);
    if a < 0.0 { a + TAU } else { a }
}

/// φ = atan2(y, x) in [0, 2π) by a degree-11 odd minimax polynomial on [0, 1] and octant folding;
/// max error under 2e-5 rad (tested), far below a cell's width (2π/64 ≈ 0.1 rad), so binning agrees with
/// the exact version except for points within 1e-5 rad of a cell edge.
#[inline(always)]
pub fn azimuth_fast(y: f32, x: f32) -> f32 {
    // Branch-free (selects only), so the projection's first pass vectorises.
    let (ax, ay) = (x.abs(), y.abs());
    let a = ax.min(ay) / ax.max(ay).max(f32::MIN_POSITIVE);
    let s = a * a;
    let r = a * (0.999_977_26 + s * (-0.332_623_47 + s * (0.193_543_46 + s * (-0.116_432_87 + s * (0.052_653_32 + s * -0.011_721_20)))));
    let r = if ay > ax { std::f32::consts::FRAC_PI_2 - r } else { r };
    let r = if x < 0.0 { std::f32::consts::PI - r } else { r };
    let r = if y < 0.0 { TAU - r } else { r };
    if r >= TAU { 0.0 } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_azimuth_matches_atan2() {
        let mut worst = 0.0f32;
        for i in 0..10_000 {
            let t = i as f32 * 0.000_628_3;
            let (y, x) = (t.sin() * 3.0, t.cos() * 3.0);
            let d = (azimuth_fast(y, x) - azimuth_exact(y, x)).abs();
            worst = worst.max(d.min(TAU - d)); // 0 and 2π are the same azimuth
            assert!((0.0..TAU).contains(&azimuth_fast(y, x)));
        }
        assert!(worst < 2e-5, "{worst}");
    }

    #[test]
    fn supercell_samples_land_in_their_supercell() {
        let g = CellGrid { nz: 8, nphi: 16, s: 2 };
        for sc in 0..g.supercells() {
            for u in [Vec2::new(0.0, 0.0), Vec2::new(0.999, 0.999), Vec2::new(0.3, 0.7)] {
                let (d, k, j) = g.sample_supercell(sc, u);
                assert_eq!(g.supercell_of(k, j), sc);
                assert!((d.length() - 1.0).abs() < 1e-5 && d.z >= 0.0);
                let (k2, j2) = g.cell_of(d.z, azimuth_exact(d.y, d.x));
                assert_eq!(g.supercell_of(k2, j2), sc, "direction re-projects into its super-cell");
            }
        }
    }
}
