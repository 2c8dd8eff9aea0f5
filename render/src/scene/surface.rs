//! What a hit sees of a surface: the shading normal (interpolated `NORMAL`, then the normal
//! map), the albedo (baseColorFactor × baseColorTexture × COLOR_0) and the emission
//! (emissive factor × strength × emissiveTexture).
//!
//! Tangents for normal maps come from `TANGENT` when the primitive has it, else from the
//! triangle's UV derivatives (one tangent per triangle, orthogonalised against the shading
//! normal). That is not MikkTSpace, so maps baked against MikkTSpace tangents can show faint
//! seams on meshes without `TANGENT`; exporters (Blender's included) can write it.

use super::{ATTR_COLOR, ATTR_NORMAL, ATTR_TANGENT, ATTR_UV0, ATTR_UV1, Scene, Vertex};
use crate::scene::texture::TexRef;
use glam::{Vec2, Vec3A};

/// A surface evaluated at one point.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    /// Unit shading normal on the front-face side convention (it may disagree with the
    /// geometric normal; [`crate::integrator::Interaction`] resolves the side).
    pub ns_front: Vec3A,
    pub albedo: Vec3A,
    pub emission: Vec3A,
}

impl Scene {
    /// The surface of triangle `prim` at barycentrics `b` (weights of vertices 1 and 2).
    #[inline]
    pub fn surface(&self, prim: u32, b: Vec2) -> SurfacePoint {
        let info = &self.triangles[prim as usize];
        let mat = &self.materials[info.material as usize];
        let textured = mat.base_color_texture.is_some() || mat.emissive_texture.is_some() || mat.normal_texture.is_some();
        if info.attrs == 0 && !textured {
            return SurfacePoint { ns_front: info.normal, albedo: mat.albedo, emission: mat.emission };
        }
        let w = [1.0 - b.x - b.y, b.x, b.y];
        let v: [&Vertex; 3] = if info.attrs == 0 {
            // Textured without any attributes: every UV is (0, 0).
            static ZERO: Vertex = Vertex { normal: [0.0; 3], tangent: [0.0; 4], uv: [[0.0; 2]; 2], color: [0.0; 4] };
            [&ZERO, &ZERO, &ZERO]
        } else {
            info.verts.map(|i| &self.vertices[i as usize])
        };
        let lerp3 =
            |f: &dyn Fn(&Vertex) -> [f32; 3]| Vec3A::from(f(v[0])) * w[0] + Vec3A::from(f(v[1])) * w[1] + Vec3A::from(f(v[2])) * w[2];
        let uv = |set: u8| -> Vec2 {
            let has = if set == 0 { info.attrs & ATTR_UV0 != 0 } else { info.attrs & ATTR_UV1 != 0 };
            if !has {
                return Vec2::ZERO;
            }
            let s = set as usize;
            Vec2::from(v[0].uv[s]) * w[0] + Vec2::from(v[1].uv[s]) * w[1] + Vec2::from(v[2].uv[s]) * w[2]
        };
        let lookup = |t: &TexRef, srgb: bool| self.textures.sample(t.texture, t.uv(uv(t.set)), srgb);

        let mut albedo = mat.albedo;
        if info.attrs & ATTR_COLOR != 0 {
            albedo *= lerp3(&|x| [x.color[0], x.color[1], x.color[2]]);
        }
        if let Some(t) = &mat.base_color_texture {
            albedo *= Vec3A::from(lookup(t, true).truncate());
        }
        let albedo = albedo.clamp(Vec3A::ZERO, Vec3A::ONE);
        let mut emission = mat.emission;
        if let Some(t) = &mat.emissive_texture {
            emission *= Vec3A::from(lookup(t, true).truncate());
        }

        let ng = info.normal;
        let mut ns = if info.attrs & ATTR_NORMAL != 0 { lerp3(&|x| x.normal).try_normalize().unwrap_or(ng) } else { ng };
        if let Some((t, scale)) = &mat.normal_texture {
            let c = lookup(t, false);
            let m = Vec3A::new((2.0 * c.x - 1.0) * scale, (2.0 * c.y - 1.0) * scale, 2.0 * c.z - 1.0);
            let (tangent, sign) = if info.attrs & ATTR_TANGENT != 0 {
                (lerp3(&|x| [x.tangent[0], x.tangent[1], x.tangent[2]]), if v[0].tangent[3] < 0.0 { -1.0 } else { 1.0 })
            } else {
                self.uv_tangent(prim, [uv_of(v[0], info.attrs, t.set), uv_of(v[1], info.attrs, t.set), uv_of(v[2], info.attrs, t.set)], ns)
            };
            // Gram–Schmidt against the (interpolated) normal; a degenerate tangent leaves the
            // normal unperturbed rather than producing NaNs.
            if let Some(tn) = (tangent - ns * ns.dot(tangent)).try_normalize() {
                let bt = ns.cross(tn) * sign;
                if let Some(n) = (tn * m.x + bt * m.y + ns * m.z).try_normalize() {
                    ns = n;
                }
            }
        }
        SurfacePoint { ns_front: ns, albedo, emission }
    }

    /// The tangent along +u of triangle `prim` from its UVs, and the bitangent sign: glTF's
    /// normal-map +Y points toward −v (its UV origin is the top-left corner).
    fn uv_tangent(&self, prim: u32, uv: [Vec2; 3], n: Vec3A) -> (Vec3A, f32) {
        let p = self.bvh.vertices(prim);
        let (dp1, dp2) = (p[1] - p[0], p[2] - p[0]);
        let (d1, d2) = (uv[1] - uv[0], uv[2] - uv[0]);
        let det = d1.x * d2.y - d2.x * d1.y;
        if det == 0.0 || !det.is_finite() {
            return (Vec3A::ZERO, 1.0);
        }
        let dpdu = (dp1 * d2.y - dp2 * d1.y) / det;
        let dpdv = (dp2 * d1.x - dp1 * d2.x) / det;
        let sign = if n.cross(dpdu).dot(dpdv) < 0.0 { 1.0 } else { -1.0 };
        (dpdu, sign)
    }
}

fn uv_of(v: &Vertex, attrs: u8, set: u8) -> Vec2 {
    let has = if set == 0 { attrs & ATTR_UV0 != 0 } else { attrs & ATTR_UV1 != 0 };
    if has { Vec2::from(v.uv[set as usize]) } else { Vec2::ZERO }
}
