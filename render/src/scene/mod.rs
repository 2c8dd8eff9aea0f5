//! The scene model: triangles, materials, lights, cameras and background — no more than the
//! renderer needs (ARCHITECTURE.md "The scene model").
//!
//! [`Scene::from_gltf_slice`] turns a `.gltf`/`.glb` into world-space triangles with a BVH over
//! them. Whatever the model does not support is reported in [`Scene::warnings`], never silently
//! misrendered; whatever cannot be rendered at all is a [`SceneError`] that names the fault.
//!
//! Surfaces carry what real scenes use: textures ([`texture`]), interpolated vertex normals,
//! normal maps, vertex colours and alpha cut-outs; [`Scene::surface`] evaluates them at a hit.

mod accessor;
pub mod animation;
mod gltf_extras;
mod gltf_lights;
mod gltf_load;
mod gltf_materials;
mod gltf_vertices;
mod limits;
mod surface;
pub mod texture;
mod uri;

use crate::bvh::Bvh;
use crate::camera::Camera;
use glam::Vec3A;
use std::path::Path;
use std::sync::Arc;
use texture::{TexRef, TextureSet};

pub use animation::{AnimationInfo, FrameTime};
pub use gltf_load::LoadOptions;
pub use limits::{DEFAULT_MAX_TRIANGLES, Limits};
pub use surface::SurfacePoint;

/// How a surface scatters light.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaterialKind {
    /// Lambertian: BRDF ρ/π.
    Diffuse,
    /// Perfect specular reflection with reflectance ρ and no Fresnel term.
    Mirror,
}

#[derive(Clone, Debug)]
pub struct Material {
    pub name: String,
    pub kind: MaterialKind,
    /// Lambertian albedo or mirror reflectance (linear RGB).
    pub albedo: Vec3A,
    /// Emitted radiance on the front face, W m⁻² sr⁻¹ (emissiveFactor × emissiveStrength).
    pub emission: Vec3A,
    /// baseColorTexture (sRGB), multiplied into `albedo`.
    pub base_color_texture: Option<TexRef>,
    /// emissiveTexture (sRGB), multiplied into `emission`. A material with one is not an area
    /// light for next-event estimation (its radiance varies over the surface); paths find it
    /// by BSDF sampling, which is unbiased but noisier.
    pub emissive_texture: Option<TexRef>,
    /// normalTexture and its scale.
    pub normal_texture: Option<(TexRef, f32)>,
    pub alpha_mode: AlphaMode,
    /// baseColorFactor's alpha (used by MASK and BLEND only).
    pub base_alpha: f32,
}

/// glTF `alphaMode`: how baseColor's alpha (factor × texture × COLOR_0) is used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AlphaMode {
    Opaque,
    /// Transparent where alpha < cutoff.
    Mask {
        cutoff: f32,
    },
    /// Rendered as a stochastic cut-out: opaque with probability alpha.
    Blend,
}

impl Material {
    /// A constant-coloured material with no textures.
    pub fn plain(name: &str, kind: MaterialKind, albedo: Vec3A, emission: Vec3A) -> Material {
        Material {
            name: name.into(),
            kind,
            albedo,
            emission,
            base_color_texture: None,
            emissive_texture: None,
            normal_texture: None,
            alpha_mode: AlphaMode::Opaque,
            base_alpha: 1.0,
        }
    }
}

impl Material {
    pub fn is_emissive(&self) -> bool {
        self.emission.max_element() > 0.0
    }
}

/// Per-triangle data in BVH order, so a hit's primitive id indexes it directly.
#[derive(Clone, Copy, Debug)]
pub struct TriangleInfo {
    /// Unit geometric normal on the front face (counter-clockwise winding).
    pub normal: Vec3A,
    pub material: u32,
    /// Index into [`Scene::lights`] of the area light this triangle belongs to, or [`NO_LIGHT`].
    pub light: u32,
    pub area: f32,
    /// Indices into [`Scene::vertices`] of its corners (meaningful when `attrs` is not 0).
    pub verts: [u32; 3],
    /// Which vertex attributes it has: [`ATTR_NORMAL`] | [`ATTR_TANGENT`] | [`ATTR_UV0`] | ...
    pub attrs: u8,
}

