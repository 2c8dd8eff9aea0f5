//! glTF 2.0 → [`Scene`], per the conventions in `tests/scenes/README.md`.
//!
//! Vertex attributes read: POSITION, NORMAL, TANGENT, TEXCOORD_0/1 and COLOR_0; textures:
//! baseColor, emissive and normal (with KHR_texture_transform). Fallbacks, each with a warning:
//! an image that does not decode leaves its textures out (the constant factors are used); a
//! NORMAL, TANGENT, TEXCOORD or COLOR_0 accessor with non-finite values is ignored for its
//! primitive (flat shading, UV (0, 0), white). Refused with an error naming the part: a
//! texture or accessor index out of range (the glTF validator's message), an attribute
//! accessor of the wrong type, an image larger than the texel limits (before decoding).

use super::accessor::{read_indices, read_vec3};
use super::animation::{self, Animations, FrameTime};
use super::gltf_extras::parse_extras;
use super::gltf_lights::convert_light;
use super::gltf_materials::{load_materials, load_textures};
use super::gltf_vertices::read_vertex_attributes;
use super::limits::{At, Budget, Limits, check_expansion};
use super::texture::TextureSet;
use super::uri::read_uri;
use super::{
    ATTR_COLOR, ATTR_NORMAL, ATTR_UV0, ATTR_UV1, AlphaMode, Light, LightSelection, Material, MaterialKind, NO_LIGHT, Scene, SceneError,
    TriangleInfo, Vertex, name,
};
use crate::bvh::{Bvh, CutoutMaterial, CutoutTriangle, Cutouts};
use crate::camera::Camera;
use glam::{Mat4, Vec2, Vec3A};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;

/// Extensions whose content the renderer honours.
const SUPPORTED_EXTENSIONS: &[&str] = &["KHR_lights_punctual", "KHR_materials_emissive_strength", "KHR_texture_transform"];

/// The automatic camera's vertical field of view (a scene without a camera).
const AUTO_YFOV_DEG: f32 = 45.0;

#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Which camera node to render (depth-first order over the scene's nodes); default the first.
    pub camera: Option<usize>,
    /// Refuse scenes with more triangles than this (summed over every mesh instance, counted
    /// before zero-area ones are dropped): the load's [`Limits::max_triangles`].
    pub max_triangles: usize,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { camera: None, max_triangles: super::limits::DEFAULT_MAX_TRIANGLES as usize }
    }
}

struct RawTriangle {
    v: [Vec3A; 3],
    material: u32,
    /// Index of the emissive primitive instance, if the material emits.
    emitter_group: u32,
    verts: [u32; 3],
    attrs: u8,
}

/// A camera node met during the walk: its world transform and, if perspective, (yfov, aspect).
struct CameraNode {
    node: usize,
    camera: usize,
    world: Mat4,
    perspective: Option<(f32, Option<f32>)>,
}

/// One step of the depth-first node walk: visit a node under its parent's transform at a
/// depth, or leave a node (its subtree is done, so it is no longer an ancestor).
enum Step<'a> {
    Enter(gltf::Node<'a>, Mat4, usize),
    Leave(usize),
}

/// A primitive's checked vertex data, in model space.
struct PrimData {
    positions: Vec<[f32; 3]>,
    /// Triangle list indices, each checked against `positions`.
    indices: Vec<u32>,
}

/// Primitives already read, keyed by (mesh, primitive): an instanced mesh is read and
/// validated once, and its accessors count once against `max_accessor_bytes`.
struct PrimCache {
    prims: HashMap<(usize, usize), Rc<PrimData>>,
}

impl PrimCache {
    fn new() -> Self {
        PrimCache { prims: HashMap::new() }
    }

    fn get(
        &mut self,
        mesh: &gltf::Mesh,
        prim: &gltf::Primitive,
        buffers: &[Vec<u8>],
        budget: &mut Budget,
    ) -> Result<Rc<PrimData>, SceneError> {
        if let Some(d) = self.prims.get(&(mesh.index(), prim.index())) {
            return Ok(d.clone());
        }
        let perr =
            |msg: String| SceneError::Primitive { mesh: mesh.index(), name: name(mesh.name()).to_string(), primitive: prim.index(), msg };
        let pos_acc = prim.get(&gltf::Semantic::Positions).ok_or_else(|| perr("has no POSITION attribute".into()))?;
        budget.accessor_bytes(pos_acc.index(), pos_acc.count() as u64 * 12)?;
        let positions = read_vec3(&pos_acc, buffers)?;
        let indices = match prim.indices() {
            Some(acc) => {
                budget.accessor_bytes(acc.index(), acc.count() as u64 * acc.data_type().size() as u64)?;
                read_indices(&acc, buffers)?
            }
            None => (0..positions.len() as u32).collect(),
        };
        if indices.len() % 3 != 0 {
            return Err(perr(format!("has {} indices, not a multiple of 3", indices.len())));
        }
        if let Some(bad) = indices.iter().find(|&&i| i as usize >= positions.len()) {
            return Err(perr(format!(
                "index {bad} is out of range: the POSITION accessor {} has {} vertices",
                pos_acc.index(),
                positions.len()
            )));
        }
        let d = Rc::new(PrimData { positions, indices });
        self.prims.insert((mesh.index(), prim.index()), d.clone());
        Ok(d)
    }
}

