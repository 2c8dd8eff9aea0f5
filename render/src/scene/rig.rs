//! A scene as it is posed: everything a frame needs that does not change between frames, built
//! once by the load, and [`Rig::pose`], which places it at a frame's time.
//!
//! The load walks the node hierarchy once. Geometry under no animated node is static: its
//! triangles are transformed to world space at the load and built into one tree. Each visit of
//! a mesh under an animated node (the node or an ancestor is the target of a channel) is a
//! rigid instance: its triangles stay in object space with their own bottom-level tree
//! ([`Blas`]), built once. Posing a frame then computes the node transforms at its time (a
//! pass over the visits), places the camera and the punctual lights, transforms only the
//! instances' triangles and vertex attributes to world space, and builds the top level over
//! the instances' boxes ([`Bvh::two_level`]). A scene with nothing that moves (a still, the
//! rest pose, a camera move) keeps one flat tree, shared by every frame.
//!
//! The load itself poses its frame through [`Rig::pose`], so a frame posed from another
//! frame's scene ([`super::Scene::repose`]) is bit for bit the frame loaded from the file.

use super::animation::{self, AnimationInfo, Animations, FrameTime};
use super::attributes::RawAttributes;
use super::cutouts::build_cutouts;
use super::gltf_lights::PunctualLight;
use super::texture::TextureSet;
use super::{ATTR_NORMAL, Light, LightSelection, Material, Scene, SceneError, TriangleInfo, Vertex};
use crate::bvh::{Blas, Bvh, Placement};
use crate::camera::Camera;
use glam::{Affine3A, Mat4, Vec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::rt_triangle::RtTriangle;
use obvhs::triangle::Triangle;
use rayon::prelude::*;
use std::sync::Arc;

/// One node visit of the load's depth-first walk (a node under two parents is visited twice).
#[derive(Debug)]
pub(super) struct Visit {
    pub node: usize,
    pub name: String,
    /// The parent's visit.
    pub parent: Option<u32>,
    /// The node's matrix as written, and its translation, rotation (x, y, z, w) and scale.
    pub rest: Mat4,
    pub rest_trs: ([f32; 3], [f32; 4], [f32; 3]),
    /// Whether a channel targets the node (always false for a scene loaded at its rest pose).
    pub animated: bool,
}

/// A triangle of a moving mesh, in its object space.
#[derive(Clone, Copy, Debug)]
pub(super) struct ObjectTriangle {
    /// Its corners in the index order of the file.
    pub v: [Vec3; 3],
    pub material: u32,
    /// Index into the scene's lights of its area light, or [`super::NO_LIGHT`].
    pub light: u32,
    /// Indices into the scene's vertices of its corners (meaningful when `attrs` is not 0).
    pub verts: [u32; 3],
    pub attrs: u8,
}

/// One visit of a mesh under an animated node.
#[derive(Debug)]
pub(super) struct Instance {
    pub visit: u32,
    pub blas: Arc<Blas>,
    /// Its triangles in the bottom level's primitive order.
    pub tris: Vec<ObjectTriangle>,
    /// Its primitives' vertex attributes and the index of the first vertex of each.
    pub attributes: Vec<(u32, Arc<RawAttributes>)>,
}

/// The scene's triangles.
pub(super) enum Geometry {
    /// Nothing moves: one flat tree, the same in every frame.
    Still { bvh: Arc<Bvh>, triangles: Arc<Vec<TriangleInfo>>, vertices: Arc<Vec<Vertex>>, bounds: Aabb },
    /// A static part (world space, triangles `0..static_tris.len()` of every frame) and rigid
    /// instances after it, in visit order.
    Moving {
        statics: Option<Arc<Blas>>,
        static_tris: Vec<RtTriangle>,
        static_infos: Vec<TriangleInfo>,
        static_bounds: Aabb,
        instances: Vec<Instance>,
        /// Every vertex: the static ones in world space, the instances' to be posed.
        vertices: Vec<Vertex>,
    },
}

/// Which camera renders.
#[derive(Clone, Copy, Debug)]
pub(super) enum CameraPlan {
    /// A perspective camera node's visit.
    Node { visit: u32, node: usize, yfov: f32, aspect: Option<f32> },
    /// None in the file: one framing the scene's bounds.
    Auto,
}

/// The emissive triangles of one primitive instance (in the frame's triangle order).
#[derive(Debug)]
pub(super) struct AreaLight {
    pub triangles: Vec<u32>,
    pub radiance: Vec3A,
}

pub(super) struct Rig {
    pub visits: Vec<Visit>,
    /// Whether the load was at a frame (so animated meshes are instances); a rig loaded at the
    /// rest pose cannot pose frames.
    pub at_frame: bool,
    pub animations: Option<Animations>,
    pub scene_fps: Option<f32>,
    pub camera: CameraPlan,
    /// Punctual lights in walk order, each with its visit.
    pub punctual: Vec<(u32, PunctualLight)>,
    pub area: Vec<AreaLight>,
    pub geometry: Geometry,
    pub materials: Vec<Material>,
    pub textures: Arc<TextureSet>,
    pub background: Vec3A,
    pub resolution: Option<(u32, u32)>,
    /// The load's warnings (those of a frame's camera and lights are added per frame).
    pub warnings: Vec<String>,
    pub triangle_count: usize,
}

impl std::fmt::Debug for Rig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let moving = match &self.geometry {
            Geometry::Still { .. } => 0,
            Geometry::Moving { instances, .. } => instances.len(),
        };
        write!(f, "Rig({} visits, {moving} moving meshes, {} triangles)", self.visits.len(), self.triangle_count)
    }
}

