//! The walked triangles laid out in BVH primitive order, so a hit's primitive id indexes every
//! per-triangle array directly (obvhs's `primitive_indices` is that order): one flat tree when
//! nothing moves, else the static part's tree first and each moving mesh's bottom level after
//! it. Area lights are numbered after the punctual lights, one per emissive primitive instance
//! that kept any triangles.

use super::cutouts::build_cutouts;
use super::gltf_walk::{RawTriangle, Walked};
use super::rig::{AreaLight, Geometry, Instance, ObjectTriangle, bounds_of, shading_attrs};
use super::texture::TextureSet;
use super::{Material, NO_LIGHT, TriangleInfo, Vertex};
use crate::bvh::{Blas, Bvh};
use glam::Vec3A;
use obvhs::aabb::Aabb;
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use std::sync::Arc;

/// Lays `w`'s triangles out; area lights get indices from `first_area_light` on.
pub(super) fn lay_out(w: Walked, first_area_light: u32, materials: &[Material], textures: &Arc<TextureSet>) -> (Geometry, Vec<AreaLight>) {
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); w.emitter_groups.len()];
    let verts: Vec<[Vec3A; 3]> = w.tris.iter().map(|t| t.v).collect();
    let moving: Vec<_> = w.moving.into_iter().filter(|m| !m.tris.is_empty()).collect();
    if moving.is_empty() {
        let (mut bvh, order) = Bvh::build(&verts);
        let mut triangles = static_infos(&w.tris, &order, &w.vertices, &mut members);
        let area = area_lights(members, &w.emitter_groups);
        for (t, light) in numbered(&area, first_area_light) {
            triangles[t as usize].light = light;
        }
        bvh.cutouts = build_cutouts(&triangles, &w.vertices, materials, textures);
        let geometry = Geometry::Still {
            bvh: Arc::new(bvh),
            triangles: Arc::new(triangles),
            vertices: Arc::new(w.vertices),
            bounds: bounds_of(verts.iter()),
        };
        return (geometry, area);
    }
    let (statics, order) = match verts.is_empty() {
        true => (None, Vec::new()),
        false => {
            let (blas, order) = Blas::build(&verts, false);
            (Some(blas), order)
        }
    };
    let mut static_infos = static_infos(&w.tris, &order, &w.vertices, &mut members);
    let static_tris: Vec<RtTriangle> =
        order.iter().map(|&i| verts[i as usize]).map(|[v0, v1, v2]| RtTriangle::from(&Triangle { v0, v1, v2 })).collect();
    let mut instances = Vec::with_capacity(moving.len());
    let mut first = static_tris.len() as u32;
    for m in moving {
        let object: Vec<[Vec3A; 3]> = m.tris.iter().map(|(t, _)| t.v.map(Vec3A::from)).collect();
        let (blas, order) = Blas::build(&object, true);
        let mut tris: Vec<ObjectTriangle> = Vec::with_capacity(order.len());
        for (k, &i) in order.iter().enumerate() {
            let (t, group) = m.tris[i as usize];
            if group != NO_LIGHT {
                members[group as usize].push(first + k as u32);
            }
            tris.push(t);
        }
        first += tris.len() as u32;
        instances.push(Instance { visit: m.visit, blas: Arc::new(blas), tris, attributes: m.attributes });
    }
    let n_static = static_infos.len() as u32;
    let area = area_lights(members, &w.emitter_groups);
    // Instances follow one another in triangle order.
    let starts: Vec<u32> = instances.iter().scan(n_static, |s, i| Some(std::mem::replace(s, *s + i.tris.len() as u32))).collect();
    for (t, light) in numbered(&area, first_area_light) {
        if t < n_static {
            static_infos[t as usize].light = light;
        } else {
            let k = starts.partition_point(|&s| s <= t) - 1;
            instances[k].tris[(t - starts[k]) as usize].light = light;
        }
    }
    let geometry = Geometry::Moving {
        statics: statics.map(Arc::new),
        static_tris,
        static_bounds: if verts.is_empty() { Aabb::empty() } else { bounds_of(verts.iter()) },
        static_infos,
        instances,
        vertices: w.vertices,
    };
    (geometry, area)
}

/// The static triangles' [`TriangleInfo`]s in primitive order `order`, each emissive one listed
/// under its group in `members`.
fn static_infos(tris: &[RawTriangle], order: &[u32], vertices: &[Vertex], members: &mut [Vec<u32>]) -> Vec<TriangleInfo> {
    let mut out = Vec::with_capacity(order.len());
    for (new_index, &old) in order.iter().enumerate() {
        let t = &tris[old as usize];
        let n = (t.v[1] - t.v[0]).cross(t.v[2] - t.v[0]);
        let area = 0.5 * n.length();
        if t.emitter_group != NO_LIGHT {
            members[t.emitter_group as usize].push(new_index as u32);
        }
        let normal = n.normalize();
        let attrs = shading_attrs(t.attrs, t.verts, normal, vertices);
        out.push(TriangleInfo { normal, material: t.material, light: NO_LIGHT, area, verts: t.verts, attrs });
    }
    out
}

/// One area light per group that kept any triangles.
fn area_lights(members: Vec<Vec<u32>>, radiance: &[Vec3A]) -> Vec<AreaLight> {
    members
        .into_iter()
        .zip(radiance)
        .filter(|(t, _)| !t.is_empty())
        .map(|(triangles, &radiance)| AreaLight { triangles, radiance })
        .collect()
}

/// (triangle, index of its light) for every triangle of `area`, the lights numbered from `first`.
fn numbered(area: &[AreaLight], first: u32) -> impl Iterator<Item = (u32, u32)> + '_ {
    area.iter().enumerate().flat_map(move |(k, a)| a.triangles.iter().map(move |&t| (t, first + k as u32)))
}
