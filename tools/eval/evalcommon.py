"""Shared helpers: glTF loading, glTF -> Mitsuba 3 conversion, EXR I/O, image metrics."""
import base64
import json
import math
import os
import struct
import tempfile

import numpy as np

import gltf_textures as gt

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))  # repo root (this file is tools/eval/evalcommon.py)
SCENE_DIR = os.environ.get("EVAL_SCENE_DIR", os.path.join(ROOT, "tests", "scenes"))
REF_DIR = os.environ.get("EVAL_REF_DIR", os.path.join(ROOT, "tests", "ref"))
LUMENS_PER_WATT = 683.0  # KHR_lights_punctual intensity is in candela (lm/sr); radiometric W/sr = cd / 683
MAX_DEPTH = 64  # Mitsuba counts the emitter hit as a vertex: 64 ~ 63 bounces; RR from depth 5 (unbiased)

# Dr.Jit's LLVM backend needs a newer libLLVM than Debian 12's default llvm-14/15 (those crash with
# "Cannot select ... fminimum"); `apt-get install libllvm19` and point Dr.Jit at it.
for _p in ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", "/usr/lib/llvm-19/lib/libLLVM.so.1"):
    if os.path.exists(_p) and "DRJIT_LIBLLVM_PATH" not in os.environ:
        os.environ["DRJIT_LIBLLVM_PATH"] = _p
        break


def scene_path(name):
    """'room' -> tests/scenes/room.gltf; a name found only as tests/scenes/blender/<name>.glb (Blender-exported held-out
    scenes) resolves there; a path ending in .gltf/.glb is used as is."""
    if name.endswith((".gltf", ".glb")):
        return name
    p = os.path.join(SCENE_DIR, name + ".gltf")
    alt = os.path.join(SCENE_DIR, "blender", name + ".glb")
    return alt if not os.path.exists(p) and os.path.exists(alt) else p


def scene_key(name):
    """Name used for tests/ref/<key>.exr and tests/ref/meta.json: the file's stem when a path is given."""
    return os.path.splitext(os.path.basename(name))[0] if name.endswith((".gltf", ".glb")) else name


# ------------------------------------------------------------------------------------------ glTF

