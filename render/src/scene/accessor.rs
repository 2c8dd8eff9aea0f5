//! Bounds-checked reads of glTF accessors.
//!
//! The `gltf` crate's own readers trust the file; a render farm cannot. Every read here checks
//! the buffer view and buffer ranges and names the accessor at fault.

use super::SceneError;
use gltf::accessor::{DataType, Dimensions};

/// The byte range and layout of one accessor, resolved and checked against its buffer.
pub(super) struct Layout<'b> {
    pub bytes: &'b [u8],
    pub offset: usize,
    pub stride: usize,
    pub count: usize,
}

impl Layout<'_> {
    /// Each element's first `n` components of `size` bytes (the rest 0), decoded as `data_type`:
    /// floats as they are, normalised integers per the glTF specification ("Animations",
    /// "Meshes": `c / (2^bits − 1)`, signed ones clamped at −1). The caller has checked that
    /// `size` is `data_type`'s size and that [`layout`] was given `n * size`.
    pub fn components(&self, n: usize, size: usize, data_type: DataType) -> Vec<[f32; 4]> {
        (0..self.count)
            .map(|i| {
                let o = self.offset + i * self.stride;
                let mut v = [0f32; 4];
                for (k, c) in v.iter_mut().take(n).enumerate() {
                    let b = &self.bytes[o + k * size..o + (k + 1) * size];
                    *c = match data_type {
                        DataType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                        DataType::I16 => (i16::from_le_bytes([b[0], b[1]]) as f32 / 32767.0).max(-1.0),
                        DataType::U16 => u16::from_le_bytes([b[0], b[1]]) as f32 / 65535.0,
                        DataType::I8 => (b[0] as i8 as f32 / 127.0).max(-1.0),
                        _ => b[0] as f32 / 255.0,
                    };
                }
                v
            })
            .collect()
    }
}

pub(super) fn layout<'b>(acc: &gltf::Accessor, buffers: &'b [Vec<u8>], elem_size: usize) -> Result<Layout<'b>, SceneError> {
    let bad = |msg: String| SceneError::Accessor { accessor: acc.index(), msg };
    if acc.sparse().is_some() {
        return Err(bad("sparse accessors are not supported".into()));
    }
    let view = acc.view().ok_or_else(|| bad("has no bufferView (all-zero accessors are not supported)".into()))?;
    let buffer = buffers.get(view.buffer().index()).ok_or_else(|| bad(format!("refers to missing buffer {}", view.buffer().index())))?;
    let stride = view.stride().unwrap_or(elem_size);
    if stride < elem_size {
        return Err(bad(format!("byteStride {stride} is smaller than its element size {elem_size}")));
    }
    let count = acc.count();
    let view_end = view.offset().checked_add(view.length());
    if view_end.is_none_or(|e| e > buffer.len()) {
        return Err(bad(format!(
            "bufferView {} (offset {}, length {}) runs past the end of buffer {} ({} bytes)",
            view.index(),
            view.offset(),
            view.length(),
            view.buffer().index(),
            buffer.len()
        )));
    }
    if count == 0 {
        return Ok(Layout { bytes: &[], offset: 0, stride, count });
    }
    let need = (count - 1).checked_mul(stride).and_then(|v| v.checked_add(elem_size)).and_then(|v| v.checked_add(acc.offset()));
    match need {
        Some(n) if n <= view.length() => {}
        _ => {
            return Err(bad(format!(
                "{count} elements of {elem_size} bytes (stride {stride}, offset {}) do not fit in bufferView {} of {} bytes",
                acc.offset(),
                view.index(),
                view.length()
            )));
        }
    }
    let start = view.offset() + acc.offset();
    Ok(Layout { bytes: &buffer[start..view.offset() + view.length()], offset: 0, stride, count })
}