/// A triangle's shading attributes: vertex normals that all equal the face normal shade flat,
/// so they are dropped and flat faces render exactly (and as fast) as without NORMAL.
pub(super) fn shading_attrs(attrs: u8, verts: [u32; 3], normal: Vec3A, vertices: &[Vertex]) -> u8 {
    if attrs & ATTR_NORMAL != 0 && verts.iter().all(|&i| Vec3A::from(vertices[i as usize].normal).dot(normal) > 1.0 - 1e-6) {
        attrs & !ATTR_NORMAL
    } else {
        attrs
    }
}

/// The box of triangles given by their corners.
pub(super) fn bounds_of<'a>(corners: impl Iterator<Item = &'a [Vec3A; 3]>) -> Aabb {
    corners.fold(Aabb::empty(), |b, v| b.union(&Aabb::from_points(v)))
}

impl Rig {
    /// The scene at `at` (the load's own frame, or another one of its animation).
    pub(super) fn pose(self: &Arc<Self>, at: FrameTime) -> Result<Scene, SceneError> {
        // The load reported the rest-pose warning already; a frame adds none.
        let animation = animation::resolve(self.animations.as_ref(), at, self.scene_fps, &mut Vec::new())?;
        let worlds = self.worlds(animation.as_ref())?;
        let mut lights = self.punctual.iter().map(|(v, l)| l.place(worlds[*v as usize])).collect::<Result<Vec<Light>, _>>()?;
        let (bvh, triangles, vertices, bounds) = match &self.geometry {
            Geometry::Still { bvh, triangles, vertices, bounds } => (bvh.clone(), triangles.clone(), vertices.clone(), *bounds),
            Geometry::Moving { .. } => self.pose_instances(&worlds)?,
        };
        // One area light per emissive primitive instance that kept any triangles.
        for a in &self.area {
            let mut cdf = Vec::with_capacity(a.triangles.len());
            let mut sum = 0.0f32;
            for &ti in &a.triangles {
                sum += triangles[ti as usize].area;
                cdf.push(sum);
            }
            lights.push(Light::Area { triangles: a.triangles.clone(), cdf, area: sum, radiance: a.radiance });
        }
        let selection = LightSelection::new(&lights);
        let mut warnings = self.warnings.clone();
        let camera = self.place_camera(&worlds, bounds, &mut warnings)?;
        if lights.is_empty() && self.background.max_element() <= 0.0 {
            warnings.push("the scene has no lights, no emissive surfaces and a black background: it renders black".into());
        }
        Ok(Scene {
            bvh,
            triangles,
            vertices,
            materials: self.materials.clone(),
            textures: self.textures.clone(),
            lights,
            selection,
            camera,
            background: self.background,
            resolution: self.resolution,
            warnings,
            triangle_count: self.triangle_count,
            animation,
            rig: self.clone(),
        })
    }

    /// Every visit's world transform at the time of `animation` (the rest pose without one).
    fn worlds(&self, animation: Option<&AnimationInfo>) -> Result<Vec<Mat4>, SceneError> {
        let t = animation.and_then(|a| a.time).filter(|_| self.at_frame);
        let mut worlds: Vec<Mat4> = Vec::with_capacity(self.visits.len());
        for v in &self.visits {
            let local = match (t, &self.animations) {
                (Some(t), Some(a)) if v.animated => a.local_of(v.node, v.rest_trs, t).unwrap_or(v.rest),
                _ => v.rest,
            };
            if !local.is_finite() {
                return Err(SceneError::Node { node: v.node, name: v.name.clone(), msg: "transform is not finite".into() });
            }
            let parent = v.parent.map_or(Mat4::IDENTITY, |p| worlds[p as usize]);
            worlds.push(parent * local);
        }
        Ok(worlds)
    }

    fn place_camera(&self, worlds: &[Mat4], bounds: Aabb, warnings: &mut Vec<String>) -> Result<Camera, SceneError> {
        match self.camera {
            CameraPlan::Node { visit, node, yfov, aspect } => Camera::from_world(worlds[visit as usize], yfov, aspect)
                .ok_or_else(|| SceneError::Camera(format!("camera node {node}: its transform is degenerate"))),
            CameraPlan::Auto => auto_camera(bounds, warnings),
        }
    }