pub(super) fn load(
    bytes: &[u8],
    base_dir: Option<&Path>,
    opts: &LoadOptions,
    limits: &Limits,
    frame_time: FrameTime,
) -> Result<Scene, SceneError> {
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| SceneError::Parse(e.to_string()))?;
    let doc = gltf.document;
    let mut warnings: Vec<String> = Vec::new();

    let buffers = load_buffers(&doc, gltf.blob, base_dir)?;
    warn_unsupported(&doc, &mut warnings);

    let scene = doc.default_scene().or_else(|| doc.scenes().next()).ok_or(SceneError::NoScene)?;
    let extras = parse_extras(&scene)?;
    let animations = Animations::parse(&doc, &buffers, &mut warnings)?;
    let animation = animation::resolve(animations.as_ref(), frame_time, animation::extras_fps(&scene)?, &mut warnings)?;
    // Node transforms come from the animation at this time; `None` keeps the rest pose.
    let pose = animations.as_ref().zip(animation.as_ref().and_then(|a| a.time));

    let textures = Arc::new(load_textures(&doc, &buffers, base_dir, &mut warnings)?);
    let materials = load_materials(&doc, &textures, &mut warnings)?;
    // glTF's default material (no `material` on a primitive): white Lambertian.
    let default_material = materials.len() as u32;
    let mut materials = materials;
    materials.push(Material::plain("default", MaterialKind::Diffuse, Vec3A::ONE, Vec3A::ZERO));
    let mut vertices: Vec<Vertex> = Vec::new();

    // Walk the node hierarchy, depth first, collecting world-space triangles, lights and cameras.
    // Every visit counts against `limits` (a node under two parents is walked twice), so the
    // walk's work is bounded by what the limits accept; `on_path` finds cycles.
    check_expansion(&doc, &scene, limits)?;
    let mut budget = Budget::new(limits);
    let mut on_path = vec![false; doc.nodes().count()];
    let mut prims: PrimCache = PrimCache::new();
    let mut warned_mesh = vec![false; doc.meshes().count()];
    let mut warned_node = vec![false; doc.nodes().count()];
    let mut tris: Vec<RawTriangle> = Vec::new();
    let mut lights: Vec<Light> = Vec::new();
    let mut cameras: Vec<CameraNode> = Vec::new();
    let mut emitter_groups: Vec<Vec3A> = Vec::new();
    let mut degenerate = 0usize;
    let mut stack: Vec<Step> = scene.nodes().map(|n| Step::Enter(n, Mat4::IDENTITY, 0)).collect();
    stack.reverse();
    while let Some(step) = stack.pop() {
        let (node, parent, depth) = match step {
            Step::Enter(node, parent, depth) => (node, parent, depth),
            Step::Leave(index) => {
                on_path[index] = false;
                continue;
            }
        };
        let at = At { node: node.index(), name: name(node.name()) };
        if on_path[node.index()] {
            return Err(node_err(&node, "is its own ancestor: the node hierarchy has a cycle"));
        }
        if depth > budget.max_depth() {
            return Err(node_err(&node, &format!("node hierarchy is deeper than {} levels (limit max_depth)", budget.max_depth())));
        }
        budget.visit(&at)?;
        let local = pose.and_then(|(a, t)| a.local(&node, t)).unwrap_or_else(|| Mat4::from_cols_array_2d(&node.transform().matrix()));
        if !local.is_finite() {
            return Err(node_err(&node, "transform is not finite"));
        }
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            let first_visit = !std::mem::replace(&mut warned_mesh[mesh.index()], true);
            if (node.skin().is_some() || node.weights().is_some() || mesh.weights().is_some())
                && !std::mem::replace(&mut warned_node[node.index()], true)
            {
                warnings.push(format!("node {} ({}): skinning and morph weights are ignored", node.index(), name(node.name())));
            }
            for prim in mesh.primitives() {
                let perr = |msg: String| SceneError::Primitive {
                    mesh: mesh.index(),
                    name: name(mesh.name()).to_string(),
                    primitive: prim.index(),
                    msg,
                };
                if prim.mode() != gltf::mesh::Mode::Triangles {
                    if first_visit {
                        warnings.push(format!(
                            "mesh {} ({}) primitive {}: mode {:?} is not supported (only TRIANGLES); skipped",
                            mesh.index(),
                            name(mesh.name()),
                            prim.index(),
                            prim.mode()
                        ));
                    }
                    continue;
                }
                if first_visit && prim.morph_targets().next().is_some() {
                    warnings.push(format!("mesh {} primitive {}: morph targets are ignored", mesh.index(), prim.index()));
                }
                // Accessors are read and checked once per primitive, however often it is instanced.
                let data = prims.get(&mesh, &prim, &buffers, &mut budget)?;
                let (positions, indices) = (&data.positions, &data.indices);
                budget.triangles(&at, (indices.len() / 3) as u64)?;
                budget.check_time(&at)?;
                let material = prim.material().index().map(|i| i as u32).unwrap_or(default_material);
                let emission =
                    materials.get(material as usize).ok_or_else(|| perr(format!("material {material} does not exist")))?.emission;
                let (attrs, base) = read_vertex_attributes(&prim, &mesh, &buffers, world, positions.len(), &mut vertices, &mut warnings)?;
                // A textured emitter is not an area light: its radiance varies over the surface.
                let group = if emission.max_element() > 0.0 && materials[material as usize].emissive_texture.is_none() {
                    emitter_groups.push(emission);
                    emitter_groups.len() as u32 - 1
                } else {
                    NO_LIGHT
                };
                // A mirroring transform flips the winding, and with it the front face.
                let flip = world.determinant() < 0.0;
                // Only the referenced vertices are transformed: a primitive's cost per instance is
                // its triangle count, whatever the size of its POSITION accessor.
                let xf = |i: u32| Vec3A::from(world.transform_point3(positions[i as usize].into()));
                for t in indices.chunks_exact(3) {
                    let t = if flip { [t[0], t[2], t[1]] } else { [t[0], t[1], t[2]] };
                    let v = t.map(xf);
                    if !v.iter().all(|p| p.is_finite()) {
                        return Err(perr("a transformed vertex is not finite".into()));
                    }
                    let area2 = (v[1] - v[0]).cross(v[2] - v[0]).length_squared();
                    if area2 <= 0.0 {
                        degenerate += 1;
                        continue;
                    }
                    // Finite vertices can still overflow the squared cross product (edges beyond
                    // ~4e9 units), which the fuzzer found loading with a NaN normal and area.
                    if !area2.is_finite() {
                        return Err(perr(format!(
                            "a triangle is too large for single precision (its area overflows): vertices {:?}",
                            v.map(|p| p.to_array())
                        )));
                    }
                    let verts = if attrs != 0 { t.map(|i| base + i) } else { [0; 3] };
                    tris.push(RawTriangle { v, material, emitter_group: group, verts, attrs });
                }
            }
        }
        if let Some(cam) = node.camera() {
            budget.camera(&at)?;
            let perspective = match cam.projection() {
                gltf::camera::Projection::Perspective(p) => Some((p.yfov(), p.aspect_ratio())),
                gltf::camera::Projection::Orthographic(_) => None,
            };
            cameras.push(CameraNode { node: node.index(), camera: cam.index(), world, perspective });
        }
        if let Some(light) = node.light() {
            budget.light(&at)?;
            let mut light_warnings = Vec::new();
            if let Some(l) = convert_light(&light, world, &mut light_warnings)? {
                lights.push(l);
            }
            // One line per light, not per instance of it.
            for w in light_warnings {
                if !warnings.contains(&w) {
                    warnings.push(w);
                }
            }
        }
        on_path[node.index()] = true;
        stack.push(Step::Leave(node.index()));
        let children: Vec<_> = node.children().collect();
        for child in children.into_iter().rev() {
            stack.push(Step::Enter(child, world, depth + 1));
        }
    }
    if degenerate > 0 {
        warnings.push(format!("{degenerate} degenerate (zero-area) triangles were skipped"));
    }
    if tris.is_empty() {
        return Err(SceneError::NoTriangles);
    }

    let camera = pick_camera(&cameras, opts, &tris, &mut warnings)?;

    // Build the BVH, then lay every per-triangle array out in its primitive order so a hit's
    // primitive id indexes them directly (obvhs's `primitive_indices` is that order).
    let verts: Vec<[Vec3A; 3]> = tris.iter().map(|t| t.v).collect();
    let (bvh, order) = Bvh::build(&verts);
    let mut triangles = Vec::with_capacity(order.len());
    let mut group_tris: Vec<Vec<u32>> = vec![Vec::new(); emitter_groups.len()];
    for (new_index, &old) in order.iter().enumerate() {
        let t = &tris[old as usize];
        let n = (t.v[1] - t.v[0]).cross(t.v[2] - t.v[0]);
        let area = 0.5 * n.length();
        if t.emitter_group != NO_LIGHT {
            group_tris[t.emitter_group as usize].push(new_index as u32);
        }
        let normal = n.normalize();
        let mut attrs = t.attrs;
        // Vertex normals that all equal the face normal shade flat: drop them, so flat faces
        // render exactly (and as fast) as without NORMAL.
        if attrs & ATTR_NORMAL != 0 && t.verts.iter().all(|&i| Vec3A::from(vertices[i as usize].normal).dot(normal) > 1.0 - 1e-6) {
            attrs &= !ATTR_NORMAL;
        }
        triangles.push(TriangleInfo { normal, material: t.material, light: NO_LIGHT, area, verts: t.verts, attrs });
    }
    let mut bvh = bvh;
    bvh.cutouts = build_cutouts(&triangles, &vertices, &materials, &textures);
    // One area light per emissive primitive instance that kept any triangles.
    for (g, members) in group_tris.into_iter().enumerate() {
        if members.is_empty() {
            continue;
        }
        let light_index = lights.len() as u32;
        let mut cdf = Vec::with_capacity(members.len());
        let mut sum = 0.0f32;
        for &ti in &members {
            sum += triangles[ti as usize].area;
            cdf.push(sum);
            triangles[ti as usize].light = light_index;
        }
        lights.push(Light::Area { triangles: members, cdf, area: sum, radiance: emitter_groups[g] });
    }

    let selection = LightSelection::new(&lights);
    if lights.is_empty() && extras.background.max_element() <= 0.0 {
        warnings.push("the scene has no lights, no emissive surfaces and a black background: it renders black".into());
    }
    let triangle_count = triangles.len();
    Ok(Scene {
        bvh,
        triangles,
        vertices,
        materials,
        textures,
        lights,
        selection,
        camera,
        background: extras.background,
        resolution: extras.resolution,
        warnings,
        triangle_count,
        animation,
    })
}

