"""glTF textures, UVs, vertex normals and colours, and alpha, converted for Mitsuba 3.

Used by evalcommon.mitsuba_scene_dict. The glTF 2.0 spec decides every convention here:
* images are decoded to 8-bit RGBA (Pillow); baseColor and emissive RGB are sRGB-encoded and
  decoded to linear with the sRGB EOTF here, then multiplied by their constant factor
  (baseColorFactor; emissiveFactor x emissiveStrength) and handed to Mitsuba as raw float
  `bitmap` data, so Mitsuba filters the product in linear light;
* UV (0, 0) is the image's top-left corner (row 0), as in Mitsuba's bitmap (verify.py checks it);
* samplers: wrapS/wrapT -> Mitsuba's `wrap_mode` (one mode for both axes: mixed modes are
  refused), magFilter NEAREST -> `nearest`, anything else -> `bilinear` (no mip-mapping on
  either side);
* KHR_texture_transform (offset, rotation, scale; matrix T * R * S, texCoord override) is baked
  into the UVs written to the mesh; all textures of one material must then share one UV set and
  transform (else NotImplementedError: Mitsuba meshes carry one UV set);
* COLOR_0 multiplies the base colour: without a base colour texture it becomes the mesh's
  `vertex_color` attribute (factor folded in), read by a `mesh_attribute` texture;
* alphaMode MASK: opacity = (factor alpha x texture alpha >= alphaCutoff) is thresholded here
  and given to Mitsuba's `mask` BSDF as a nearest-filtered bitmap. With a NEAREST sampler that is
  exact; with a bilinear one the interpolated alpha is thresholded on a grid 8x finer than the
  image. BLEND: opacity = alpha, unthresholded (the mask BSDF is then a stochastic cut-out, as
  hemifarm renders BLEND).
* normalTexture (tangent space, glTF: +X along TANGENT, +Y along cross(NORMAL, TANGENT) * TANGENT.w,
  which points toward decreasing v, the image's top): Mitsuba's `normalmap` BSDF around the
  diffuse one. Mitsuba builds its tangent frame per triangle from the UVs (s = dp/du made orthogonal
  to the shading normal n, t = n x s) and ignores TANGENT, so the converter checks that the file's
  TANGENTs are that frame (within TANGENT_TOL) and bakes the rest into the raw float map: the
  normalTexture scale into X and Y, and the green channel flipped where w = -1 (mirrored UVs; one
  w per mesh). Without TANGENT the glTF frame is the UVs' own: the same s, w from the UVs'
  handedness. The back face gets its own map (X and Y negated: Mitsuba's twosided mirrors the
  directions through the shading plane, so the back then sees -n', the bumps of a thin sheet).
"""
import io
import math

import numpy as np

WRAP = {10497: "repeat", 33071: "clamp", 33648: "mirror"}
NEAREST = 9728
ALPHA_SUPERSAMPLE = 8
TANGENT_TOL = math.radians(5.0)  # largest angle between a TANGENT and Mitsuba's UV tangent dp/du


def srgb_to_linear(c):
    """sRGB-encoded values in [0, 1] -> linear (the sRGB EOTF, as the glTF spec requires)."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def transform_matrix(ext):
    """KHR_texture_transform -> 2x3 affine matrix M with uv' = M @ (u, v, 1) (spec: T * R * S)."""
    ox, oy = ext.get("offset", [0.0, 0.0])
    r = ext.get("rotation", 0.0)
    sx, sy = ext.get("scale", [1.0, 1.0])
    c, s = math.cos(r), math.sin(r)
    t = np.array([[1, 0, ox], [0, 1, oy], [0, 0, 1]], float)
    rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], float)
    sc = np.diag([sx, sy, 1.0])
    return (t @ rot @ sc)[:2]


class Textures:
    """The images and texture references of one glTF file."""

    def __init__(self, g, buffers, base_dir):
        self.g, self.buffers, self.base_dir = g, buffers, base_dir
        self._images = {}

    def image(self, index):
        """Image `index` as uint8 RGBA (H, W, 4), row 0 at the top (UV v = 0)."""
        if index not in self._images:
            from PIL import Image
            im = self.g["images"][index]
            if "bufferView" in im:
                v = self.g["bufferViews"][im["bufferView"]]
                off = v.get("byteOffset", 0)
                data = bytes(self.buffers[v["buffer"]][off:off + v["byteLength"]])
            elif im["uri"].startswith("data:"):
                import base64
                data = base64.b64decode(im["uri"].split(",", 1)[1])
            else:
                import os
                data = open(os.path.join(self.base_dir, im["uri"]), "rb").read()
            self._images[index] = np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"), np.uint8)
        return self._images[index]

    def ref(self, info):
        """A textureInfo -> dict(texture, image, set, matrix, wrap, nearest)."""
        if info is None:
            return None
        tex = self.g["textures"][info["index"]]
        smp = self.g["samplers"][tex["sampler"]] if "sampler" in tex else {}
        ws, wt = WRAP[smp.get("wrapS", 10497)], WRAP[smp.get("wrapT", 10497)]
        if ws != wt:
            raise NotImplementedError("texture %d: wrapS %s != wrapT %s (Mitsuba's bitmap has one wrap mode)"
                                      % (info["index"], ws, wt))
        ext = info.get("extensions", {}).get("KHR_texture_transform", {})
        return {"texture": info["index"], "image": tex["source"], "set": ext.get("texCoord", info.get("texCoord", 0)),
                "matrix": transform_matrix(ext), "wrap": ws, "nearest": smp.get("magFilter") == NEAREST}


