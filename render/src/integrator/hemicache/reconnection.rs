//! The reconnection shift of `--reuse restir`: a neighbour's first-bounce hit y, reached from
//! its own first hit q, is reused at x by connecting x to y (ReSTIR GI, Ouyang et al. 2021).
//!
//! Every density here is per unit area at y, the one measure all pixels share, so no Jacobian
//! is written out: the solid-angle form's |J| = (cos φ_x / cos φ_q) · ‖q − y‖² / ‖x − y‖² (φ
//! the angles at y) is exactly the ratio of the two area-measure conversions cos φ / ‖· − y‖²
//! that [`area_pdf`] applies at x and at q.

use super::projection::PARALLAX_LIMIT;
use crate::bvh::{Bvh, offset_origin};
use crate::stats::RayCounts;
use glam::Vec3A;
use std::f32::consts::FRAC_1_PI;

/// A first diffuse hit, as far as the shift needs it.
#[derive(Clone, Copy, Debug)]
pub struct Vertex {
    pub p: Vec3A,
    /// Geometric normal on the arrival side.
    pub n: Vec3A,
    /// Shading normal (same side as `n`).
    pub ns: Vec3A,
    /// Distance travelled from the camera (through mirrors) to it.
    pub depth: f32,
}

/// Neighbours whose geometric normals differ more than this are never candidates (ReSTIR GI's
/// normal test): their hemispheres differ, so their samples would mostly be rejected anyway.
const MIN_NORMAL_COS: f32 = 0.9;
/// ... nor those whose camera distance differs by more than this fraction (the depth test).
const MAX_DEPTH_RATIO: f32 = 0.1;

/// Is q a neighbour x may take candidates from (a test on the two vertices alone, so it
/// decides which MIS domains exist without looking at any sample)?
pub fn similar(x: &Vertex, q: &Vertex) -> bool {
    x.n.dot(q.n) >= MIN_NORMAL_COS && (x.depth - q.depth).abs() <= MAX_DEPTH_RATIO * x.depth
}

/// The density of the cosine lobe at `v` toward `w` (above the geometric surface): a direction
/// sampled around `ns` that fell below the geometric surface was mirrored up
/// ([`crate::integrator::Interaction::to_upper`]), so both preimages count. On flat faces this
/// is cos θ / π.
#[inline]
fn lobe_pdf(v: &Vertex, w: Vec3A) -> f32 {
    let c = w.dot(v.n);
    if c <= 0.0 {
        return 0.0;
    }
    let mirrored = w - v.n * (2.0 * c);
    (v.ns.dot(w).max(0.0) + v.ns.dot(mirrored).max(0.0)) * FRAC_1_PI
}

/// Density per unit area with which `v`'s cosine-sampled bounce lands on y (normal `ny` on the
/// side its ray arrived from), visibility left out; zero when v is behind that side (it would
/// see y's other face, whose radiance is another quantity).
#[inline]
pub fn area_pdf(v: &Vertex, y: Vec3A, ny: Vec3A) -> f32 {
    let d = y - v.p;
    let r2 = d.length_squared();
    if r2 <= 0.0 {
        return 0.0;
    }
    let w = d / r2.sqrt();
    let cos_y = -w.dot(ny);
    if cos_y <= 0.0 {
        return 0.0;
    }
    lobe_pdf(v, w) * cos_y / r2
}

/// Ward's validity radius, applied as the shift's domain: y reached from q is reused at x only
/// if x lies within [`PARALLAX_LIMIT`] of y's distance from q (beyond it the reconnection's
/// Jacobian and the unseen occluders make the candidate mostly noise). The same test decides
/// whether q could have produced x's own sample, so the MIS weights stay a partition of unity.
#[inline]
pub fn valid(x: Vec3A, q: Vec3A, y: Vec3A) -> bool {
    (x - q).length_squared() <= PARALLAX_LIMIT * PARALLAX_LIMIT * (y - q).length_squared()
}

/// One shadow ray between a vertex and a cached hit, offset off both surfaces.
pub fn unoccluded(bvh: &Bvh, v: &Vertex, y: Vec3A, ny: Vec3A, rays: &mut RayCounts) -> bool {
    rays.shadow += 1;
    let d = y - v.p;
    let o = offset_origin(v.p, v.n, d);
    let e = offset_origin(y, ny, -d);
    let span = e - o;
    let dist = span.length();
    dist <= 0.0 || !bvh.occluded(o, span / dist, dist * (1.0 - 1e-4))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The area density is the solid-angle density times cos φ / r², and the lobe integrates to
    /// one: a Monte Carlo integral of area_pdf over a large plane facing the vertex is ≈ 1.
    #[test]
    fn area_pdf_integrates_to_one_over_an_enclosing_plane() {
        let v = Vertex { p: Vec3A::ZERO, n: Vec3A::Z, ns: Vec3A::Z, depth: 1.0 };
        // The plane z = 1, normal −z (facing v), over [−L, L]²; the lobe's mass beyond it is
        // the fraction of cos θ beyond 45°·… small for L = 200.
        let (l, n) = (200.0f32, 400);
        let mut sum = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                let (u, w) = ((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32);
                // A change of variables x = tan(a) concentrates samples near the centre.
                let (a, b) = ((u * 2.0 - 1.0) * l.atan(), (w * 2.0 - 1.0) * l.atan());
                let (x, y) = (a.tan(), b.tan());
                let jac = (1.0 + x * x) * (1.0 + y * y) * (2.0 * l.atan()).powi(2) / (n * n) as f32;
                sum += (area_pdf(&v, Vec3A::new(x, y, 1.0), -Vec3A::Z) * jac) as f64;
            }
        }
        assert!((sum - 1.0).abs() < 0.01, "{sum}");
        // Seen from behind (normal +z), nothing: that is the plane's other face.
        assert_eq!(area_pdf(&v, Vec3A::new(0.0, 0.0, 1.0), Vec3A::Z), 0.0);
        // A tilted shading normal: a grazing direction also gets the density of its mirror image
        // below the surface (the folded lobe), so more than cos θ_s / π.
        let t = Vertex { ns: Vec3A::new(0.6, 0.0, 0.8), ..v };
        let w = Vec3A::new(0.99, 0.0, 0.141).normalize();
        assert!(lobe_pdf(&t, w) > t.ns.dot(w) * FRAC_1_PI + 0.1);
        assert!(valid(Vec3A::ZERO, Vec3A::new(0.2, 0.0, 0.0), Vec3A::new(0.0, 0.0, 1.0)));
        assert!(!valid(Vec3A::ZERO, Vec3A::new(0.3, 0.0, 0.0), Vec3A::new(0.0, 0.0, 1.0)));
    }
}
