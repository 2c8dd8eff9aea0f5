//! The glTF node walk: depth first over the scene's nodes, every visit counted against the
//! [`Limits`], collecting triangles (world space for static geometry, object space for meshes
//! under animated nodes), vertex attributes, cameras and punctual lights, and the visits
//! themselves, which posing replays at each frame (`rig.rs`).

use super::accessor::{read_indices, read_vec3};
use super::animation::Animations;
use super::attributes::RawAttributes;
use super::gltf_lights::PunctualLight;
use super::limits::{At, Budget, Limits, check_expansion};
use super::rig::{ObjectTriangle, Visit};
use super::{Material, NO_LIGHT, SceneError, Vertex, name};
use glam::{Mat4, Vec3, Vec3A};
use std::collections::HashMap;
use std::sync::Arc;

/// A static triangle, in world space.
pub(super) struct RawTriangle {
    pub v: [Vec3A; 3],
    pub material: u32,
    /// Index of the emissive primitive instance, if the material emits.
    pub emitter_group: u32,
    pub verts: [u32; 3],
    pub attrs: u8,
}

/// The triangles of one visit of a mesh under an animated node, in object space, each with its
/// emitter group.
pub(super) struct MovingMesh {
    pub visit: u32,
    pub tris: Vec<(ObjectTriangle, u32)>,
    pub attributes: Vec<(u32, Arc<RawAttributes>)>,
}

/// A camera node met during the walk: its visit and, if perspective, (yfov, aspect).
pub(super) struct CameraNode {
    pub visit: u32,
    pub node: usize,
    pub camera: usize,
    pub perspective: Option<(f32, Option<f32>)>,
}

/// What the walk collected.
#[derive(Default)]
pub(super) struct Walked {
    pub visits: Vec<Visit>,
    pub tris: Vec<RawTriangle>,
    pub moving: Vec<MovingMesh>,
    pub vertices: Vec<Vertex>,
    pub cameras: Vec<CameraNode>,
    pub punctual: Vec<(u32, PunctualLight)>,
    /// Radiance of each emissive primitive instance.
    pub emitter_groups: Vec<Vec3A>,
    pub degenerate: usize,
}

impl Walked {
    pub fn triangle_count(&self) -> usize {
        self.tris.len() + self.moving.iter().map(|m| m.tris.len()).sum::<usize>()
    }
}

/// One step of the depth-first node walk: visit a node under its parent's transform and visit
/// at a depth, or leave a node (its subtree is done, so it is no longer an ancestor).
enum Step<'a> {
    Enter(gltf::Node<'a>, Mat4, Option<u32>, usize),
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
    prims: HashMap<(usize, usize), Arc<PrimData>>,
}

impl PrimCache {
    fn get(
        &mut self,
        mesh: &gltf::Mesh,
        prim: &gltf::Primitive,
        buffers: &[Vec<u8>],
        budget: &mut Budget,
    ) -> Result<Arc<PrimData>, SceneError> {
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
        let d = Arc::new(PrimData { positions, indices });
        self.prims.insert((mesh.index(), prim.index()), d.clone());
        Ok(d)
    }
}

/// What the walk reads besides the document.
pub(super) struct WalkInput<'a> {
    pub buffers: &'a [Vec<u8>],
    pub materials: &'a [Material],
    pub default_material: u32,
    pub limits: &'a Limits,
    /// The animations, when the scene is loaded at a frame: meshes under their targets move.
    pub moving: Option<&'a Animations>,
}