pub const NO_LIGHT: u32 = u32::MAX;

pub const ATTR_NORMAL: u8 = 1;
pub const ATTR_TANGENT: u8 = 2;
pub const ATTR_UV0: u8 = 4;
pub const ATTR_UV1: u8 = 8;
pub const ATTR_COLOR: u8 = 16;

/// Per-vertex shading attributes in world space (absent ones are zero; see
/// [`TriangleInfo::attrs`]).
#[derive(Clone, Copy, Debug, Default)]
pub struct Vertex {
    pub normal: [f32; 3],
    /// xyz and the bitangent sign w.
    pub tangent: [f32; 4],
    /// TEXCOORD_0 and TEXCOORD_1.
    pub uv: [[f32; 2]; 2],
    /// COLOR_0 (RGBA, linear).
    pub color: [f32; 4],
}

/// An emitter, as next-event estimation sees it.
#[derive(Clone, Debug)]
pub enum Light {
    /// The emissive triangles of one glTF primitive instance, sampled uniformly by area.
    Area {
        /// Triangle indices (BVH order) and the running area sum over them.
        triangles: Vec<u32>,
        cdf: Vec<f32>,
        area: f32,
        radiance: Vec3A,
    },
    /// Radiant intensity in W/sr (glTF candela / 683).
    Point { position: Vec3A, intensity: Vec3A },
    /// A point light restricted to a hard-edged cone around `direction`.
    Spot { position: Vec3A, direction: Vec3A, cos_outer: f32, intensity: Vec3A },
}

impl Light {
    /// Emitted power (luminance-weighted), for choosing lights in proportion to it.
    pub fn power(&self) -> f32 {
        use std::f32::consts::PI;
        match self {
            Light::Area { area, radiance, .. } => luminance(*radiance) * area * PI,
            Light::Point { intensity, .. } => luminance(*intensity) * 4.0 * PI,
            Light::Spot { intensity, cos_outer, .. } => luminance(*intensity) * 2.0 * PI * (1.0 - cos_outer),
        }
    }

    pub fn is_delta(&self) -> bool {
        !matches!(self, Light::Area { .. })
    }
}

/// Rec. 709 luminance of linear RGB.
#[inline]
pub fn luminance(c: Vec3A) -> f32 {
    crate::film::luminance(c.to_array())
}

/// A loaded, render-ready scene.
#[derive(Debug)]
pub struct Scene {
    pub bvh: Bvh,
    pub triangles: Vec<TriangleInfo>,
    /// Shading attributes of the triangles that have any.
    pub vertices: Vec<Vertex>,
    pub materials: Vec<Material>,
    /// Decoded images and samplers (shared with the BVH's alpha test).
    pub textures: Arc<TextureSet>,
    pub lights: Vec<Light>,
    /// How next-event estimation chooses among [`Scene::lights`].
    pub selection: LightSelection,
    pub camera: Camera,
    /// Radiance seen by rays that escape the scene.
    pub background: Vec3A,
    /// `scenes[0].extras.resolution`, if the file gives one.
    pub resolution: Option<(u32, u32)>,
    /// Everything in the file the model does not render, one line each.
    pub warnings: Vec<String>,
    /// Polygon (triangle) count after loading.
    pub triangle_count: usize,
    /// The animation's extent and the time this scene was built at; `None` when the file has
    /// no node animation.
    pub animation: Option<AnimationInfo>,
}

