//! glTF 2.0 → [`Scene`], per the conventions in `tests/scenes/README.md`.

use super::accessor::{read_indices, read_vec3};
use super::{Light, LightSelection, Material, MaterialKind, NO_LIGHT, Scene, SceneError, TriangleInfo};
use crate::bvh::Bvh;
use crate::camera::Camera;
use base64::Engine;
use glam::{Mat4, Vec3A};
use std::collections::BTreeSet;
use std::path::Path;

/// KHR_lights_punctual intensities are photometric (candela); radiometric W/sr = cd / 683.
pub const LUMENS_PER_WATT: f32 = 683.0;

/// Extensions whose content the renderer honours.
const SUPPORTED_EXTENSIONS: &[&str] = &["KHR_lights_punctual", "KHR_materials_emissive_strength"];

#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Which camera node to render (depth-first order over the scene's nodes); default the first.
    pub camera: Option<usize>,
    /// Refuse scenes with more triangles than this.
    pub max_triangles: usize,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { camera: None, max_triangles: 20_000_000 }
    }
}

struct RawTriangle {
    v: [Vec3A; 3],
    material: u32,
    /// Index of the emissive primitive instance, if the material emits.
    emitter_group: u32,
}

/// A camera node met during the walk: its world transform and, if perspective, (yfov, aspect).
struct CameraNode {
    node: usize,
    camera: usize,
    world: Mat4,
    perspective: Option<(f32, Option<f32>)>,
}

pub(super) fn load(bytes: &[u8], base_dir: Option<&Path>, opts: &LoadOptions) -> Result<Scene, SceneError> {
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| SceneError::Parse(e.to_string()))?;
    let doc = gltf.document;
    let mut warnings: Vec<String> = Vec::new();

    let buffers = load_buffers(&doc, gltf.blob, base_dir)?;
    warn_unsupported(&doc, &mut warnings);

    let scene = doc.default_scene().or_else(|| doc.scenes().next()).ok_or(SceneError::NoScene)?;
    let extras = parse_extras(&scene)?;

    let materials = load_materials(&doc, &mut warnings)?;
    // glTF's default material (no `material` on a primitive): white Lambertian.
    let default_material = materials.len() as u32;
    let mut materials = materials;
    materials.push(Material { name: "default".into(), kind: MaterialKind::Diffuse, albedo: Vec3A::ONE, emission: Vec3A::ZERO });

    // Walk the node hierarchy, depth first, collecting world-space triangles, lights and cameras.
    let mut tris: Vec<RawTriangle> = Vec::new();
    let mut lights: Vec<Light> = Vec::new();
    let mut cameras: Vec<CameraNode> = Vec::new();
    let mut emitter_groups: Vec<Vec3A> = Vec::new();
    let mut degenerate = 0usize;
    let mut stack: Vec<(gltf::Node, Mat4, usize)> = scene.nodes().map(|n| (n, Mat4::IDENTITY, 0)).collect();
    stack.reverse();
    while let Some((node, parent, depth)) = stack.pop() {
        if depth > 256 {
            return Err(node_err(&node, "node hierarchy is deeper than 256 levels (a cycle?)"));
        }
        let local = Mat4::from_cols_array_2d(&node.transform().matrix());
        if !local.is_finite() {
            return Err(node_err(&node, "transform is not finite"));
        }
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            if node.skin().is_some() || node.weights().is_some() || mesh.weights().is_some() {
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
                    warnings.push(format!(
                        "mesh {} ({}) primitive {}: mode {:?} is not supported (only TRIANGLES); skipped",
                        mesh.index(),
                        name(mesh.name()),
                        prim.index(),
                        prim.mode()
                    ));
                    continue;
                }
                if prim.morph_targets().next().is_some() {
                    warnings.push(format!("mesh {} primitive {}: morph targets are ignored", mesh.index(), prim.index()));
                }
                let pos_acc = prim.get(&gltf::Semantic::Positions).ok_or_else(|| perr("has no POSITION attribute".into()))?;
                let positions = read_vec3(&pos_acc, &buffers)?;
                let indices = match prim.indices() {
                    Some(acc) => read_indices(&acc, &buffers)?,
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
                let material = prim.material().index().map(|i| i as u32).unwrap_or(default_material);
                let emission = materials[material as usize].emission;
                let group = if emission.max_element() > 0.0 {
                    emitter_groups.push(emission);
                    emitter_groups.len() as u32 - 1
                } else {
                    NO_LIGHT
                };
                // A mirroring transform flips the winding, and with it the front face.
                let flip = world.determinant() < 0.0;
                let world_pos: Vec<Vec3A> = positions.iter().map(|p| Vec3A::from(world.transform_point3((*p).into()))).collect();
                for t in indices.chunks_exact(3) {
                    let (a, b, c) = (world_pos[t[0] as usize], world_pos[t[1] as usize], world_pos[t[2] as usize]);
                    let v = if flip { [a, c, b] } else { [a, b, c] };
                    if !v.iter().all(|p| p.is_finite()) {
                        return Err(perr("a transformed vertex is not finite".into()));
                    }
                    if (v[1] - v[0]).cross(v[2] - v[0]).length_squared() <= 0.0 {
                        degenerate += 1;
                        continue;
                    }
                    tris.push(RawTriangle { v, material, emitter_group: group });
                }
                if tris.len() > opts.max_triangles {
                    return Err(SceneError::TooLarge(format!("more than {} triangles", opts.max_triangles)));
                }
            }
        }
        if let Some(cam) = node.camera() {
            let perspective = match cam.projection() {
                gltf::camera::Projection::Perspective(p) => Some((p.yfov(), p.aspect_ratio())),
                gltf::camera::Projection::Orthographic(_) => None,
            };
            cameras.push(CameraNode { node: node.index(), camera: cam.index(), world, perspective });
        }
        if let Some(light) = node.light() {
            if let Some(l) = convert_light(&light, world, &mut warnings)? {
                lights.push(l);
            }
        }
        let children: Vec<_> = node.children().collect();
        for child in children.into_iter().rev() {
            stack.push((child, world, depth + 1));
        }
    }
    if degenerate > 0 {
        warnings.push(format!("{degenerate} degenerate (zero-area) triangles were skipped"));
    }
    if tris.is_empty() {
        return Err(SceneError::NoTriangles);
    }

    let camera = pick_camera(&cameras, opts, &mut warnings)?;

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
        triangles.push(TriangleInfo { normal: n.normalize(), material: t.material, light: NO_LIGHT, area });
    }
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
        materials,
        lights,
        selection,
        camera,
        background: extras.background,
        resolution: extras.resolution,
        warnings,
        triangle_count,
    })
}

