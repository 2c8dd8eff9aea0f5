//! A glTF primitive's vertex attributes beyond POSITION (NORMAL, TANGENT, TEXCOORD_0/1,
//! COLOR_0), read into world-space [`Vertex`]es.

use super::accessor::read_floats;
use super::{ATTR_COLOR, ATTR_NORMAL, ATTR_TANGENT, ATTR_UV0, ATTR_UV1, SceneError, Vertex, name};
use glam::{Mat3, Mat4, Vec3};
use gltf::accessor::Dimensions;

/// Reads NORMAL, TANGENT, TEXCOORD_0/1 and COLOR_0 of a primitive into world-space
/// [`Vertex`]es appended to `out`; returns which it had (0: none, nothing appended) and the
/// index of its first vertex. Non-finite values drop that attribute with a warning.
pub(super) fn read_vertex_attributes(
    prim: &gltf::Primitive,
    mesh: &gltf::Mesh,
    buffers: &[Vec<u8>],
    world: Mat4,
    count: usize,
    out: &mut Vec<Vertex>,
    warnings: &mut Vec<String>,
) -> Result<(u8, u32), SceneError> {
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
    if attrs == 0 {
        return Ok((0, 0));
    }
    let base = out.len();
    if base + count > u32::MAX as usize {
        return Err(SceneError::TooLarge("more than 2³² vertices with attributes".into()));
    }
    // Normals transform by the inverse transpose; tangents are directions on the surface.
    let normal_m = Mat3::from_mat4(world).inverse().transpose();
    let linear = Mat3::from_mat4(world);
    // A mirroring transform flips the handedness of the tangent frame.
    let w_sign = if world.determinant() < 0.0 { -1.0 } else { 1.0 };
    for i in 0..count {
        let mut v = Vertex::default();
        if let Some(n) = &normals {
            v.normal = (normal_m * Vec3::new(n[i][0], n[i][1], n[i][2])).normalize_or_zero().to_array();
        }
        if let Some(t) = &tangents {
            let d = (linear * Vec3::new(t[i][0], t[i][1], t[i][2])).normalize_or_zero();
            v.tangent = [d.x, d.y, d.z, if t[i][3] < 0.0 { -w_sign } else { w_sign }];
        }
        if let Some(u) = &uv0 {
            v.uv[0] = [u[i][0], u[i][1]];
        }
        if let Some(u) = &uv1 {
            v.uv[1] = [u[i][0], u[i][1]];
        }
        if let Some(c) = &colors {
            v.color = [c[i][0], c[i][1], c[i][2], if is_vec4_color { c[i][3] } else { 1.0 }];
        }
        out.push(v);
    }
    Ok((attrs, base as u32))
}