_CT = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_NC = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _quat_mat(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _node_matrix(n):
    if "matrix" in n:
        return np.array(n["matrix"], float).reshape(4, 4).T
    m = np.eye(4)
    s = np.array(n.get("scale", [1, 1, 1]), float)
    m[:3, :3] = _quat_mat(n.get("rotation", [0, 0, 0, 1])) * s[None, :]
    m[:3, 3] = n.get("translation", [0, 0, 0])
    return m


def load_gltf(path):
    """Returns dict: meshes=[(positions (N,3) world, tri indices (M,3), material dict, name)], attrs=[per mesh:
    dict count, NORMAL (world, unit), TANGENT (world xyz unit, w = handedness), TEXCOORD_0/1, COLOR_0 as float
    arrays when present], gltf/buffers/dir,
    camera=(4x4 world matrix, yfov, aspect), lights=[(light dict, 4x4)], extras=scene extras."""
    if path.endswith(".glb"):
        data = open(path, "rb").read()
        jl = struct.unpack_from("<I", data, 12)[0]
        g = json.loads(data[20:20 + jl])
        binchunk = data[20 + jl + 8:]
        buffers = [binchunk]
    else:
        g = json.load(open(path))
        buffers = []
        for b in g["buffers"]:
            uri = b["uri"]
            if uri.startswith("data:"):
                buffers.append(base64.b64decode(uri.split(",", 1)[1]))
            else:
                buffers.append(open(os.path.join(os.path.dirname(path), uri), "rb").read())

    def acc(i):
        a = g["accessors"][i]
        v = g["bufferViews"][a["bufferView"]]
        dt = np.dtype(_CT[a["componentType"]])
        nc = _NC[a["type"]]
        off = v.get("byteOffset", 0) + a.get("byteOffset", 0)
        stride = v.get("byteStride", 0) or dt.itemsize * nc
        raw = np.frombuffer(buffers[v["buffer"]], np.uint8, count=stride * (a["count"] - 1) + dt.itemsize * nc,
                            offset=off)
        out = np.lib.stride_tricks.as_strided(raw, (a["count"], dt.itemsize * nc), (stride, 1))
        return np.ascontiguousarray(out).view(dt).reshape(a["count"], nc)

    def acc_float(i):
        """A float attribute; normalized integer accessors (UVs, colours) are mapped to [0, 1]."""
        a = g["accessors"][i]
        x = acc(i)
        if a["componentType"] == 5126:
            return x.astype(np.float64)
        if not a.get("normalized", False):
            raise NotImplementedError("accessor %d: unnormalized integer attribute" % i)
        return x.astype(np.float64) / float(np.iinfo(x.dtype).max)

    lights_def = g.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])
    out = {"meshes": [], "attrs": [], "camera": None, "lights": [], "materials": g.get("materials", []),
           "gltf": g, "buffers": buffers, "dir": os.path.dirname(path)}
    sc = g["scenes"][g.get("scene", 0)]
    out["extras"] = sc.get("extras", {})

    def visit(ni, parent):
        n = g["nodes"][ni]
        m = parent @ _node_matrix(n)
        if "mesh" in n:
            for p in g["meshes"][n["mesh"]]["primitives"]:
                if p.get("mode", 4) != 4:
                    continue
                pos = acc(p["attributes"]["POSITION"]).astype(np.float64)
                pos = pos @ m[:3, :3].T + m[:3, 3]
                idx = acc(p["indices"]).reshape(-1, 3).astype(np.int64) if "indices" in p else \
                    np.arange(len(pos)).reshape(-1, 3)
                if np.linalg.det(m[:3, :3]) < 0:
                    idx = idx[:, ::-1]
                mat = g["materials"][p["material"]] if "material" in p else {}
                out["meshes"].append((pos, idx, mat, g["meshes"][n["mesh"]].get("name", "mesh")))
                # Vertex attributes for textures and smooth shading (world-space normals).
                at = {"count": len(pos)}
                for k in ("NORMAL", "TANGENT", "TEXCOORD_0", "TEXCOORD_1", "COLOR_0"):
                    if k in p["attributes"]:
                        at[k] = acc_float(p["attributes"][k])
                if "NORMAL" in at:
                    nw = at["NORMAL"] @ np.linalg.inv(m[:3, :3])  # inverse transpose, applied to rows
                    at["NORMAL"] = nw / np.maximum(np.linalg.norm(nw, axis=1, keepdims=True), 1e-30)
                if "TANGENT" in at:  # a direction on the surface; a mirroring transform flips the handedness w
                    tw = at["TANGENT"][:, :3] @ m[:3, :3].T
                    tw /= np.maximum(np.linalg.norm(tw, axis=1, keepdims=True), 1e-30)
                    w = np.where(at["TANGENT"][:, 3] < 0, -1.0, 1.0) * np.sign(np.linalg.det(m[:3, :3]))
                    at["TANGENT"] = np.concatenate([tw, w[:, None]], 1)
                out["attrs"].append(at)
        if "camera" in n and out["camera"] is None:
            c = g["cameras"][n["camera"]]["perspective"]
            out["camera"] = (m, c["yfov"], c.get("aspectRatio", 1.0))
        le = n.get("extensions", {}).get("KHR_lights_punctual")
        if le is not None:
            out["lights"].append((lights_def[le["light"]], m))
        for ch in n.get("children", []):
            visit(ch, m)

    for ni in sc["nodes"]:
        visit(ni, np.eye(4))
    return out


def material_params(mat):
    """(kind, albedo rgb, emitted radiance rgb) with kind in {'diffuse','mirror'}."""
    pbr = mat.get("pbrMetallicRoughness", {})
    bc = list(pbr.get("baseColorFactor", [1, 1, 1, 1]))[:3]
    em = np.array(mat.get("emissiveFactor", [0, 0, 0]), float)
    em *= mat.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    mirror = pbr.get("metallicFactor", 1.0) == 1.0 and pbr.get("roughnessFactor", 1.0) == 0.0
    return ("mirror" if mirror else "diffuse"), bc, em.tolist()


# ------------------------------------------------------------------------------------------ Mitsuba


def set_variant(prefer=("llvm_ad_rgb", "scalar_rgb")):
    import mitsuba as mi
    import subprocess
    import sys
    for v in prefer:
        if v.startswith("llvm"):  # smoke test in a child: an old libLLVM aborts the whole process at codegen
            code = "import mitsuba as mi; mi.set_variant('%s'); mi.render(mi.load_dict(mi.cornell_box()), spp=1)" % v
            if subprocess.run([sys.executable, "-c", code], capture_output=True).returncode != 0:
                continue
        try:
            mi.set_variant(v)
            return v
        except Exception:
            continue
    raise RuntimeError("no usable mitsuba variant")