fn node_err(node: &gltf::Node, msg: &str) -> SceneError {
    SceneError::Node { node: node.index(), name: name(node.name()).to_string(), msg: msg.to_string() }
}

fn load_buffers(doc: &gltf::Document, blob: Option<Vec<u8>>, base_dir: Option<&Path>) -> Result<Vec<Vec<u8>>, SceneError> {
    let mut blob = blob;
    let mut out = Vec::new();
    for b in doc.buffers() {
        let berr = |msg: String| SceneError::Buffer { buffer: b.index(), msg };
        let data = match b.source() {
            gltf::buffer::Source::Bin => blob.take().ok_or_else(|| berr("refers to the GLB binary chunk, which is missing".into()))?,
            gltf::buffer::Source::Uri(uri) => read_uri(uri, base_dir).map_err(berr)?,
        };
        if data.len() < b.length() {
            return Err(berr(format!("holds {} bytes but byteLength says {}", data.len(), b.length())));
        }
        out.push(data);
    }
    Ok(out)
}

fn warn_unsupported(doc: &gltf::Document, warnings: &mut Vec<String>) {
    let used: BTreeSet<&str> = doc.extensions_used().collect();
    for ext in used {
        if !SUPPORTED_EXTENSIONS.contains(&ext) {
            warnings.push(format!("extension {ext} is not supported and is ignored"));
        }
    }
    if doc.skins().count() > 0 {
        warnings.push("skins are ignored".into());
    }
}