fn name(n: Option<&str>) -> &str {
    n.unwrap_or("unnamed")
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
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                let (_, payload) = uri.split_once(',').ok_or_else(|| berr("malformed data URI (no comma)".into()))?;
                if !uri[..uri.find(',').unwrap_or(0)].ends_with(";base64") {
                    return Err(berr("data URI is not base64-encoded".into()));
                }
                base64::engine::general_purpose::STANDARD
                    .decode(payload.trim())
                    .map_err(|e| berr(format!("data URI is not valid base64: {e}")))?
            }
            gltf::buffer::Source::Uri(uri) => {
                let dir = base_dir.ok_or_else(|| {
                    berr(format!(
                        "refers to the external file '{uri}', which was not supplied (submit a .glb or a .gltf with embedded buffers)"
                    ))
                })?;
                let rel = percent_decode(uri);
                let rel_path = Path::new(&rel);
                // Relative paths inside the scene's folder only: a scene must not read
                // arbitrary files of the machine that renders it.
                if rel_path.is_absolute() || rel_path.components().any(|c| matches!(c, std::path::Component::ParentDir)) {
                    return Err(berr(format!("external file '{uri}' is outside the scene's folder")));
                }
                let p = dir.join(rel_path);
                std::fs::read(&p).map_err(|e| berr(format!("cannot read '{}': {e}", p.display())))?
            }
        };
        if data.len() < b.length() {
            return Err(berr(format!("holds {} bytes but byteLength says {}", data.len(), b.length())));
        }
        out.push(data);
    }
    Ok(out)
}