def _write_ply(path, pos, idx, normals=None, uv=None, colors=None):
    """Binary PLY; optional per-vertex float normals (nx ny nz), UVs (u v, glTF orientation: Mitsuba's
    PLY loader keeps v as written) and linear colours (r g b -> Mitsuba's `vertex_color` attribute)."""
    cols = [("x", pos[:, 0]), ("y", pos[:, 1]), ("z", pos[:, 2])]
    for names, arr in ((("nx", "ny", "nz"), normals), (("u", "v"), uv), (("r", "g", "b"), colors)):
        if arr is not None:
            cols += [(k, arr[:, j]) for j, k in enumerate(names)]
    vt = np.empty(len(pos), dtype=[(k, "<f4") for k, _ in cols])
    for k, a in cols:
        vt[k] = a
    with open(path, "wb") as f:
        f.write(("ply\nformat binary_little_endian 1.0\nelement vertex %d\n%selement face %d\n"
                 "property list uchar int vertex_indices\nend_header\n"
                 % (len(pos), "".join("property float %s\n" % k for k, _ in cols), len(idx))).encode())
        f.write(vt.tobytes())
        faces = np.empty(len(idx), dtype=[("n", "u1"), ("i", "<i4", 3)])
        faces["n"] = 3
        faces["i"] = idx
        f.write(faces.tobytes())


def mitsuba_scene_dict(path, res=None, spp=64, max_depth=MAX_DEPTH, tmpdir=None):
    """Build a Mitsuba scene dict from a glTF file (see README for the conventions)."""
    import mitsuba as mi
    s = load_gltf(path)
    if res is None:
        res = tuple(s["extras"].get("resolution", (256, 256)))
    tmpdir = tmpdir or tempfile.mkdtemp(prefix="gltf2mi_")
    d = {"type": "scene",
         "integrator": {"type": "path", "max_depth": max_depth, "rr_depth": 5, "hide_emitters": False}}
    cm, yfov, _ = s["camera"]
    eye, fwd, up = cm[:3, 3], -cm[:3, 2], cm[:3, 1]
    d["sensor"] = {
        "type": "perspective", "fov_axis": "y", "fov": math.degrees(yfov),
        "near_clip": 1e-3, "far_clip": 1e4,
        "to_world": mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=(eye + fwd).tolist(),
                                                    up=up.tolist()),
        "sampler": {"type": "independent", "sample_count": spp},
        "film": {"type": "hdrfilm", "width": int(res[0]), "height": int(res[1]), "pixel_format": "rgb",
                 "component_format": "float32", "rfilter": {"type": "box"}, "sample_border": False},
    }
    tx = gt.Textures(s["gltf"], s["buffers"], s["dir"])
    for i, ((pos, idx, mat, name), at) in enumerate(zip(s["meshes"], s["attrs"])):
        kind, _, _ = material_params(mat)
        uv, vcol, refl, rad, op = gt.convert_material(tx, mat, at)
        if op is False:  # fully cut out (alpha below the cutoff everywhere)
            continue
        nmap = gt.convert_normal_map(tx, mat, pos, idx, at, uv)
        ply = os.path.join(tmpdir, "m%03d.ply" % i)
        _write_ply(ply, pos, idx, at.get("NORMAL"), uv, vcol)
        if kind == "mirror":
            bsdf = {"type": "conductor", "material": "none", "specular_reflectance": refl}
        else:
            bsdf = {"type": "diffuse", "reflectance": refl}
        if nmap is not None:  # front and back: the same bumps seen from either side (gltf_textures.py)
            # No shadowing term: Mitsuba's default multiplies light from directions grazing the geometric
            # surface by Chiang et al.'s (2019) bump-terminator factor, which glTF does not have.
            bsdf = {"type": "twosided", **{k: {"type": "normalmap", "normalmap": m, "use_shadowing_function": False,
                                               "bsdf": dict(bsdf)} for k, m in zip(("bsdf_front", "bsdf_back"), nmap)}}
        else:
            bsdf = {"type": "twosided", "bsdf": bsdf}
        if op is not None:
            bsdf = {"type": "mask", "opacity": op, "bsdf": bsdf}
        sh = {"type": "ply", "filename": ply, "face_normals": "NORMAL" not in at, "bsdf": bsdf}
        if rad is not None:
            sh["emitter"] = {"type": "area", "radiance": rad}  # front face only
        d["shape_%03d_%s" % (i, name)] = sh
    for i, (l, m) in enumerate(s["lights"]):
        I = (np.array(l.get("color", [1, 1, 1]), float) * l.get("intensity", 1.0) / LUMENS_PER_WATT).tolist()
        p = m[:3, 3]
        if l["type"] == "point":
            d["light_%d" % i] = {"type": "point", "position": p.tolist(), "intensity": {"type": "rgb", "value": I}}
        elif l["type"] == "spot":
            sp = l.get("spot", {})
            outer = sp.get("outerConeAngle", math.pi / 4)
            inner = min(sp.get("innerConeAngle", 0.0), outer - 1e-4)
            dirn = -m[:3, 2] / np.linalg.norm(m[:3, 2])
            upv = m[:3, 1] / np.linalg.norm(m[:3, 1])
            d["light_%d" % i] = {
                "type": "spot", "intensity": {"type": "rgb", "value": I},
                "cutoff_angle": math.degrees(outer), "beam_width": math.degrees(inner),
                "to_world": mi.ScalarTransform4f().look_at(origin=p.tolist(), target=(p + dirn).tolist(),
                                                            up=upv.tolist())}
        else:
            raise NotImplementedError("light type %s" % l["type"])
    bg = s["extras"].get("background_radiance", [0, 0, 0])
    if max(bg) > 0:
        d["env"] = {"type": "constant", "radiance": {"type": "rgb", "value": bg}}
    return d


