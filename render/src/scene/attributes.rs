//! A primitive's vertex attributes — NORMAL, TANGENT, TEXCOORD_0/1, COLOR_0 — read once as
//! written ([`RawAttributes::read`]) and posed into world-space [`Vertex`]es by a node's world
//! transform ([`RawAttributes::pose`]): at the load for geometry that stays, at every frame for
//! a moving mesh.

use super::accessor::read_floats;
use super::{ATTR_COLOR, ATTR_NORMAL, ATTR_TANGENT, ATTR_UV0, ATTR_UV1, SceneError, Vertex, name};
use glam::{Mat3, Mat4, Vec3};
use gltf::accessor::Dimensions;

/// The attributes of one primitive as the file gives them (object space).
#[derive(Debug)]
pub(super) struct RawAttributes {
    /// [`ATTR_NORMAL`] | [`ATTR_TANGENT`] | ... of those present.
    pub attrs: u8,
    pub count: usize,
    normals: Option<Vec<[f32; 4]>>,
    tangents: Option<Vec<[f32; 4]>>,
    uv0: Option<Vec<[f32; 4]>>,
    uv1: Option<Vec<[f32; 4]>>,
    colors: Option<Vec<[f32; 4]>>,
    is_vec4_color: bool,
}

impl RawAttributes {
    /// Reads NORMAL, TANGENT, TEXCOORD_0/1 and COLOR_0 of a primitive of `count` vertices;
    /// `None` when it has none. Non-finite values drop that attribute with a warning.
    pub(super) fn read(
        prim: &gltf::Primitive,
        mesh: &gltf::Mesh,
        buffers: &[Vec<u8>],
        count: usize,
        warnings: &mut Vec<String>,
    ) -> Result<Option<RawAttributes>, SceneError> {
        use gltf::Semantic;
        let where_ = format!("mesh {} ({}) primitive {}", mesh.index(), name(mesh.name()), prim.index());
        let mut read = |sem: Semantic, what: &str, dims: &[Dimensions], normalized: bool| -> Result<Option<Vec<[f32; 4]>>, SceneError> {
            let Some(acc) = prim.get(&sem) else {
                return Ok(None);
            };
            let v = read_floats(&acc, buffers, what, dims, normalized)?;
            if v.len() != count {
                return Err(SceneError::Accessor {
                    accessor: acc.index(),
                    msg: format!("{what} has {} elements but POSITION has {count}", v.len()),
                });
            }
            if v.iter().any(|e| !e.iter().all(|c| c.is_finite())) {
                warnings.push(format!("{where_}: {what} (accessor {}) has non-finite values; the attribute is ignored", acc.index()));
                return Ok(None);
            }
            Ok(Some(v))
        };
        let normals = read(Semantic::Normals, "NORMAL", &[Dimensions::Vec3], false)?;
        let tangents = read(Semantic::Tangents, "TANGENT", &[Dimensions::Vec4], false)?;
        let uv0 = read(Semantic::TexCoords(0), "TEXCOORD_0", &[Dimensions::Vec2], true)?;
        let uv1 = read(Semantic::TexCoords(1), "TEXCOORD_1", &[Dimensions::Vec2], true)?;
        let colors = read(Semantic::Colors(0), "COLOR_0", &[Dimensions::Vec3, Dimensions::Vec4], true)?;
        let is_vec4_color = prim.get(&Semantic::Colors(0)).is_some_and(|a| a.dimensions() == Dimensions::Vec4);
        let mut attrs = 0u8;
        for (present, bit) in [
            (normals.is_some(), ATTR_NORMAL),
            (tangents.is_some(), ATTR_TANGENT),
            (uv0.is_some(), ATTR_UV0),
            (uv1.is_some(), ATTR_UV1),
            (colors.is_some(), ATTR_COLOR),
        ] {
            if present {
                attrs |= bit;
            }
        }
        Ok((attrs != 0).then_some(RawAttributes { attrs, count, normals, tangents, uv0, uv1, colors, is_vec4_color }))
    }

    /// The vertices under world transform `world`, written to `out` (`count` of them).
    pub(super) fn pose(&self, world: Mat4, out: &mut [Vertex]) {
        // Normals transform by the inverse transpose; tangents are directions on the surface.
        let normal_m = Mat3::from_mat4(world).inverse().transpose();
        let linear = Mat3::from_mat4(world);
        // A mirroring transform flips the handedness of the tangent frame.
        let w_sign = if world.determinant() < 0.0 { -1.0 } else { 1.0 };
        for (i, v) in out.iter_mut().enumerate().take(self.count) {
            *v = Vertex::default();
            if let Some(n) = &self.normals {
                v.normal = (normal_m * Vec3::new(n[i][0], n[i][1], n[i][2])).normalize_or_zero().to_array();
            }
            if let Some(t) = &self.tangents {
                let d = (linear * Vec3::new(t[i][0], t[i][1], t[i][2])).normalize_or_zero();
                v.tangent = [d.x, d.y, d.z, if t[i][3] < 0.0 { -w_sign } else { w_sign }];
            }
            if let Some(u) = &self.uv0 {
                v.uv[0] = [u[i][0], u[i][1]];
            }
            if let Some(u) = &self.uv1 {
                v.uv[1] = [u[i][0], u[i][1]];
            }
            if let Some(c) = &self.colors {
                v.color = [c[i][0], c[i][1], c[i][2], if self.is_vec4_color { c[i][3] } else { 1.0 }];
            }
        }
    }
}
