//! Deterministic randomness and the warps from [0,1)² onto the shapes the integrators sample.
//!
//! Every random number is a pure function of (seed, pixel x, pixel y, sample index, dimension):
//! a [`Sampler`] is a counter-based stream, so nothing depends on thread, tile order or worker
//! (ARCHITECTURE.md invariant 1, ESTIMATOR.md "Deterministic randomness").

use glam::{Vec2, Vec3A};
use std::f32::consts::PI;

/// SplitMix64 finaliser: a cheap, well-mixed 64-bit permutation.
#[inline(always)]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A counter-based random stream for one (seed, pixel, sample, purpose) key.
///
/// The state is a key and a counter; each draw hashes (key, counter). Two samplers with
/// different keys are independent for all practical purposes.
#[derive(Clone, Debug)]
pub struct Sampler {
    key: u64,
    counter: u64,
}

/// Distinct purposes draw from distinct streams, so adding draws to one (e.g. the hemisphere's
/// cell jitter) never shifts another (e.g. the pixel's camera jitter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Camera rays and path tracing of a pixel sample.
    Pixel = 1,
    /// Jitter and path tracing of hemisphere cells at a first hit.
    Hemisphere = 2,
    /// Shadow rays of the explicit direct-light estimate at a first hit.
    Direct = 3,
}

impl Sampler {
    /// The stream for pixel (x, y), sample `index`, under `seed`.
    pub fn new(seed: u64, x: u32, y: u32, index: u32, stream: Stream) -> Self {
        let k = mix64(seed ^ 0x9e37_79b9_7f4a_7c15);
        let k = mix64(k ^ ((x as u64) << 32 | y as u64));
        let k = mix64(k ^ ((index as u64) << 8 | stream as u64));
        Self { key: k, counter: 0 }
    }

    /// A sub-stream, e.g. for one hemisphere cell: independent of the parent's later draws.
    pub fn fork(&self, salt: u64) -> Self {
        Self { key: mix64(self.key ^ mix64(salt.wrapping_add(0x632b_e59b_d9b4_e019))), counter: 0 }
    }

    #[inline(always)]
    pub fn next_u64(&mut self) -> u64 {
        self.counter = self.counter.wrapping_add(1);
        mix64(self.key.wrapping_add(self.counter.wrapping_mul(0x9e37_79b9_7f4a_7c15)))
    }

    /// Uniform in [0, 1): the top 24 bits, so the result is exactly representable and never 1.
    #[inline(always)]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    #[inline(always)]
    pub fn next_2d(&mut self) -> Vec2 {
        Vec2::new(self.next_f32(), self.next_f32())
    }
}

/// An orthonormal frame (t, b, n) around a unit normal n (Duff et al. 2017, branchless).
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    pub t: Vec3A,
    pub b: Vec3A,
    pub n: Vec3A,
}

impl Frame {
    #[inline(always)]
    pub fn new(n: Vec3A) -> Self {
        let sign = 1.0f32.copysign(n.z);
        let a = -1.0 / (sign + n.z);
        let b = n.x * n.y * a;
        let t = Vec3A::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
        let bb = Vec3A::new(b, sign + n.y * n.y * a, -n.y);
        Self { t, b: bb, n }
    }

    #[inline(always)]
    pub fn to_world(&self, v: Vec3A) -> Vec3A {
        self.t * v.x + self.b * v.y + self.n * v.z
    }

    #[inline(always)]
    pub fn to_local(&self, v: Vec3A) -> Vec3A {
        Vec3A::new(v.dot(self.t), v.dot(self.b), v.dot(self.n))
    }
}

/// Cosine-weighted hemisphere direction in local coordinates (z up); pdf = cos θ / π.
/// Malley's method on a concentric disk, so strata stay compact.
#[inline]
pub fn cosine_hemisphere(u: Vec2) -> Vec3A {
    let d = concentric_disk(u);
    let z = (1.0 - d.x * d.x - d.y * d.y).max(0.0).sqrt();
    Vec3A::new(d.x, d.y, z)
}

