//! The pinhole camera: glTF perspective camera, node world transform, local −Z forward, +Y up.
//! [`Camera::look_at`] builds one from a position and a target (`--look-from`/`--look-at`, and
//! the automatic camera of a scene that has none).

use crate::sampling::{Sampler, Stream};
use glam::{Mat4, Vec3, Vec3A};

#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub origin: Vec3A,
    pub forward: Vec3A,
    pub right: Vec3A,
    pub up: Vec3A,
    /// tan(yfov / 2): the vertical half-extent of the image plane at distance 1.
    pub tan_half_fov: f32,
    /// The file's aspectRatio, used only to choose a default resolution.
    pub aspect: Option<f32>,
}

impl Camera {
    /// `None` when the transform is degenerate (zero scale, parallel axes).
    pub fn from_world(world: Mat4, yfov: f32, aspect: Option<f32>) -> Option<Camera> {
        let origin = Vec3A::from(world.transform_point3(Vec3::ZERO));
        let forward = Vec3A::from(world.transform_vector3(Vec3::NEG_Z)).try_normalize()?;
        let up0 = Vec3A::from(world.transform_vector3(Vec3::Y));
        // Gram–Schmidt, so a sheared transform still gives an orthonormal frame.
        let right = forward.cross(up0).try_normalize()?;
        let up = right.cross(forward);
        origin.is_finite().then_some(Camera { origin, forward, right, up, tan_half_fov: (yfov * 0.5).tan(), aspect })
    }

    /// A camera at `from` looking at `at` with +Y up (+Z when looking straight up or down),
    /// vertical field of view `yfov` radians. `None` when the two points coincide.
    pub fn look_at(from: Vec3A, at: Vec3A, yfov: f32) -> Option<Camera> {
        let forward = (at - from).try_normalize()?;
        let up0 = if forward.cross(Vec3A::Y).length_squared() < 1e-6 { Vec3A::Z } else { Vec3A::Y };
        let right = forward.cross(up0).try_normalize()?;
        let up = right.cross(forward);
        from.is_finite().then_some(Camera { origin: from, forward, right, up, tan_half_fov: (yfov * 0.5).tan(), aspect: None })
    }

    /// The vertical field of view in radians.
    pub fn yfov(&self) -> f32 {
        2.0 * self.tan_half_fov.atan()
    }

    /// The primary ray through film position (px, py) in pixels, (0, 0) the top-left corner
    /// of a `width` × `height` image; returns (origin, unit direction).
    #[inline]
    pub fn ray(&self, width: u32, height: u32, px: f32, py: f32) -> (Vec3A, Vec3A) {
        let aspect = width as f32 / height as f32;
        let x = (2.0 * px / width as f32 - 1.0) * self.tan_half_fov * aspect;
        let y = (1.0 - 2.0 * py / height as f32) * self.tan_half_fov;
        (self.origin, (self.forward + self.right * x + self.up * y).normalize())
    }

    /// Camera sample `s` of pixel (x, y): its ray, jittered within the pixel by the sample's
    /// pixel stream, and that stream (the path tracer draws on from it).
    pub fn pixel_ray(&self, seed: u64, width: u32, height: u32, x: u32, y: u32, s: u32) -> (Vec3A, Vec3A, Sampler) {
        let mut sampler = Sampler::new(seed, x, y, s, Stream::Pixel);
        let j = sampler.next_2d();
        let (o, d) = self.ray(width, height, x as f32 + j.x, y as f32 + j.y);
        (o, d, sampler)
    }

    /// The default resolution: 512 wide at the camera's aspect ratio (1 when it has none).
    pub fn default_resolution(&self, width: Option<u32>, height: Option<u32>) -> (u32, u32) {
        let a = self.aspect.unwrap_or(1.0);
        match (width, height) {
            (Some(w), Some(h)) => (w, h),
            (Some(w), None) => (w, ((w as f32 / a).round() as u32).max(1)),
            (None, Some(h)) => (((h as f32 * a).round() as u32).max(1), h),
            (None, None) => (512, ((512.0 / a).round() as u32).max(1)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_ray_looks_down_negative_z_and_corners_match_fov() {
        let c = Camera::from_world(Mat4::IDENTITY, std::f32::consts::FRAC_PI_2, None).unwrap();
        let (_, d) = c.ray(100, 100, 50.0, 50.0);
        assert!((d - Vec3A::NEG_Z).length() < 1e-6);
        // Top edge, centre column: 45° up for a 90° vertical fov.
        let (_, d) = c.ray(100, 100, 50.0, 0.0);
        assert!((d.y - d.z.abs()).abs() < 1e-5 && d.y > 0.0);
        // Right edge goes to +X (image x grows to the right).
        let (_, d) = c.ray(100, 100, 100.0, 50.0);
        assert!(d.x > 0.0);
    }

    #[test]
    fn look_at_points_the_centre_ray_at_the_target() {
        let c = Camera::look_at(Vec3A::new(1.0, 2.0, 5.0), Vec3A::new(1.0, 2.0, 0.0), 0.8).unwrap();
        let (o, d) = c.ray(64, 64, 32.0, 32.0);
        assert_eq!(o, Vec3A::new(1.0, 2.0, 5.0));
        assert!((d - Vec3A::NEG_Z).length() < 1e-6);
        // Same frame as an identity glTF camera: +Y up, +X right.
        assert!((c.up - Vec3A::Y).length() < 1e-6 && (c.right - Vec3A::X).length() < 1e-6);
        assert!((c.yfov() - 0.8).abs() < 1e-6);
        // Straight down still gives a frame.
        let c = Camera::look_at(Vec3A::new(0.0, 5.0, 0.0), Vec3A::ZERO, 0.8).unwrap();
        assert!(c.right.is_finite() && c.up.is_finite());
        assert!(Camera::look_at(Vec3A::ONE, Vec3A::ONE, 0.8).is_none());
    }

    #[test]
    fn default_resolution_follows_aspect() {
        let c = Camera::from_world(Mat4::IDENTITY, 1.0, Some(2.0)).unwrap();
        assert_eq!(c.default_resolution(None, None), (512, 256));
        assert_eq!(c.default_resolution(Some(100), None), (100, 50));
        assert_eq!(c.default_resolution(None, Some(100)), (200, 100));
    }
}