/// The alpha test for the triangles whose material is MASK or BLEND (None when there are none).
fn build_cutouts(triangles: &[TriangleInfo], vertices: &[Vertex], materials: &[Material], textures: &Arc<TextureSet>) -> Option<Cutouts> {
    let mut index = vec![u32::MAX; triangles.len()];
    let mut tris = Vec::new();
    let mut mats: Vec<CutoutMaterial> = Vec::new();
    let mut mat_index: BTreeMap<u32, u32> = BTreeMap::new();
    for (k, t) in triangles.iter().enumerate() {
        let m = &materials[t.material as usize];
        let cutoff = match m.alpha_mode {
            AlphaMode::Opaque => continue,
            AlphaMode::Mask { cutoff } => Some(cutoff),
            AlphaMode::Blend => None,
        };
        let mi = *mat_index.entry(t.material).or_insert_with(|| {
            mats.push(CutoutMaterial { alpha: 1.0, texture: m.base_color_texture, cutoff });
            mats.len() as u32 - 1
        });
        mats[mi as usize].alpha = m.base_alpha;
        let set = m.base_color_texture.map_or(0, |r| r.set) as usize;
        let has_uv = t.attrs & if set == 0 { ATTR_UV0 } else { ATTR_UV1 } != 0;
        let v = |j: usize| vertices.get(t.verts[j] as usize).filter(|_| t.attrs != 0);
        let uv = std::array::from_fn(|j| v(j).filter(|_| has_uv).map_or(Vec2::ZERO, |x| Vec2::from(x.uv[set])));
        let alpha = std::array::from_fn(|j| v(j).filter(|_| t.attrs & ATTR_COLOR != 0).map_or(1.0, |x| x.color[3]));
        index[k] = tris.len() as u32;
        tris.push(CutoutTriangle { material: mi, uv, alpha });
    }
    (!tris.is_empty()).then(|| Cutouts { index, triangles: tris, materials: mats, textures: textures.clone() })
}