/// A URI's `%XX` escapes decoded (`percent-encoding`); invalid UTF-8 becomes U+FFFD.
fn percent_decode(s: &str) -> String {
    percent_encoding::percent_decode_str(s).decode_utf8_lossy().into_owned()
}

fn warn_unsupported(doc: &gltf::Document, warnings: &mut Vec<String>) {
    let used: BTreeSet<&str> = doc.extensions_used().collect();
    for ext in used {
        if !SUPPORTED_EXTENSIONS.contains(&ext) {
            warnings.push(format!("extension {ext} is not supported and is ignored"));
        }
    }
    let animations = doc.animations().count();
    if animations > 0 {
        warnings.push(format!("{animations} animation(s) ignored: the scene renders at its rest pose"));
    }
    if doc.skins().count() > 0 {
        warnings.push("skins are ignored".into());
    }
}

struct Extras {
    background: Vec3A,
    resolution: Option<(u32, u32)>,
}

fn parse_extras(scene: &gltf::Scene) -> Result<Extras, SceneError> {
    let mut out = Extras { background: Vec3A::ZERO, resolution: None };
    let Some(raw) = scene.extras() else {
        return Ok(out);
    };
    let v: serde_json::Value = serde_json::from_str(raw.get()).map_err(|e| SceneError::Extras(e.to_string()))?;
    if let Some(bg) = v.get("background_radiance") {
        let a = bg
            .as_array()
            .filter(|a| a.len() == 3)
            .and_then(|a| a.iter().map(|x| x.as_f64().map(|f| f as f32)).collect::<Option<Vec<f32>>>())
            .ok_or_else(|| SceneError::Extras("background_radiance must be an array of 3 numbers".into()))?;
        if a.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(SceneError::Extras(format!("background_radiance {a:?} must be finite and non-negative")));
        }
        out.background = Vec3A::new(a[0], a[1], a[2]);
    }
    if let Some(r) = v.get("resolution") {
        let a = r
            .as_array()
            .filter(|a| a.len() == 2)
            .and_then(|a| a.iter().map(|x| x.as_u64()).collect::<Option<Vec<u64>>>())
            .ok_or_else(|| SceneError::Extras("resolution must be [width, height] as positive integers".into()))?;
        if a.iter().any(|&x| x == 0 || x > 65_536) {
            return Err(SceneError::Extras(format!("resolution {a:?} must be within 1..=65536")));
        }
        out.resolution = Some((a[0] as u32, a[1] as u32));
    }
    Ok(out)
}

fn load_materials(doc: &gltf::Document, warnings: &mut Vec<String>) -> Result<Vec<Material>, SceneError> {
    let mut out = Vec::new();
    for (i, m) in doc.materials().enumerate() {
        let mname = name(m.name()).to_string();
        let merr = |msg: String| SceneError::Material { material: i, name: mname.clone(), msg };
        let pbr = m.pbr_metallic_roughness();
        let bc = pbr.base_color_factor();
        let em = m.emissive_factor();
        let strength = m.emissive_strength().unwrap_or(1.0);
        let (metallic, roughness) = (pbr.metallic_factor(), pbr.roughness_factor());
        let all = bc.iter().chain(em.iter()).chain([strength, metallic, roughness].iter()).copied().collect::<Vec<f32>>();
        if all.iter().any(|x| !x.is_finite()) {
            return Err(merr("has a non-finite factor".into()));
        }
        if em.iter().any(|&x| x < 0.0) || strength < 0.0 {
            return Err(merr("emission must be non-negative".into()));
        }
        let mut albedo = Vec3A::new(bc[0], bc[1], bc[2]);
        if albedo.min_element() < 0.0 || albedo.max_element() > 1.0 {
            warnings.push(format!("material {i} ({mname}): baseColorFactor {:?} clamped to [0, 1]", &bc[..3]));
            albedo = albedo.clamp(Vec3A::ZERO, Vec3A::ONE);
        }
        let mirror = metallic == 1.0 && roughness == 0.0;
        if !mirror && metallic > 0.0 {
            warnings.push(format!(
                "material {i} ({mname}): metallic {metallic} roughness {roughness} is rendered as Lambertian (only metallic 1, roughness 0 is a mirror)"
            ));
        }
        let tex = [
            ("baseColorTexture", pbr.base_color_texture().is_some()),
            ("metallicRoughnessTexture", pbr.metallic_roughness_texture().is_some()),
            ("normalTexture", m.normal_texture().is_some()),
            ("occlusionTexture", m.occlusion_texture().is_some()),
            ("emissiveTexture", m.emissive_texture().is_some()),
        ];
        for (t, present) in tex {
            if present {
                warnings.push(format!("material {i} ({mname}): {t} is not supported; the constant factor is used"));
            }
        }
        if m.alpha_mode() != gltf::material::AlphaMode::Opaque || bc[3] < 1.0 {
            warnings.push(format!("material {i} ({mname}): transparency (alphaMode/alpha) is ignored; rendered opaque"));
        }
        out.push(Material {
            name: mname,
            kind: if mirror { MaterialKind::Mirror } else { MaterialKind::Diffuse },
            albedo,
            emission: Vec3A::new(em[0], em[1], em[2]) * strength,
        });
    }
    Ok(out)
}