def sample(img, uv, wrap, nearest):
    """Reference glTF/OpenGL texture lookup (texel centres at half-integers, bilinear or nearest)
    of a float image (H, W, C) at uv (N, 2): what Mitsuba's bitmap must reproduce."""
    h, w = img.shape[:2]

    def wrapi(i, n):
        if wrap == "repeat":
            return np.mod(i, n)
        if wrap == "clamp":
            return np.clip(i, 0, n - 1)
        m = np.mod(i, 2 * n)
        return np.where(m < n, m, 2 * n - 1 - m)

    fx, fy = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    if nearest:
        return img[wrapi(np.floor(fy + 0.5).astype(int), h), wrapi(np.floor(fx + 0.5).astype(int), w)]
    x0, y0 = np.floor(fx).astype(int), np.floor(fy).astype(int)
    ax, ay = (fx - x0)[:, None], (fy - y0)[:, None]
    t = lambda x, y: img[wrapi(y, h), wrapi(x, w)]
    top = t(x0, y0) * (1 - ax) + t(x0 + 1, y0) * ax
    bot = t(x0, y0 + 1) * (1 - ax) + t(x0 + 1, y0 + 1) * ax
    return top * (1 - ay) + bot * ay


def bitmap(data, wrap, nearest):
    import mitsuba as mi
    return {"type": "bitmap", "data": mi.TensorXf(np.ascontiguousarray(data, np.float32)), "raw": True,
            "filter_type": "nearest" if nearest else "bilinear", "wrap_mode": wrap}


def opacity(tx, ref, alpha_factor, cutoff):
    """The mask BSDF's opacity texture (see the module doc), or a constant."""
    a = tx.image(ref["image"])[..., 3].astype(np.float64) / 255.0 * alpha_factor
    if cutoff is None:  # BLEND: opaque with probability alpha
        return bitmap(a[..., None], ref["wrap"], ref["nearest"])
    if not ref["nearest"]:
        h, w = a.shape
        k = ALPHA_SUPERSAMPLE
        ys, xs = (np.arange(h * k) + 0.5) / (h * k), (np.arange(w * k) + 0.5) / (w * k)
        uv = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
        a = sample(a[..., None], uv, ref["wrap"], False).reshape(h * k, w * k)
    return bitmap((a >= cutoff).astype(np.float32)[..., None], ref["wrap"], True)


def convert_material(tx, mat, attrs):
    """-> (uv (N, 2) or None, vertex colours (N, 3) or None, reflectance texture dict,
    emitted radiance texture dict or None, opacity texture dict or None (opaque) or False (invisible))."""
    pbr = mat.get("pbrMetallicRoughness", {})
    bcf = np.array(pbr.get("baseColorFactor", [1, 1, 1, 1]), float)
    em = np.array(mat.get("emissiveFactor", [0, 0, 0]), float)
    em *= mat.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    bc, et = tx.ref(pbr.get("baseColorTexture")), tx.ref(mat.get("emissiveTexture"))
    refs = [r for r in (bc, et, tx.ref(mat.get("normalTexture"))) if r is not None]
    uv = None
    if refs:
        if any(r["set"] != refs[0]["set"] or not np.allclose(r["matrix"], refs[0]["matrix"]) for r in refs):
            raise NotImplementedError("material %r: textures on different UV sets or transforms" % mat.get("name"))
        raw = attrs.get("TEXCOORD_%d" % refs[0]["set"])
        raw = np.zeros((attrs["count"], 2)) if raw is None else raw  # glTF: a missing set reads as (0, 0)
        uv = raw @ refs[0]["matrix"][:, :2].T + refs[0]["matrix"][:, 2]
    color = attrs.get("COLOR_0")
    vcol = None
    if bc is not None:
        lin = srgb_to_linear(tx.image(bc["image"])[..., :3] / 255.0) * bcf[:3]
        if color is not None:
            if not np.allclose(color[:, :3], color[0, :3]):
                raise NotImplementedError("material %r: COLOR_0 together with a baseColorTexture" % mat.get("name"))
            lin = lin * color[0, :3]
        refl = bitmap(lin, bc["wrap"], bc["nearest"])
    elif color is not None:
        vcol = color[:, :3] * bcf[:3]
        refl = {"type": "mesh_attribute", "name": "vertex_color"}
    else:
        refl = {"type": "rgb", "value": bcf[:3].tolist()}
    if et is not None:
        rad = bitmap(srgb_to_linear(tx.image(et["image"])[..., :3] / 255.0) * em, et["wrap"], et["nearest"])
    else:
        rad = {"type": "rgb", "value": em.tolist()} if em.max() > 0 else None
    mode = mat.get("alphaMode", "OPAQUE")
    op = None
    if mode in ("MASK", "BLEND"):
        cutoff = mat.get("alphaCutoff", 0.5) if mode == "MASK" else None
        af = bcf[3]
        if color is not None and color.shape[1] == 4:
            if not np.allclose(color[:, 3], color[0, 3]):
                raise NotImplementedError("material %r: varying COLOR_0 alpha with alphaMode" % mat.get("name"))
            af *= color[0, 3]
        if bc is not None:
            op = opacity(tx, bc, af, cutoff)
        elif cutoff is None:
            op = float(af) if af < 1 else None
        else:
            op = None if af >= cutoff else False
    return uv, vcol, refl, rad, op