/// Walks the node hierarchy of `scene`. A node under two parents is walked twice; `on_path`
/// finds cycles.
pub(super) fn walk(doc: &gltf::Document, scene: &gltf::Scene, input: &WalkInput, warnings: &mut Vec<String>) -> Result<Walked, SceneError> {
    check_expansion(doc, scene, input.limits)?;
    let mut budget = Budget::new(input.limits);
    let mut on_path = vec![false; doc.nodes().count()];
    let mut prims = PrimCache { prims: HashMap::new() };
    let mut warned_mesh = vec![false; doc.meshes().count()];
    let mut warned_node = vec![false; doc.nodes().count()];
    let mut out = Walked::default();
    // Whether each visit moves (it or an ancestor is animated).
    let mut moves: Vec<bool> = Vec::new();
    let mut stack: Vec<Step> = scene.nodes().map(|n| Step::Enter(n, Mat4::IDENTITY, None, 0)).collect();
    stack.reverse();
    while let Some(step) = stack.pop() {
        let (node, parent, parent_visit, depth) = match step {
            Step::Enter(node, parent, parent_visit, depth) => (node, parent, parent_visit, depth),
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
        // The file's matrix; a moving visit's world transform is only known per frame (posing),
        // and everything under it moves too.
        let local = Mat4::from_cols_array_2d(&node.transform().matrix());
        if !local.is_finite() {
            return Err(node_err(&node, "transform is not finite"));
        }
        let world = parent * local;
        let animated = input.moving.is_some_and(|a| a.animates(node.index()));
        let visit = out.visits.len() as u32;
        let moving = animated || parent_visit.is_some_and(|p| moves[p as usize]);
        moves.push(moving);
        out.visits.push(Visit {
            node: node.index(),
            name: name(node.name()).to_string(),
            parent: parent_visit,
            rest: local,
            rest_trs: node.transform().decomposed(),
            animated,
        });
        if let Some(mesh) = node.mesh() {
            let first_visit = !std::mem::replace(&mut warned_mesh[mesh.index()], true);
            if (node.skin().is_some() || node.weights().is_some() || mesh.weights().is_some())
                && !std::mem::replace(&mut warned_node[node.index()], true)
            {
                warnings.push(format!("node {} ({}): skinning and morph weights are ignored", node.index(), name(node.name())));
            }
            let mut mesh_out = moving.then(|| MovingMesh { visit, tris: Vec::new(), attributes: Vec::new() });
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
                let data = prims.get(&mesh, &prim, input.buffers, &mut budget)?;
                let (positions, indices) = (&data.positions, &data.indices);
                budget.triangles(&at, (indices.len() / 3) as u64)?;
                budget.check_time(&at)?;
                let material = prim.material().index().map(|i| i as u32).unwrap_or(input.default_material);
                let m = input.materials.get(material as usize).ok_or_else(|| perr(format!("material {material} does not exist")))?;
                let base = out.vertices.len();
                let raw = RawAttributes::read(&prim, &mesh, input.buffers, positions.len(), warnings)?;
                let attrs = raw.as_ref().map_or(0, |r| r.attrs);
                if let Some(raw) = raw {
                    if base + raw.count > u32::MAX as usize {
                        return Err(SceneError::TooLarge("more than 2³² vertices with attributes".into()));
                    }
                    out.vertices.resize(base + raw.count, Vertex::default());
                    match &mut mesh_out {
                        // Posed per frame.
                        Some(mm) => mm.attributes.push((base as u32, Arc::new(raw))),
                        None => raw.pose(world, &mut out.vertices[base..]),
                    }
                }
                let base = base as u32;
                // A textured emitter is not an area light: its radiance varies over the surface.
                let group = if m.emission.max_element() > 0.0 && m.emissive_texture.is_none() {
                    out.emitter_groups.push(m.emission);
                    out.emitter_groups.len() as u32 - 1
                } else {
                    NO_LIGHT
                };
                match &mut mesh_out {
                    Some(mm) => object_triangles(positions, indices, material, group, attrs, base, mm, &mut out.degenerate, &perr)?,
                    None => world_triangles(positions, indices, world, material, group, attrs, base, &mut out, &perr)?,
                }
            }
            out.moving.extend(mesh_out);
        }
        if let Some(cam) = node.camera() {
            budget.camera(&at)?;
            let perspective = match cam.projection() {
                gltf::camera::Projection::Perspective(p) => Some((p.yfov(), p.aspect_ratio())),
                gltf::camera::Projection::Orthographic(_) => None,
            };
            out.cameras.push(CameraNode { visit, node: node.index(), camera: cam.index(), perspective });
        }
        if let Some(light) = node.light() {
            budget.light(&at)?;
            let mut light_warnings = Vec::new();
            if let Some(l) = PunctualLight::new(&light, &mut light_warnings)? {
                out.punctual.push((visit, l));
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
            stack.push(Step::Enter(child, world, Some(visit), depth + 1));
        }
    }
    Ok(out)
}

/// A static primitive's triangles in world space; zero-area ones are counted and skipped.
#[allow(clippy::too_many_arguments)]
fn world_triangles(
    positions: &[[f32; 3]],
    indices: &[u32],
    world: Mat4,
    material: u32,
    group: u32,
    attrs: u8,
    base: u32,
    out: &mut Walked,
    perr: &dyn Fn(String) -> SceneError,
) -> Result<(), SceneError> {
    // A mirroring transform flips the winding, and with it the front face.
    let flip = world.determinant() < 0.0;
    // Only the referenced vertices are transformed: a primitive's cost per instance is its
    // triangle count, whatever the size of its POSITION accessor.
    let xf = |i: u32| Vec3A::from(world.transform_point3(positions[i as usize].into()));
    for t in indices.chunks_exact(3) {
        let t = if flip { [t[0], t[2], t[1]] } else { [t[0], t[1], t[2]] };
        let v = t.map(xf);
        if !v.iter().all(|p| p.is_finite()) {
            return Err(perr("a transformed vertex is not finite".into()));
        }
        let area2 = (v[1] - v[0]).cross(v[2] - v[0]).length_squared();
        if area2 <= 0.0 {
            out.degenerate += 1;
            continue;
        }
        // Finite vertices can still overflow the squared cross product (edges beyond ~4e9
        // units), which the fuzzer found loading with a NaN normal and area.
        if !area2.is_finite() {
            return Err(perr(format!(
                "a triangle is too large for single precision (its area overflows): vertices {:?}",
                v.map(|p| p.to_array())
            )));
        }
        let verts = if attrs != 0 { t.map(|i| base + i) } else { [0; 3] };
        out.tris.push(RawTriangle { v, material, emitter_group: group, verts, attrs });
    }
    Ok(())
}

/// A moving primitive's triangles in object space; those of zero area there are counted and
/// skipped (a rigid transform keeps the rest non-degenerate, unless it scales to nothing).
#[allow(clippy::too_many_arguments)]
fn object_triangles(
    positions: &[[f32; 3]],
    indices: &[u32],
    material: u32,
    group: u32,
    attrs: u8,
    base: u32,
    out: &mut MovingMesh,
    degenerate: &mut usize,
    perr: &dyn Fn(String) -> SceneError,
) -> Result<(), SceneError> {
    for t in indices.chunks_exact(3) {
        let t = [t[0], t[1], t[2]];
        let v = t.map(|i| Vec3::from(positions[i as usize]));
        if !v.iter().all(|p| p.is_finite()) {
            return Err(perr("a vertex is not finite".into()));
        }
        let area2 = (v[1] - v[0]).cross(v[2] - v[0]).length_squared();
        if area2 <= 0.0 {
            *degenerate += 1;
            continue;
        }
        let verts = if attrs != 0 { t.map(|i| base + i) } else { [0; 3] };
        out.tris.push((ObjectTriangle { v, material, light: NO_LIGHT, verts, attrs }, group));
    }
    Ok(())
}

fn node_err(node: &gltf::Node, msg: &str) -> SceneError {
    SceneError::Node { node: node.index(), name: name(node.name()).to_string(), msg: msg.to_string() }
}