/// Why a scene cannot be rendered. Each variant names the part of the file at fault.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("not a readable glTF file: {0}")]
    Parse(String),
    #[error("the file has no scene to render")]
    NoScene,
    #[error("buffer {buffer}: {msg}")]
    Buffer { buffer: usize, msg: String },
    #[error("accessor {accessor}: {msg}")]
    Accessor { accessor: usize, msg: String },
    #[error("mesh {mesh} ({name}) primitive {primitive}: {msg}")]
    Primitive { mesh: usize, name: String, primitive: usize, msg: String },
    #[error("node {node} ({name}): {msg}")]
    Node { node: usize, name: String, msg: String },
    #[error("material {material} ({name}): {msg}")]
    Material { material: usize, name: String, msg: String },
    #[error("light {light}: {msg}")]
    Light { light: usize, msg: String },
    #[error("camera: {0}")]
    Camera(String),
    #[error("animation {animation} ({name}) {part}: {msg}")]
    Animation { animation: usize, name: String, part: String, msg: String },
    #[error("{0}")]
    Frame(String),
    #[error("scenes[0].extras: {0}")]
    Extras(String),
    #[error("the scene has no triangles to render")]
    NoTriangles,
    #[error("image {image} ({name}): {msg}")]
    Image { image: usize, name: String, msg: String },
    #[error("the scene is too large: {0}")]
    TooLarge(String),
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
}

impl Scene {
    /// Loads a `.gltf` or `.glb` file; external buffers resolve relative to its folder.
    pub fn load(path: &Path, opts: &LoadOptions) -> Result<Scene, SceneError> {
        Self::load_frame(path, opts, FrameTime::default())
    }

    /// Loads a scene posed at one frame of its animation (`FrameTime::default()`: the rest
    /// pose). The CLI and the farm both build frames through this, so a frame is the same
    /// wherever and in whichever range it is rendered.
    pub fn load_frame(path: &Path, opts: &LoadOptions, at: FrameTime) -> Result<Scene, SceneError> {
        let bytes = std::fs::read(path).map_err(|e| SceneError::Io { path: path.display().to_string(), source: e })?;
        Self::from_gltf_slice_frame(&bytes, path.parent(), opts, at)
    }

    /// Loads a scene from the bytes of a `.gltf` or `.glb`. With `base_dir` `None`, buffers must
    /// be embedded (data URIs or the GLB binary chunk), as for scenes submitted over HTTP.
    pub fn from_gltf_slice(bytes: &[u8], base_dir: Option<&Path>, opts: &LoadOptions) -> Result<Scene, SceneError> {
        Self::from_gltf_slice_frame(bytes, base_dir, opts, FrameTime::default())
    }

    /// [`Scene::from_gltf_slice`] posed at one frame (see [`Scene::load_frame`]).
    pub fn from_gltf_slice_frame(bytes: &[u8], base_dir: Option<&Path>, opts: &LoadOptions, at: FrameTime) -> Result<Scene, SceneError> {
        let limits = Limits { max_triangles: opts.max_triangles as u64, ..Limits::default() };
        Self::parse(bytes, base_dir, opts, &limits, at)
    }

    /// [`Scene::from_gltf_slice`] under explicit [`Limits`] on the work the file may ask for
    /// (the triangle cap is the lower of `limits.max_triangles` and `opts.max_triangles`: one
    /// check, in the load's budget).
    pub fn from_gltf_slice_with_limits(
        bytes: &[u8],
        base_dir: Option<&Path>,
        opts: &LoadOptions,
        limits: &Limits,
    ) -> Result<Scene, SceneError> {
        let limits = Limits { max_triangles: limits.max_triangles.min(opts.max_triangles as u64), ..limits.clone() };
        Self::parse(bytes, base_dir, opts, &limits, FrameTime::default())
    }

    fn parse(bytes: &[u8], base_dir: Option<&Path>, opts: &LoadOptions, limits: &Limits, at: FrameTime) -> Result<Scene, SceneError> {
        // The gltf crate is trusted not to panic on validated input; if it ever does on hostile
        // input, that must still be a clean refusal rather than a crashed worker.
        match std::panic::catch_unwind(|| gltf_load::load(bytes, base_dir, opts, limits, at)) {
            Ok(r) => r,
            Err(_) => Err(SceneError::Parse("the glTF parser failed on this file".into())),
        }
    }

