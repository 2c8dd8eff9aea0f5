//! glTF 2.0 → [`Scene`], per the conventions in `tests/scenes/README.md`.
//!
//! Vertex attributes read: POSITION, NORMAL, TANGENT, TEXCOORD_0/1 and COLOR_0; textures:
//! baseColor, emissive and normal (with KHR_texture_transform). Fallbacks, each with a warning:
//! an image that does not decode leaves its textures out (the constant factors are used); a
//! NORMAL, TANGENT, TEXCOORD or COLOR_0 accessor with non-finite values is ignored for its
//! primitive (flat shading, UV (0, 0), white). Refused with an error naming the part: a
//! texture or accessor index out of range (the glTF validator's message), an attribute
//! accessor of the wrong type, an image larger than the texel limits (before decoding).

use super::animation::{self, Animations, FrameTime};
use super::gltf_extras::parse_extras;
use super::gltf_materials::{load_materials, load_textures};
use super::gltf_walk::{CameraNode, WalkInput, walk};
use super::layout::lay_out;
use super::limits::Limits;
use super::rig::{CameraPlan, Rig};
use super::uri::read_uri;
use super::{Material, MaterialKind, Scene, SceneError};
use glam::Vec3A;
use std::collections::BTreeSet;
use std::path::Path;
use std::sync::Arc;

/// Extensions whose content the renderer honours.
const SUPPORTED_EXTENSIONS: &[&str] = &["KHR_lights_punctual", "KHR_materials_emissive_strength", "KHR_texture_transform"];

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
    let scene_fps = animation::extras_fps(&scene)?;
    let animation = animation::resolve(animations.as_ref(), frame_time, scene_fps, &mut warnings)?;
    // At a frame, meshes under animated nodes are instances posed per frame; at the rest pose
    // nothing moves.
    let at_frame = animation.as_ref().and_then(|a| a.time).is_some();

    let textures = Arc::new(load_textures(&doc, &buffers, base_dir, &mut warnings)?);
    let materials = load_materials(&doc, &textures, &mut warnings)?;
    // glTF's default material (no `material` on a primitive): white Lambertian.
    let default_material = materials.len() as u32;
    let mut materials = materials;
    materials.push(Material::plain("default", MaterialKind::Diffuse, Vec3A::ONE, Vec3A::ZERO));

    let input =
        WalkInput { buffers: &buffers, materials: &materials, default_material, limits, moving: animations.as_ref().filter(|_| at_frame) };
    let mut walked = walk(&doc, &scene, &input, &mut warnings)?;
    if walked.degenerate > 0 {
        warnings.push(format!("{} degenerate (zero-area) triangles were skipped", walked.degenerate));
    }
    let triangle_count = walked.triangle_count();
    if triangle_count == 0 {
        return Err(SceneError::NoTriangles);
    }
    let camera = pick_camera(&walked.cameras, opts, &mut warnings)?;
    let visits = std::mem::take(&mut walked.visits);
    let punctual = std::mem::take(&mut walked.punctual);
    let (geometry, area) = lay_out(walked, punctual.len() as u32, &materials, &textures);
    let rig = Arc::new(Rig {
        visits,
        at_frame,
        animations,
        scene_fps,
        camera,
        punctual,
        area,
        geometry,
        materials,
        textures,
        background: extras.background,
        resolution: extras.resolution,
        warnings,
        triangle_count,
    });
    rig.pose(frame_time)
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

/// Which camera renders: the one `opts` names, else the first perspective one, else (none in
/// the file) an automatic one.
fn pick_camera(cameras: &[CameraNode], opts: &LoadOptions, warnings: &mut Vec<String>) -> Result<CameraPlan, SceneError> {
    if cameras.is_empty() && opts.camera.is_none() {
        return Ok(CameraPlan::Auto);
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
    Ok(CameraPlan::Node { visit: chosen.visit, node: chosen.node, yfov, aspect })
}
