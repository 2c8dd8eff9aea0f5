//! The denoiser's auxiliary features: per pixel, the albedo and the normal of what the camera
//! sees, averaged over the pixel's samples with the same box filter as the beauty (OIDN needs
//! all its inputs filtered alike, or edges come out wrong).
//!
//! OIDN's convention for perfect specular surfaces is to follow them to the first non-delta
//! hit: behind a mirror the features are those of the reflected diffuse surface, its albedo
//! tinted by the mirrors' reflectance, so reflections are denoised with the detail of what they
//! show instead of a flat mirror colour. A sample that escapes (or ends in a chain of mirrors)
//! contributes zero albedo and a zero normal.

use crate::film::Film;
use glam::Vec3A;

/// The EXR channel names of the features, in the order [`AuxSum::write`] writes them; every
/// method's film ends with them.
pub const AUX_CHANNELS: [&str; 6] = ["albedo.R", "albedo.G", "albedo.B", "normal.X", "normal.Y", "normal.Z"];

/// One camera sample's features.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Aux {
    /// In [0, 1] per channel, as OIDN requires.
    pub albedo: Vec3A,
    /// World space, unit length (the side the ray arrived from).
    pub normal: Vec3A,
}

impl Aux {
    /// The features of a diffuse hit of reflectance `albedo` and normal `normal`, reached
    /// through mirrors of combined reflectance `throughput` (one for a direct hit).
    #[inline]
    pub fn at(throughput: Vec3A, albedo: Vec3A, normal: Vec3A) -> Aux {
        Aux { albedo: (throughput * albedo).clamp(Vec3A::ZERO, Vec3A::ONE), normal }
    }
}

/// The running sum of a pixel's features (f64, like the beauty's, so large sample counts do
/// not lose precision).
#[derive(Clone, Copy, Debug, Default)]
pub struct AuxSum {
    sum: [f64; 6],
}

impl AuxSum {
    #[inline]
    pub fn add(&mut self, a: Aux) {
        let v = [a.albedo.x, a.albedo.y, a.albedo.z, a.normal.x, a.normal.y, a.normal.z];
        for (s, v) in self.sum.iter_mut().zip(v) {
            *s += v as f64;
        }
    }

    /// Writes the mean over `n` samples into channels `first..first + 6` of pixel (x, y).
    /// The averaged normal is left unnormalised: OIDN accepts any length in [-1, 1].
    #[inline]
    pub fn write(&self, film: &mut Film, first: usize, x: u32, y: u32, n: u32) {
        let inv = 1.0 / n.max(1) as f64;
        for (k, s) in self.sum.iter().enumerate() {
            film.set(first + k, x, y, (s * inv) as f32);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rect::Rect;

    #[test]
    fn albedo_is_clamped_and_the_mean_is_written_in_channel_order() {
        let a = Aux::at(Vec3A::splat(0.5), Vec3A::new(4.0, 1.0, -1.0), Vec3A::Z);
        assert_eq!(a.albedo, Vec3A::new(1.0, 0.5, 0.0));
        let mut sum = AuxSum::default();
        sum.add(a);
        sum.add(Aux::default());
        let mut film = Film::new(Rect { x: 3, y: 2, w: 1, h: 1 }, &AUX_CHANNELS);
        sum.write(&mut film, 0, 3, 2, 2);
        let got: Vec<f32> = film.channels.iter().map(|c| c.data[0]).collect();
        assert_eq!(got, vec![0.5, 0.25, 0.0, 0.0, 0.0, 0.5]);
    }
}
