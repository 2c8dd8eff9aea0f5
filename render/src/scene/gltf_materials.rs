//! glTF materials and textures: what `gltf_load` reads from a file's `materials`, `textures`,
//! `images` and `samplers` (base colour, emission, normal maps, alpha, texture transforms).

use super::texture::{self, IDENTITY_TRANSFORM, TexRef, Texture, TextureSet};
use super::uri::read_uri;
use super::{AlphaMode, Material, MaterialKind, SceneError, name};
use glam::Vec3A;
use std::collections::BTreeSet;
use std::path::Path;

/// The images the supported texture slots use, decoded once, and every texture's sampler.
/// An image that fails to decode is a warning, and textures using it are left out of the
/// materials (`TextureSet::images` keeps a 0×0 placeholder so indices stay valid).
pub(super) fn load_textures(
    doc: &gltf::Document,
    buffers: &[Vec<u8>],
    base_dir: Option<&Path>,
    warnings: &mut Vec<String>,
) -> Result<TextureSet, SceneError> {
    let mut used: BTreeSet<usize> = BTreeSet::new();
    for m in doc.materials() {
        let pbr = m.pbr_metallic_roughness();
        used.extend(pbr.base_color_texture().map(|t| t.texture().source().index()));
        used.extend(m.emissive_texture().map(|t| t.texture().source().index()));
        used.extend(m.normal_texture().map(|t| t.texture().source().index()));
    }
    let mut set = TextureSet::default();
    let mut total: u64 = 0;
    for img in doc.images() {
        let iname = name(img.name()).to_string();
        let ierr = |msg: String| SceneError::Image { image: img.index(), name: iname.clone(), msg };
        if !used.contains(&img.index()) {
            set.images.push(texture::Image::empty());
            continue;
        }
        let bytes: Result<Vec<u8>, String> = match img.source() {
            gltf::image::Source::View { view, .. } => {
                let buf = &buffers[view.buffer().index()];
                let end = view.offset().checked_add(view.length());
                match end {
                    Some(e) if e <= buf.len() => Ok(buf[view.offset()..e].to_vec()),
                    _ => Err(format!("bufferView {} runs past the end of buffer {}", view.index(), view.buffer().index())),
                }
            }
            gltf::image::Source::Uri { uri, .. } => read_uri(uri, base_dir),
        };
        let budget = texture::MAX_IMAGE_TEXELS.min(texture::MAX_TOTAL_TEXELS - total);
        let decoded = bytes.map_err(texture::DecodeError::Invalid).and_then(|b| texture::decode(&b, budget));
        match decoded {
            Ok(image) => {
                total += image.width as u64 * image.height as u64;
                set.images.push(image);
            }
            // Too many texels is a resource limit, not a broken file: refuse the scene rather
            // than render it without its textures.
            Err(texture::DecodeError::TooLarge(msg)) => return Err(ierr(msg)),
            Err(texture::DecodeError::Invalid(msg)) => {
                warnings.push(format!("image {} ({iname}): {msg}; textures using it are ignored (constant factors used)", img.index()));
                set.images.push(texture::Image::empty());
            }
        }
    }
    for t in doc.textures() {
        let s = t.sampler();
        set.textures.push(Texture {
            image: t.source().index() as u32,
            wrap_s: s.wrap_s().into(),
            wrap_t: s.wrap_t().into(),
            nearest: s.mag_filter() == Some(gltf::texture::MagFilter::Nearest),
        });
    }
    Ok(set)
}

/// A texture slot as a [`TexRef`], or `None` (with a warning) when it cannot be used.
pub(super) fn tex_ref(
    slot: &str,
    mat: usize,
    mname: &str,
    texture: gltf::texture::Texture,
    set: u32,
    transform: Option<(Option<u32>, [f32; 6])>,
    textures: &TextureSet,
    warnings: &mut Vec<String>,
) -> Option<TexRef> {
    let (set, transform) = match transform {
        Some((over, m)) => (over.unwrap_or(set), m),
        None => (set, IDENTITY_TRANSFORM),
    };
    let img = &textures.images[texture.source().index()];
    if img.width == 0 {
        return None; // undecodable: warned about already
    }
    if set > 1 {
        warnings.push(format!(
            "material {mat} ({mname}): {slot} uses TEXCOORD_{set}; only TEXCOORD_0 and TEXCOORD_1 are read, so it is ignored"
        ));
        return None;
    }
    Some(TexRef { texture: texture.index() as u32, set: set as u8, transform })
}