/// A camera framing the scene's bounds: from the front (+Z) and a little above, far enough
/// that the bounding sphere fits the vertical field of view.
fn auto_camera(tris: &[RawTriangle]) -> Option<(Camera, Vec3A)> {
    let (mut lo, mut hi) = (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY));
    for t in tris {
        for v in t.v {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    let centre = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-3);
    let yfov = AUTO_YFOV_DEG.to_radians();
    let dist = radius / (yfov * 0.5).sin();
    Camera::look_at(centre + Vec3A::new(0.0, 0.35, 1.0).normalize() * dist, centre, yfov).map(|c| (c, centre))
}

fn pick_camera(cameras: &[CameraNode], opts: &LoadOptions, tris: &[RawTriangle], warnings: &mut Vec<String>) -> Result<Camera, SceneError> {
    if cameras.is_empty() && opts.camera.is_none() {
        let (cam, f) =
            auto_camera(tris).ok_or_else(|| SceneError::Camera("the scene has no camera and its bounds are degenerate".into()))?;
        let o = cam.origin;
        warnings.push(format!(
            "the scene has no camera: rendering from an automatic one framing its bounds (from {:.3},{:.3},{:.3} toward {:.3},{:.3},{:.3}, fov {AUTO_YFOV_DEG}°); set one with --look-from X,Y,Z --look-at X,Y,Z [--fov DEG]",
            o.x, o.y, o.z, f.x, f.y, f.z
        ));
        return Ok(cam);
    }
    let chosen = match opts.camera {
        Some(n) => cameras
            .get(n)
            .ok_or_else(|| SceneError::Camera(format!("--camera {n} requested but the scene has {} camera node(s)", cameras.len())))?,
        None => match cameras.iter().find(|c| c.perspective.is_some()) {
            Some(c) => c,
            None => {
                return Err(SceneError::Camera("the scene has only orthographic cameras, which are not supported".into()));
            }
        },
    };
    let skipped_ortho = cameras.iter().filter(|c| c.perspective.is_none()).count();
    if skipped_ortho > 0 {
        warnings.push(format!("{skipped_ortho} orthographic camera(s) are not supported and were not used"));
    }
    let (yfov, aspect) = chosen.perspective.ok_or_else(|| {
        SceneError::Camera(format!("camera node {} (camera {}) is orthographic, which is not supported", chosen.node, chosen.camera))
    })?;
    if !(yfov.is_finite() && yfov > 0.0 && yfov < std::f32::consts::PI) {
        return Err(SceneError::Camera(format!("camera {}: yfov {yfov} must be in (0, π)", chosen.camera)));
    }
    let aspect = match aspect {
        Some(a) if a.is_finite() && a > 0.0 => Some(a),
        Some(a) => {
            return Err(SceneError::Camera(format!("camera {}: aspectRatio {a} must be positive", chosen.camera)));
        }
        None => None,
    };
    Camera::from_world(chosen.world, yfov, aspect)
        .ok_or_else(|| SceneError::Camera(format!("camera node {}: its transform is degenerate", chosen.node)))
}
