"""Time Blender Cycles (pip `bpy`) on a glTF scene at several spp, plain and + OIDN, for `hemifarm bench`.

Usage: python peer_cycles.py SCENE.gltf --spp 1,4,16,64 --out DIR [--seed S] [--res N] [--threads T]
                             [--variants plain,oidn] [--repeats R] [--score]

The scene is built in Blender from our own glTF reading (evalcommon.load_gltf), by the conventions of
tools/eval/README.md, not by Blender's glTF importer (which would make Principled BSDFs with a specular
layer, emission on both faces, and its own light units):
* Lambertian: Diffuse BSDF (roughness 0 = Lambert) with baseColorFactor; mirror (metallic 1, roughness 0):
  Glossy BSDF, roughness 0, the colour as its reflectance, no Fresnel; both sides reflect (Cycles shades
  the side the ray arrives from).
* Emission (emissiveFactor x emissiveStrength, radiance): front face only, by mixing on the Geometry node's
  Backfacing output, and the material's emission sampling set to the front face so light sampling agrees.
* KHR_lights_punctual: radiant intensity I = colour x candela / 683 W/sr; a Blender point or spot lamp
  of power P emits P / 4pi W/sr (spot: the power of the whole sphere, masked by the cone), so P = 4pi I;
  radius 0; spot: cone angle 2 x outerConeAngle, blend 0 (hard edge).
* Camera: the first camera node's world transform (glTF and Blender cameras both look down local -Z, +Y
  up, so the scene stays in glTF axes), vertical field of view yfov, 256x256 (extras.resolution).
* Black world (or extras.background_radiance), box pixel filter 1 px wide, 64 bounces of every kind, no
  clamping, no glossy blur, caustics on, no adaptive sampling; light tree and MIS as Cycles' defaults.
+ OIDN: Cycles' own denoiser (OpenImageDenoise, CPU, albedo + normal passes, "accurate" prefilter).

Timing: the scene is built once (load_s) and rendered once untimed at 1 spp (warmup_s: BVH, kernels;
persistent data keeps them for the timed renders); each timed render is `bpy.ops.render.render`, the best of
--repeats with the same seed (the same image). Render threads are fixed (--threads, default 2).
Each image is written to DIR/<scene>_cycles_<variant>_<spp>spp.exr and one CSV row per (variant, spp) is
printed on stdout, in peer_mitsuba.py's format:
renderer,variant,scene,width,height,spp,seconds,load_s,warmup_s,exr
`--score` instead scores each image against tests/ref/<scene>.exr here and adds
rmse,relmse,relmse_8x8,mean_lum_ratio (FLIP is left to the bench: flip-evaluator is not in the bpy venv).
"""
import argparse
import math
import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evalcommon as ec  # noqa: E402

VARIANTS = {"plain": "cycles", "oidn": "cycles + oidn"}


def _rgb_strength(v):
    """(colour with max 1, strength): Blender colour sockets are meant for [0, 1]."""
    v = [float(x) for x in v]
    m = max(v)
    return ((1.0, 1.0, 1.0) if m <= 0 else tuple(x / m for x in v)), max(m, 0.0)


