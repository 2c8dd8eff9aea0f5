//! The scene's alpha test of its cut-out triangles (glTF `alphaMode` MASK, and BLEND rendered as
//! a stochastic cut-out), handed to the BVH as a [`crate::bvh::AlphaTest`]: alpha is
//! baseColorFactor's × the alpha texture's at the hit's UV × COLOR_0's.

use super::texture::{TexRef, TextureSet};
use super::{ATTR_COLOR, ATTR_UV0, ATTR_UV1, AlphaMode, Material, TriangleInfo, Vertex};
use crate::bvh::{AlphaTest, Cutouts};
use glam::Vec2;
use std::collections::BTreeMap;
use std::sync::Arc;

/// How a cut-out material decides where it is transparent.
#[derive(Clone, Copy, Debug)]
pub struct CutoutMaterial {
    /// baseColorFactor's alpha.
    pub alpha: f32,
    pub texture: Option<TexRef>,
    /// MASK: opaque where alpha ≥ cutoff. `None`: BLEND, opaque with probability alpha.
    pub cutoff: Option<f32>,
}

/// One cut-out triangle: its material and per-vertex UVs (of the alpha texture's set) and
/// vertex alpha (COLOR_0's, 1 without it).
#[derive(Clone, Copy, Debug)]
pub struct CutoutTriangle {
    pub material: u32,
    pub uv: [Vec2; 3],
    pub alpha: [f32; 3],
}

/// The cut-out triangles and what their test reads.
#[derive(Debug)]
pub struct SceneCutouts {
    pub triangles: Vec<CutoutTriangle>,
    pub materials: Vec<CutoutMaterial>,
    pub textures: Arc<TextureSet>,
}

impl AlphaTest for SceneCutouts {
    fn opaque(&self, cutout: u32, b: Vec2, coin: &dyn Fn() -> f32) -> bool {
        let c = &self.triangles[cutout as usize];
        let m = &self.materials[c.material as usize];
        let w0 = 1.0 - b.x - b.y;
        let mut alpha = m.alpha * (c.alpha[0] * w0 + c.alpha[1] * b.x + c.alpha[2] * b.y);
        if let Some(t) = &m.texture {
            let uv = c.uv[0] * w0 + c.uv[1] * b.x + c.uv[2] * b.y;
            alpha *= self.textures.sample(t.texture, t.uv(uv), false).w;
        }
        match m.cutoff {
            Some(cut) => alpha >= cut,
            None => coin() < alpha,
        }
    }
}

/// The alpha test for the triangles whose material is MASK or BLEND (None when there are none).
pub(super) fn build_cutouts(
    triangles: &[TriangleInfo],
    vertices: &[Vertex],
    materials: &[Material],
    textures: &Arc<TextureSet>,
) -> Option<Cutouts> {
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
    (!tris.is_empty())
        .then(|| Cutouts { index, test: Arc::new(SceneCutouts { triangles: tris, materials: mats, textures: textures.clone() }) })
}