/// Shirley–Chiu concentric map of [0,1)² onto the unit disk.
#[inline]
pub fn concentric_disk(u: Vec2) -> Vec2 {
    let o = 2.0 * u - Vec2::ONE;
    if o.x == 0.0 && o.y == 0.0 {
        return Vec2::ZERO;
    }
    let (r, theta) = if o.x.abs() > o.y.abs() { (o.x, (PI / 4.0) * (o.y / o.x)) } else { (o.y, PI / 2.0 - (PI / 4.0) * (o.x / o.y)) };
    Vec2::new(r * theta.cos(), r * theta.sin())
}

/// Uniform barycentrics (b1, b2) on a triangle from [0,1)² (the square-root parameterisation),
/// so a jittered grid on the square stays stratified on the triangle.
#[inline]
pub fn uniform_triangle(u: Vec2) -> (f32, f32) {
    let su = u.x.sqrt();
    (1.0 - su, u.y * su)
}

/// The `i`-th of `n` jittered strata over [0,1)², on a grid as square as `n` allows
/// (n = 10 gives 5 × 2).
#[inline]
pub fn stratum_2d(i: u32, n: u32, jitter: Vec2) -> Vec2 {
    let (nx, ny) = grid_for(n);
    let ix = i % nx;
    let iy = (i / nx) % ny;
    Vec2::new((ix as f32 + jitter.x) / nx as f32, (iy as f32 + jitter.y) / ny as f32)
}

/// Factor n = nx · ny with nx ≥ ny as close as possible.
pub fn grid_for(n: u32) -> (u32, u32) {
    let n = n.max(1);
    let mut ny = (n as f32).sqrt() as u32;
    while ny > 1 && n % ny != 0 {
        ny -= 1;
    }
    (n / ny.max(1), ny.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_deterministic_and_distinct() {
        let a: Vec<f32> = (0..8).map(|_| 0.0).scan(Sampler::new(7, 3, 4, 5, Stream::Pixel), |s, _| Some(s.next_f32())).collect();
        let b: Vec<f32> = (0..8).map(|_| 0.0).scan(Sampler::new(7, 3, 4, 5, Stream::Pixel), |s, _| Some(s.next_f32())).collect();
        let c: Vec<f32> = (0..8).map(|_| 0.0).scan(Sampler::new(7, 4, 3, 5, Stream::Pixel), |s, _| Some(s.next_f32())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().all(|v| (0.0..1.0).contains(v)));
    }

    #[test]
    fn uniform_mean_and_variance() {
        let mut s = Sampler::new(1, 0, 0, 0, Stream::Pixel);
        let n = 200_000;
        let (mut m, mut m2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let v = s.next_f32() as f64;
            m += v;
            m2 += v * v;
        }
        m /= n as f64;
        m2 /= n as f64;
        assert!((m - 0.5).abs() < 0.005, "mean {m}");
        assert!((m2 - m * m - 1.0 / 12.0).abs() < 0.002, "var {}", m2 - m * m);
    }

    #[test]
    fn frame_is_orthonormal() {
        let mut s = Sampler::new(2, 0, 0, 0, Stream::Pixel);
        for _ in 0..1000 {
            let n = Vec3A::new(s.next_f32() - 0.5, s.next_f32() - 0.5, s.next_f32() - 0.5).normalize();
            let f = Frame::new(n);
            assert!((f.t.length() - 1.0).abs() < 1e-4 && (f.b.length() - 1.0).abs() < 1e-4);
            assert!(f.t.dot(f.b).abs() < 1e-4 && f.t.dot(n).abs() < 1e-4 && f.b.dot(n).abs() < 1e-4);
            assert!((f.t.cross(f.b) - n).length() < 1e-3, "right-handed");
        }
    }

    #[test]
    fn cosine_hemisphere_has_cosine_density() {
        // E[cos θ] under pdf cos θ/π is 2/3.
        let mut s = Sampler::new(3, 0, 0, 0, Stream::Pixel);
        let n = 100_000;
        let mean: f64 = (0..n).map(|_| cosine_hemisphere(s.next_2d()).z as f64).sum::<f64>() / n as f64;
        assert!((mean - 2.0 / 3.0).abs() < 0.005, "{mean}");
    }

    #[test]
    fn grid_factors() {
        assert_eq!(grid_for(10), (5, 2));
        assert_eq!(grid_for(16), (4, 4));
        assert_eq!(grid_for(7), (7, 1));
        assert_eq!(grid_for(1), (1, 1));
    }
}