def _material(bpy, mat, name):
    kind, albedo, emission = ec.material_params(mat)
    pbr = mat.get("pbrMetallicRoughness", {})
    for key in ("baseColorTexture", "metallicRoughnessTexture"):
        if key in pbr:
            raise NotImplementedError("material %s: %s is not converted for Cycles" % (name, key))
    for key in ("emissiveTexture", "normalTexture"):
        if key in mat:
            raise NotImplementedError("material %s: %s is not converted for Cycles" % (name, key))
    if mat.get("alphaMode", "OPAQUE") != "OPAQUE":
        raise NotImplementedError("material %s: alphaMode %s is not converted for Cycles" % (name, mat["alphaMode"]))
    m = bpy.data.materials.new(name)
    with warnings.catch_warnings():  # deprecated in Blender 5 (always on), still needed before it
        warnings.simplefilter("ignore", DeprecationWarning)
        m.use_nodes = True
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.target = "CYCLES"
    if kind == "mirror":
        bsdf = nt.nodes.new("ShaderNodeBsdfGlossy")
        bsdf.distribution = "GGX"
        bsdf.inputs["Roughness"].default_value = 0.0
    else:
        bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
        bsdf.inputs["Roughness"].default_value = 0.0
    bsdf.inputs["Color"].default_value = (*albedo, 1.0)
    surface = bsdf.outputs[0]
    if max(emission) > 0:
        col, strength = _rgb_strength(emission)
        em = nt.nodes.new("ShaderNodeEmission")
        em.inputs["Color"].default_value = (*col, 1.0)
        em.inputs["Strength"].default_value = strength
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(em.outputs[0], add.inputs[0])
        nt.links.new(bsdf.outputs[0], add.inputs[1])
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        mix = nt.nodes.new("ShaderNodeMixShader")
        # Fac 0 (front face) = emission + BSDF, fac 1 (back face) = the BSDF alone.
        nt.links.new(geo.outputs["Backfacing"], mix.inputs["Fac"])
        nt.links.new(add.outputs[0], mix.inputs[1])
        nt.links.new(bsdf.outputs[0], mix.inputs[2])
        surface = mix.outputs[0]
        m.cycles.emission_sampling = "FRONT"
    else:
        m.cycles.emission_sampling = "NONE"
    nt.links.new(surface, out.inputs["Surface"])
    return m


def build_scene(path, res=None, threads=2):
    """Replaces Blender's scene with the glTF file's, by our conventions; returns (width, height)."""
    import bpy
    import mathutils
    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = ec.load_gltf(path)
    sc = bpy.context.scene
    mats = {}
    for i, (pos, idx, mat, name) in enumerate(s["meshes"]):
        key = id(mat)
        if key not in mats:
            mats[key] = _material(bpy, mat, mat.get("name", "material_%d" % len(mats)))
        me = bpy.data.meshes.new("%s_%d" % (name, i))
        me.from_pydata([tuple(p) for p in pos.tolist()], [], [tuple(t) for t in idx.tolist()])
        me.materials.append(mats[key])
        me.update()
        sc.collection.objects.link(bpy.data.objects.new(me.name, me))  # positions are world space
    cm, yfov, _ = s["camera"]
    cam = bpy.data.cameras.new("camera")
    cam.sensor_fit = "VERTICAL"
    cam.lens_unit = "FOV"
    cam.angle_y = yfov
    cam.clip_start, cam.clip_end = 1e-3, 1e4
    co = bpy.data.objects.new("camera", cam)
    co.matrix_world = mathutils.Matrix(cm.tolist())
    sc.collection.objects.link(co)
    sc.camera = co
    for i, (l, m) in enumerate(s["lights"]):
        radiant = np.array(l.get("color", [1, 1, 1]), float) * l.get("intensity", 1.0) / ec.LUMENS_PER_WATT
        col, intensity = _rgb_strength(radiant)
        if l["type"] not in ("point", "spot"):
            raise NotImplementedError("light type %s" % l["type"])
        ld = bpy.data.lights.new("light_%d" % i, type=l["type"].upper())
        ld.color = col
        ld.energy = 4 * math.pi * intensity
        ld.shadow_soft_size = 0.0
        if hasattr(ld, "use_soft_falloff"):
            ld.use_soft_falloff = False
        if l["type"] == "spot":
            ld.spot_size = 2 * l.get("spot", {}).get("outerConeAngle", math.pi / 4)
            ld.spot_blend = 0.0
        lo = bpy.data.objects.new(ld.name, ld)
        lo.matrix_world = mathutils.Matrix(m.tolist())
        sc.collection.objects.link(lo)
    # Blender 5's worlds always use their node tree (a new one is a grey 0.05 Background, which lights
    # every open scene), so the background radiance is set on the node, not on World.color.
    bg = [float(x) for x in s["extras"].get("background_radiance", [0, 0, 0])]
    world = bpy.data.worlds.new("background")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        world.use_nodes = True
    nt = world.node_tree
    nt.nodes.clear()
    back = nt.nodes.new("ShaderNodeBackground")
    col, strength = _rgb_strength(bg)
    back.inputs["Color"].default_value = (*col, 1.0)
    back.inputs["Strength"].default_value = strength
    nt.links.new(back.outputs[0], nt.nodes.new("ShaderNodeOutputWorld").inputs["Surface"])
    if strength == 0:
        world.cycles.sampling_method = "NONE"  # nothing to sample: no light-sampling work on a black world
    world.color = tuple(bg)
    sc.world = world
    w, h = (res, res) if res else tuple(s["extras"].get("resolution", (256, 256)))
    r = sc.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = int(w), int(h), 100
    r.film_transparent = False
    r.threads_mode = "FIXED"
    r.threads = threads
    r.use_persistent_data = True
    c = sc.cycles
    c.device = "CPU"
    c.use_adaptive_sampling = False
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    for attr in ("max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces", "transparent_max_bounces"):
        setattr(c, attr, 64)
    c.volume_bounces = 0
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    c.caustics_reflective = True
    c.caustics_refractive = True
    c.use_animated_seed = False
    c.denoiser = "OPENIMAGEDENOISE"
    c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
    c.denoising_prefilter = "ACCURATE"
    if hasattr(c, "denoising_use_gpu"):
        c.denoising_use_gpu = False
    vs = sc.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    im = r.image_settings
    im.file_format = "OPEN_EXR"
    im.color_depth = "32"
    im.exr_codec = "ZIP"
    return int(w), int(h)