/// KHR_texture_transform from its JSON (for texture infos the gltf crate gives no accessor
/// for, such as normalTexture): (texCoord override, matrix).
pub(super) fn transform_json(v: Option<&serde_json::Value>) -> Option<(Option<u32>, [f32; 6])> {
    let v = v?;
    let pair = |k: &str, d: [f32; 2]| {
        v.get(k)
            .and_then(|a| a.as_array())
            .filter(|a| a.len() == 2)
            .map_or(d, |a| [a[0].as_f64().unwrap_or(d[0] as f64) as f32, a[1].as_f64().unwrap_or(d[1] as f64) as f32])
    };
    let rotation = v.get("rotation").and_then(|r| r.as_f64()).unwrap_or(0.0) as f32;
    let tc = v.get("texCoord").and_then(|t| t.as_u64()).map(|t| t as u32);
    Some((tc, texture::transform_matrix(pair("offset", [0.0, 0.0]), rotation, pair("scale", [1.0, 1.0]))))
}

pub(super) fn info_transform(info: &gltf::texture::Info) -> Option<(Option<u32>, [f32; 6])> {
    info.texture_transform().map(|t| (t.tex_coord(), texture::transform_matrix(t.offset(), t.rotation(), t.scale())))
}

pub(super) fn load_materials(doc: &gltf::Document, textures: &TextureSet, warnings: &mut Vec<String>) -> Result<Vec<Material>, SceneError> {
    let mut out = Vec::new();
    for (i, m) in doc.materials().enumerate() {
        let mname = name(m.name()).to_string();
        let merr = |msg: String| SceneError::Material { material: i, name: mname.clone(), msg };
        let pbr = m.pbr_metallic_roughness();
        let bc = pbr.base_color_factor();
        let em = m.emissive_factor();
        let strength = m.emissive_strength().unwrap_or(1.0);
        let (metallic, roughness) = (pbr.metallic_factor(), pbr.roughness_factor());
        let cutoff = m.alpha_cutoff().unwrap_or(0.5);
        let all = bc.iter().chain(em.iter()).chain([strength, metallic, roughness, cutoff].iter()).copied().collect::<Vec<f32>>();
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
        // Textures that only modulate what the model does not render (metallic/roughness,
        // ambient occlusion, which a path tracer computes) are ignored with a note.
        let ignored = [
            ("metallicRoughnessTexture", pbr.metallic_roughness_texture().is_some() && metallic > 0.0),
            ("occlusionTexture", m.occlusion_texture().is_some()),
        ];
        for (t, present) in ignored {
            if present {
                warnings.push(format!("material {i} ({mname}): {t} is not supported and is ignored"));
            }
        }
        let base_color_texture = pbr
            .base_color_texture()
            .and_then(|t| tex_ref("baseColorTexture", i, &mname, t.texture(), t.tex_coord(), info_transform(&t), textures, warnings));
        let emissive_texture = m
            .emissive_texture()
            .and_then(|t| tex_ref("emissiveTexture", i, &mname, t.texture(), t.tex_coord(), info_transform(&t), textures, warnings));
        let normal_texture = m.normal_texture().and_then(|t| {
            let tr = transform_json(t.extension_value("KHR_texture_transform"));
            let scale = t.scale();
            tex_ref("normalTexture", i, &mname, t.texture(), t.tex_coord(), tr, textures, warnings)
                .map(|r| (r, if scale.is_finite() { scale } else { 1.0 }))
        });
        let alpha_mode = match m.alpha_mode() {
            gltf::material::AlphaMode::Opaque => AlphaMode::Opaque,
            gltf::material::AlphaMode::Mask => AlphaMode::Mask { cutoff },
            gltf::material::AlphaMode::Blend => {
                warnings.push(format!(
                    "material {i} ({mname}): alphaMode BLEND is rendered as a stochastic cut-out (opaque with probability alpha, no tint)"
                ));
                AlphaMode::Blend
            }
        };
        out.push(Material {
            name: mname,
            kind: if mirror { MaterialKind::Mirror } else { MaterialKind::Diffuse },
            albedo,
            emission: Vec3A::new(em[0], em[1], em[2]) * strength,
            base_color_texture,
            emissive_texture,
            normal_texture,
            alpha_mode,
            base_alpha: bc[3],
        });
    }
    Ok(out)
}
