//! The camera path of the hemicache's integrators: through mirrors to the first diffuse hit,
//! where each estimates the direct and the indirect light; and the one cosine-sampled bounce
//! from there that `--reuse control` and `--reuse restir` both trace.

use crate::bvh::offset_origin;
use crate::denoise::aux::Aux;
use crate::integrator::path::{FirstSegment, PathTracer};
use crate::integrator::{Interaction, reflect};
use crate::sampling::{Frame, Sampler, Stream, cosine_hemisphere};
use crate::scene::{MaterialKind, Scene};
use crate::stats::RayCounts;
use glam::Vec3A;

/// Where a camera path ends.
pub(super) enum CameraPath {
    /// It left the scene, went black or used its `max_depth` segments: its radiance and the
    /// denoiser's features (those of a black surface, else none).
    Ended(Vec3A, Aux),
    /// It reached a diffuse surface with some albedo: the hit, the throughput and radiance
    /// gathered on the way, the distance travelled and the features there.
    Diffuse { si: Interaction, beta: Vec3A, l: Vec3A, travelled: f32, aux: Aux },
}

/// Follows the ray (`o`, `d`) through mirrors, at most `max_depth` segments.
pub(super) fn to_first_diffuse(scene: &Scene, mut o: Vec3A, mut d: Vec3A, max_depth: u32, rays: &mut RayCounts) -> CameraPath {
    let (mut beta, mut l, mut travelled) = (Vec3A::ONE, Vec3A::ZERO, 0.0f32);
    for _ in 0..max_depth {
        rays.camera += 1;
        let Some(hit) = scene.bvh.intersect(o, d, f32::INFINITY) else {
            return CameraPath::Ended(l + beta * scene.background, Aux::default());
        };
        let si = Interaction::new(scene, o, d, &hit);
        travelled += hit.t;
        l += beta * si.emitted(scene);
        if si.material(scene).kind == MaterialKind::Mirror {
            beta *= si.albedo;
            if beta.max_element() <= 0.0 {
                break;
            }
            d = si.to_upper(reflect(d, si.ns));
            o = offset_origin(si.p, si.n, d);
            continue;
        }
        let aux = Aux::at(beta, si.albedo, si.ns);
        if si.albedo.max_element() <= 0.0 {
            return CameraPath::Ended(l, aux);
        }
        return CameraPath::Diffuse { si, beta, l, travelled, aux };
    }
    CameraPath::Ended(l, Aux::default())
}

/// The bounce from `si` (`frame` is its shading frame) of camera sample `key`: a cosine-sampled
/// direction from the sample's hemisphere stream, path traced with NEE-sampled emitters left
/// out of its first hit. Returns the direction in `frame`'s coordinates and in the world, the
/// radiance it brings (zero when not finite) and its first hit.
pub(super) fn bounce(
    tracer: &PathTracer,
    si: &Interaction,
    frame: &Frame,
    seed: u64,
    key: (u32, u32, u32),
    rays: &mut RayCounts,
) -> (Vec3A, Vec3A, Vec3A, Option<Interaction>) {
    let mut hs = Sampler::new(seed, key.0, key.1, key.2, Stream::Hemisphere);
    let local = cosine_hemisphere(hs.next_2d());
    let dir = si.to_upper(frame.to_world(local));
    let traced = tracer.trace(offset_origin(si.p, si.n, dir), dir, FirstSegment::CellExcludingEmission, &mut hs, rays);
    let lw = if traced.radiance.is_finite() { traced.radiance } else { Vec3A::ZERO };
    (local, dir, lw, traced.first_hit)
}