def load_mitsuba_scene(name, res=None, spp=64, max_depth=MAX_DEPTH):
    import mitsuba as mi
    with tempfile.TemporaryDirectory(prefix="gltf2mi_") as td:
        return mi.load_dict(mitsuba_scene_dict(scene_path(name), res, spp, max_depth, td))


def render(scene, spp, seed):
    import mitsuba as mi
    return np.array(mi.render(scene, spp=spp, seed=seed), dtype=np.float64)[..., :3]


# ------------------------------------------------------------------------------------------ EXR


def write_exr(path, img, half=False):
    import OpenEXR
    img = np.ascontiguousarray(img[..., :3], dtype=np.float16 if half else np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": img}) as f:
        f.write(path)


def read_exr(path):
    import OpenEXR
    with OpenEXR.File(path) as f:
        ch = f.channels()
        if "RGB" in ch:
            img = ch["RGB"].pixels
        elif "RGBA" in ch:
            img = ch["RGBA"].pixels[..., :3]
        else:
            keys = {k.split(".")[-1]: k for k in ch}
            img = np.stack([ch[keys[c]].pixels for c in "RGB"], -1)
    return np.asarray(img, dtype=np.float64)


# ------------------------------------------------------------------------------------------ metrics


def luminance(img):
    return img[..., 0] * 0.2126 + img[..., 1] * 0.7152 + img[..., 2] * 0.0722


def box_downsample(img, shape):
    fy, fx = img.shape[0] // shape[0], img.shape[1] // shape[1]
    if (fy * shape[0], fx * shape[1]) != img.shape[:2] or fy != fx:
        raise ValueError("candidate %s is not an integer multiple of reference %s" % (img.shape[:2], shape[:2]))
    return img.reshape(shape[0], fy, shape[1], fx, 3).mean(axis=(1, 3))


def rmse(x, ref):
    return float(np.sqrt(np.mean((x - ref) ** 2)))


def relmse(x, ref):
    return float(np.mean((x - ref) ** 2 / (ref ** 2 + 0.01)))


def tonemap(img, ref):
    """Fixed per-reference tone map: exposure k = 0.18/mean_lum(ref), Reinhard x/(1+x), sRGB OETF."""
    k = 0.18 / max(float(luminance(ref).mean()), 1e-12)
    x = np.maximum(img * k, 0)
    x = x / (1 + x)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055).clip(0, 1).astype(np.float32)


def flip_ldr(x, ref):
    import flip_evaluator as flip
    _, mean_err, _ = flip.evaluate(tonemap(ref, ref), tonemap(x, ref), "LDR")
    return float(mean_err)


def flip_hdr(x, ref):
    import flip_evaluator as flip
    _, mean_err, _ = flip.evaluate(np.ascontiguousarray(ref, np.float32), np.ascontiguousarray(x, np.float32), "HDR")
    return float(mean_err)


def metrics(x, ref, with_flip=True):
    m = {"rmse": rmse(x, ref), "relmse": relmse(x, ref),
         "mean_lum_ratio": float(luminance(x).mean() / max(luminance(ref).mean(), 1e-30))}
    if with_flip:
        m["flip_ldr"] = flip_ldr(x, ref)
        m["flip_hdr"] = flip_hdr(x, ref)
    return m