fn convert_light(light: &gltf::khr_lights_punctual::Light, world: Mat4, warnings: &mut Vec<String>) -> Result<Option<Light>, SceneError> {
    use gltf::khr_lights_punctual::Kind;
    let lerr = |msg: String| SceneError::Light { light: light.index(), msg };
    let c = light.color();
    let intensity = light.intensity();
    if !c.iter().all(|x| x.is_finite() && *x >= 0.0) || !intensity.is_finite() || intensity < 0.0 {
        return Err(lerr("color and intensity must be finite and non-negative".into()));
    }
    if light.range().is_some() {
        warnings.push(format!("light {}: range is ignored (lights fall off physically, 1/r²)", light.index()));
    }
    let radiant = Vec3A::new(c[0], c[1], c[2]) * (intensity / LUMENS_PER_WATT);
    let position = Vec3A::from(world.transform_point3(glam::Vec3::ZERO));
    let direction = Vec3A::from(world.transform_vector3(glam::Vec3::NEG_Z)).normalize_or_zero();
    Ok(match light.kind() {
        Kind::Point => Some(Light::Point { position, intensity: radiant }),
        Kind::Spot { inner_cone_angle, outer_cone_angle } => {
            if !(outer_cone_angle > 0.0 && outer_cone_angle <= std::f32::consts::FRAC_PI_2) || direction == Vec3A::ZERO {
                return Err(lerr(format!(
                    "spot outerConeAngle {outer_cone_angle} must be in (0, π/2] with a non-degenerate node rotation"
                )));
            }
            if outer_cone_angle - inner_cone_angle > 0.01 {
                warnings.push(format!(
                    "light {}: spot falloff between innerConeAngle {inner_cone_angle:.3} and outerConeAngle {outer_cone_angle:.3} is rendered hard-edged at the outer angle",
                    light.index()
                ));
            }
            Some(Light::Spot { position, direction, cos_outer: outer_cone_angle.cos(), intensity: radiant })
        }
        Kind::Directional => {
            warnings.push(format!("light {}: directional lights are not supported; skipped", light.index()));
            None
        }
    })
}

fn pick_camera(cameras: &[CameraNode], opts: &LoadOptions, warnings: &mut Vec<String>) -> Result<Camera, SceneError> {
    if cameras.is_empty() {
        return Err(SceneError::Camera("the scene has no camera node (add a perspective camera)".into()));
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

#[cfg(test)]
mod tests {
    use super::percent_decode;

    #[test]
    fn percent_decode_handles_escapes_and_multibyte_text() {
        assert_eq!(percent_decode("my%20scene.bin"), "my scene.bin");
        assert_eq!(percent_decode("caf%C3%A9.bin"), "café.bin");
        // A multi-byte character within two bytes after % used to be sliced mid-character (a panic).
        assert_eq!(percent_decode("a%é.bin"), "a%é.bin");
        assert_eq!(percent_decode("%é"), "%é");
        assert_eq!(percent_decode("x%aé.bin"), "x%aé.bin");
        assert_eq!(percent_decode("50%"), "50%");
        assert_eq!(percent_decode("%zz"), "%zz");
    }
}