    /// The frame's triangles, vertices and two-level BVH: the static part as loaded, each
    /// instance transformed by its visit's world transform.
    #[allow(clippy::type_complexity)]
    fn pose_instances(&self, worlds: &[Mat4]) -> Result<(Arc<Bvh>, Arc<Vec<TriangleInfo>>, Arc<Vec<Vertex>>, Aabb), SceneError> {
        let Geometry::Moving { statics, static_tris, static_infos, static_bounds, instances, vertices } = &self.geometry else {
            unreachable!("only a moving scene has instances");
        };
        let mut vertices = vertices.clone();
        for inst in instances {
            for (first, raw) in &inst.attributes {
                raw.pose(worlds[inst.visit as usize], &mut vertices[*first as usize..*first as usize + raw.count]);
            }
        }
        let mut tris = Vec::with_capacity(self.triangle_count);
        let mut infos = Vec::with_capacity(self.triangle_count);
        tris.extend_from_slice(static_tris);
        infos.extend_from_slice(static_infos);
        let mut placements = Vec::with_capacity(instances.len() + 1);
        let mut bounds = *static_bounds;
        if let Some(s) = statics {
            placements.push(Placement { blas: s.clone(), to_object: None, first: 0, bounds: *static_bounds });
        }
        for inst in instances {
            let world = worlds[inst.visit as usize];
            let first = tris.len() as u32;
            let b = self.pose_instance(inst, world, &vertices, &mut tris, &mut infos)?;
            bounds = bounds.union(&b);
            let to_object = Some(Affine3A::from_mat4(world).inverse());
            placements.push(Placement { blas: inst.blas.clone(), to_object, first, bounds: b });
        }
        let mut bvh = Bvh::two_level(tris, placements);
        bvh.cutouts = build_cutouts(&infos, &vertices, &self.materials, &self.textures);
        Ok((Arc::new(bvh), Arc::new(infos), Arc::new(vertices), bounds))
    }

    /// Appends instance `inst`'s triangles under `world`; returns their box.
    fn pose_instance(
        &self,
        inst: &Instance,
        world: Mat4,
        vertices: &[Vertex],
        tris: &mut Vec<RtTriangle>,
        infos: &mut Vec<TriangleInfo>,
    ) -> Result<Aabb, SceneError> {
        // A mirroring transform flips the winding, and with it the front face.
        let flip = world.determinant() < 0.0;
        let posed: Vec<([Vec3A; 3], TriangleInfo)> = inst
            .tris
            .par_iter()
            .map(|t| {
                let (v, verts) = if flip { ([t.v[0], t.v[2], t.v[1]], [t.verts[0], t.verts[2], t.verts[1]]) } else { (t.v, t.verts) };
                let v = v.map(|p| Vec3A::from(world.transform_point3(p)));
                let n = (v[1] - v[0]).cross(v[2] - v[0]);
                let normal = n.normalize();
                let attrs = if n.is_finite() { shading_attrs(t.attrs, verts, normal, vertices) } else { t.attrs };
                (v, TriangleInfo { normal, material: t.material, light: t.light, area: 0.5 * n.length(), verts, attrs })
            })
            .collect();
        let visit = &self.visits[inst.visit as usize];
        let err = |msg: &str| SceneError::Node { node: visit.node, name: visit.name.clone(), msg: msg.to_string() };
        if posed.iter().any(|(v, _)| !v.iter().all(|p| p.is_finite())) {
            return Err(err("a transformed vertex is not finite at this frame"));
        }
        // Finite vertices can still overflow the squared cross product (edges beyond ~4e9 units).
        if posed.iter().any(|(_, i)| !i.area.is_finite()) {
            return Err(err("a triangle is too large for single precision at this frame (its area overflows)"));
        }
        tris.extend(posed.iter().map(|(v, _)| RtTriangle::from(&Triangle { v0: v[0], v1: v[1], v2: v[2] })));
        infos.extend(posed.iter().map(|(_, i)| *i));
        Ok(bounds_of(posed.iter().map(|(v, _)| v)))
    }
}

/// The automatic camera's vertical field of view (a scene without a camera).
const AUTO_YFOV_DEG: f32 = 45.0;

/// A camera framing the scene's bounds `b`: from the front (+Z) and a little above, far enough
/// that the bounding sphere fits the vertical field of view. The warning says where it is.
fn auto_camera(b: Aabb, warnings: &mut Vec<String>) -> Result<Camera, SceneError> {
    let (lo, hi) = (b.min, b.max);
    let centre = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-3);
    let yfov = AUTO_YFOV_DEG.to_radians();
    let dist = radius / (yfov * 0.5).sin();
    let cam = Camera::look_at(centre + Vec3A::new(0.0, 0.35, 1.0).normalize() * dist, centre, yfov)
        .ok_or_else(|| SceneError::Camera("the scene has no camera and its bounds are degenerate".into()))?;
    let (o, f) = (cam.origin, centre);
    warnings.push(format!(
        "the scene has no camera: rendering from an automatic one framing its bounds (from {:.3},{:.3},{:.3} toward {:.3},{:.3},{:.3}, fov {AUTO_YFOV_DEG}°); set one with --look-from X,Y,Z --look-at X,Y,Z [--fov DEG]",
        o.x, o.y, o.z, f.x, f.y, f.z
    ));
    Ok(cam)
}