def uv_frames(pos, idx, uv):
    """Per triangle: (dp/du, dp/dv, geometric normal of the counter-clockwise winding)."""
    p0, p1, p2 = pos[idx[:, 0]], pos[idx[:, 1]], pos[idx[:, 2]]
    t0, t1, t2 = uv[idx[:, 0]], uv[idx[:, 1]], uv[idx[:, 2]]
    e1, e2, d1, d2 = p1 - p0, p2 - p0, t1 - t0, t2 - t0
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    if np.any(np.abs(det) < 1e-12):
        raise NotImplementedError("normal map on triangles with degenerate UVs")
    dpdu = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / det[:, None]
    dpdv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) / det[:, None]
    return dpdu, dpdv, np.cross(e1, e2)


def convert_normal_map(tx, mat, pos, idx, at, uv):
    """-> None, or (front, back) raw bitmaps for Mitsuba's normalmap BSDF (see the module doc)."""
    info = mat.get("normalTexture")
    if info is None:
        return None
    name = mat.get("name")
    ref = tx.ref(info)
    dpdu, dpdv, ng = uv_frames(pos, idx, uv)
    # The shading normal at each corner (NORMAL, else the face's): Mitsuba's s is dp/du minus
    # its component along it, and so is glTF's tangent once made orthogonal to the normal.
    nrm = at.get("NORMAL")
    corners = nrm[idx] if nrm is not None else np.repeat((ng / np.linalg.norm(ng, axis=1, keepdims=True))[:, None], 3, 1)
    s = dpdu[:, None, :] - corners * np.sum(corners * dpdu[:, None, :], -1, keepdims=True)
    s /= np.linalg.norm(s, axis=-1, keepdims=True)
    # glTF's bitangent points up the image (decreasing v): its sign from the UVs' handedness.
    w_uv = np.where(np.sum(np.cross(corners, s) * -dpdv[:, None, :], -1) < 0, -1.0, 1.0)
    tan = at.get("TANGENT")
    if tan is not None:
        t = tan[idx][..., :3]
        t = t - corners * np.sum(corners * t, -1, keepdims=True)
        t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-30)
        worst = float(np.degrees(np.arccos(np.clip(np.sum(t * s, -1), -1, 1)).max()))
        if worst > math.degrees(TANGENT_TOL):
            raise NotImplementedError("material %r: a TANGENT is %.1f deg from the UVs' dp/du (Mitsuba's tangent)"
                                      % (name, worst))
        w = tan[idx][..., 3]
        if np.any(w != w_uv):
            raise NotImplementedError("material %r: TANGENT.w disagrees with the UVs' handedness" % name)
    if np.any(w_uv != w_uv.flat[0]):
        raise NotImplementedError("material %r: mirrored and unmirrored UVs in one normal-mapped mesh" % name)
    n = tx.image(ref["image"])[..., :3].astype(np.float64) / 255.0 * 2 - 1
    n[..., :2] *= info.get("scale", 1.0)
    if w_uv.flat[0] < 0:
        n[..., 1] = -n[..., 1]
    back = n * np.array([-1.0, -1.0, 1.0])
    return (bitmap((n + 1) / 2, ref["wrap"], ref["nearest"]), bitmap((back + 1) / 2, ref["wrap"], ref["nearest"]))