    /// The camera to render with: `look_from`/`look_at`/`fov` of the settings, when given,
    /// override the scene's (a validated setting never fails here; a degenerate one falls
    /// back to the scene's camera).
    pub fn view(&self, settings: &crate::settings::RenderSettings) -> Camera {
        let yfov = settings.fov.map(f32::to_radians).unwrap_or_else(|| self.camera.yfov());
        match (settings.look_from, settings.look_at, settings.fov) {
            (Some(f), Some(a), _) => Camera::look_at(f.into(), a.into(), yfov).unwrap_or(self.camera),
            (_, _, Some(_)) => Camera { tan_half_fov: (yfov * 0.5).tan(), ..self.camera },
            _ => self.camera,
        }
    }

    /// Samples one light of the selected set in proportion to its power: (index, probability).
    #[inline]
    pub fn pick_light(&self, u: f32) -> Option<(usize, f32)> {
        let sel = &self.selection;
        let n = sel.cdf.len();
        if n == 0 {
            return None;
        }
        let k = sel.cdf.partition_point(|&c| c <= u).min(n - 1);
        let i = sel.sampled[k] as usize;
        Some((i, sel.pmf[i]))
    }

    /// Probability that [`Scene::pick_light`] returns light `i` (0 for lights sampled always).
    #[inline]
    pub fn light_pmf(&self, i: usize) -> f32 {
        self.selection.pmf[i]
    }
}

/// At most this many punctual lights are sampled at every vertex; more join the power-based
/// choice with the emitters.
pub const MAX_ALWAYS_SAMPLED: usize = 8;

/// Next-event estimation's choice of lights. Punctual lights (a few) get a shadow ray at every
/// vertex; the emitters are chosen one at a time in proportion to power. Choosing every light
/// by power starves small strong spots of samples where they matter (the hall scene's relMSE at
/// 16 spp was 1.49× Mitsuba's that way, 1.0× with spots sampled always).
#[derive(Clone, Debug, Default)]
pub struct LightSelection {
    /// Lights taking part in the power-based choice, and its cumulative distribution.
    pub sampled: Vec<u32>,
    pub cdf: Vec<f32>,
    /// Selection probability per light index (0 for the always-sampled ones).
    pub pmf: Vec<f32>,
    /// Lights sampled at every vertex.
    pub always: Vec<u32>,
}

impl LightSelection {
    pub fn new(lights: &[Light]) -> LightSelection {
        let punctual: Vec<u32> = (0..lights.len() as u32).filter(|&i| lights[i as usize].is_delta()).collect();
        let always = if punctual.len() <= MAX_ALWAYS_SAMPLED { punctual } else { Vec::new() };
        let sampled: Vec<u32> = (0..lights.len() as u32).filter(|i| !always.contains(i)).collect();
        let total: f32 = sampled.iter().map(|&i| lights[i as usize].power()).sum();
        let mut pmf = vec![0.0; lights.len()];
        let mut cdf = Vec::with_capacity(sampled.len());
        if total > 0.0 {
            let mut acc = 0.0;
            for &i in &sampled {
                pmf[i as usize] = lights[i as usize].power() / total;
                acc += pmf[i as usize];
                cdf.push(acc);
            }
            if let Some(last) = cdf.last_mut() {
                *last = 1.0;
            }
        }
        let (sampled, cdf) = if total > 0.0 { (sampled, cdf) } else { (Vec::new(), Vec::new()) };
        LightSelection { sampled, cdf, pmf, always }
    }
}

/// A glTF object's name for an error message ("unnamed" when it has none).
fn name(n: Option<&str>) -> &str {
    n.unwrap_or("unnamed")
}

/// The image size needs the scene, so it is here and `settings` stays a leaf module.
impl crate::settings::RenderSettings {
    /// The image size for `scene`: explicit width/height, else the scene's extras, else 512
    /// wide at the camera's aspect ratio.
    pub fn resolve_size(&self, scene: &Scene) -> (u32, u32) {
        match (self.width, self.height, scene.resolution) {
            (None, None, Some(r)) => r,
            (w, h, _) => scene.camera.default_resolution(w, h),
        }
    }
}