def render(spp, seed, denoise, out=None):
    """Renders the current scene; returns the seconds of the render call and, when `out` is given,
    writes the image there (linear float EXR, untimed)."""
    import bpy
    sc = bpy.context.scene
    sc.cycles.samples = spp
    sc.cycles.seed = seed
    sc.cycles.use_denoising = denoise
    t = time.perf_counter()
    bpy.ops.render.render()
    dt = time.perf_counter() - t
    if out:
        bpy.data.images["Render Result"].save_render(out)
    return dt


def score(img, ref):
    """rmse, relMSE, 8x8 relMSE and mean-luminance ratio (evalcommon's definitions, no FLIP)."""
    m = ec.metrics(img, ref, with_flip=False)
    k = (ref.shape[0] // 8, ref.shape[1] // 8)
    m["relmse_8x8"] = ec.relmse(ec.box_downsample(img, k), ec.box_downsample(ref, k))
    return m


def csv_stdout():
    """The real stdout for the CSV; Blender's own messages (Cycles prints progress on fd 1) go to stderr."""
    sys.stdout.flush()
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--spp", default="1,4,16,64")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--res", type=int, default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variants", default="plain,oidn")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--score", action="store_true", help="score against tests/ref/<scene>.exr")
    a = ap.parse_args()
    out = csv_stdout()
    import bpy
    variants = a.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            sys.exit("--variants: unknown variant %r (plain, oidn)" % v)
    os.makedirs(a.out, exist_ok=True)
    name = ec.scene_key(a.scene)
    t = time.perf_counter()
    w, h = build_scene(ec.scene_path(a.scene), a.res, a.threads)
    load_s = time.perf_counter() - t
    warm = render(1, a.seed + 1000, "oidn" in variants)
    ref = ec.read_exr(os.path.join(ec.REF_DIR, name + ".exr")) if a.score else None
    label = "blender %s cycles CPU %d threads" % (bpy.app.version_string, a.threads)
    print("renderer,variant,scene,width,height,spp,seconds,load_s,warmup_s," +
          ("rmse,relmse,relmse_8x8,mean_lum_ratio" if a.score else "exr"), file=out, flush=True)
    for v in variants:
        for i, spp in enumerate(int(s) for s in a.spp.split(",")):
            path = os.path.abspath(os.path.join(a.out, "%s_cycles_%s_%dspp.exr" % (name, v, spp)))
            dt = min(render(spp, a.seed + i, v == "oidn", path if r == 0 else None) for r in range(max(a.repeats, 1)))
            row = "%s,%s,%s,%d,%d,%d,%.4f,%.3f,%.3f," % (VARIANTS[v], label, name, w, h, spp, dt, load_s, warm)
            if ref is not None:
                img = ec.read_exr(path)
                if img.shape != ref.shape:
                    ref_s = ec.box_downsample(ref, img.shape[:2])
                else:
                    ref_s = ref
                m = score(img, ref_s)
                row += ",".join(repr(m[k]) for k in ("rmse", "relmse", "relmse_8x8", "mean_lum_ratio"))
            else:
                row += path
            print(row, file=out, flush=True)


if __name__ == "__main__":
    main()