/// Reads a VEC3 float accessor (POSITION), refusing NaN and infinite values.
pub fn read_vec3(acc: &gltf::Accessor, buffers: &[Vec<u8>]) -> Result<Vec<[f32; 3]>, SceneError> {
    let bad = |msg: String| SceneError::Accessor { accessor: acc.index(), msg };
    if acc.dimensions() != Dimensions::Vec3 || acc.data_type() != DataType::F32 {
        return Err(bad(format!("is {:?} of {:?}; a POSITION must be VEC3 of FLOAT", acc.dimensions(), acc.data_type())));
    }
    let l = layout(acc, buffers, 12)?;
    let mut out = Vec::with_capacity(l.count);
    for i in 0..l.count {
        let o = l.offset + i * l.stride;
        let mut v = [0f32; 3];
        for (k, c) in v.iter_mut().enumerate() {
            let b = &l.bytes[o + 4 * k..o + 4 * k + 4];
            *c = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        if !v.iter().all(|c| c.is_finite()) {
            return Err(bad(format!("element {i} is not finite: {v:?}")));
        }
        out.push(v);
    }
    Ok(out)
}

/// Reads a SCALAR unsigned-integer accessor (indices).
pub fn read_indices(acc: &gltf::Accessor, buffers: &[Vec<u8>]) -> Result<Vec<u32>, SceneError> {
    let bad = |msg: String| SceneError::Accessor { accessor: acc.index(), msg };
    if acc.dimensions() != Dimensions::Scalar {
        return Err(bad(format!("is {:?}; indices must be SCALAR", acc.dimensions())));
    }
    let size = match acc.data_type() {
        DataType::U8 => 1,
        DataType::U16 => 2,
        DataType::U32 => 4,
        other => {
            return Err(bad(format!("has component type {other:?}; indices must be unsigned integers")));
        }
    };
    let l = layout(acc, buffers, size)?;
    let mut out = Vec::with_capacity(l.count);
    for i in 0..l.count {
        let o = l.offset + i * l.stride;
        let b = &l.bytes[o..o + size];
        out.push(match size {
            1 => b[0] as u32,
            2 => u16::from_le_bytes([b[0], b[1]]) as u32,
            _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        });
    }
    Ok(out)
}

/// Reads a float vertex attribute (NORMAL, TANGENT, TEXCOORD_n, COLOR_0) as up to four
/// components (missing ones 0). `dims` lists the accepted element shapes; `normalized_ok` also
/// accepts normalized UNSIGNED_BYTE / UNSIGNED_SHORT components, as glTF allows for UVs and
/// colours. `what` names the attribute in errors. Non-finite values are returned as they are:
/// the caller decides whether they are an error or a warning.
pub fn read_floats(
    acc: &gltf::Accessor,
    buffers: &[Vec<u8>],
    what: &str,
    dims: &[Dimensions],
    normalized_ok: bool,
) -> Result<Vec<[f32; 4]>, SceneError> {
    let bad = |msg: String| SceneError::Accessor { accessor: acc.index(), msg };
    let n = match acc.dimensions() {
        d if !dims.contains(&d) => {
            return Err(bad(format!("is {d:?}; a {what} attribute must be one of {dims:?}")));
        }
        Dimensions::Scalar => 1,
        Dimensions::Vec2 => 2,
        Dimensions::Vec3 => 3,
        Dimensions::Vec4 => 4,
        d => return Err(bad(format!("is {d:?}; a {what} attribute must be one of {dims:?}"))),
    };
    let size = match acc.data_type() {
        DataType::F32 => 4,
        DataType::U8 if normalized_ok && acc.normalized() => 1,
        DataType::U16 if normalized_ok && acc.normalized() => 2,
        other => {
            let allowed = if normalized_ok { "FLOAT or normalized UNSIGNED_BYTE/UNSIGNED_SHORT" } else { "FLOAT" };
            let norm = if acc.normalized() { "normalized " } else { "" };
            return Err(bad(format!("has {norm}component type {other:?}; a {what} attribute must be {allowed}")));
        }
    };
    Ok(layout(acc, buffers, n * size)?.components(n, size, acc.data_type()))
}
