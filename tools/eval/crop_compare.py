"""A crop of the hemicache beside Mitsuba 3 at equal time, and the reference, as one PNG.

Usage:
    python tools/eval/crop_compare.py SCENE --out docs/img/crop_SCENE.png \
        [--hemifarm target/release/hemifarm] [--crop X,Y,W] [--zoom 3] [-- HEMIFARM RENDER FLAGS...]

Renders SCENE (a name in tests/scenes) with `hemifarm render --method hemicache` plus the flags
after `--`, best of two wall times (the process's own render time, from `--stats`), then Mitsuba's
path tracer (the references' conversion, evalcommon) at doubling spp until one render takes at
least as long, and keeps the Mitsuba image whose time is closest to the hemicache's. The three
images are tone-mapped with the reference's exposure (evalcommon.tonemap), cropped to the square
X,Y,W (reference pixels), enlarged by --zoom with nearest neighbours and written side by side:
reference | hemicache | Mitsuba. Prints one JSON line: times, spp, and relMSE at full
resolution and after an 8x8 box downsample for both, against tests/ref/SCENE.exr.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evalcommon as ec  # noqa: E402


def relmse_8x8(img, ref):
    h, w = ref.shape[:2]
    shape = (h // 8, w // 8)
    return ec.relmse(ec.box_downsample(img[: shape[0] * 8, : shape[1] * 8], shape), ec.box_downsample(ref[: shape[0] * 8, : shape[1] * 8], shape))


def render_hemicache(binary, scene, flags, tmp):
    best, img = float("inf"), None
    for i in range(2):
        exr, stats = os.path.join(tmp, "hemi.exr"), os.path.join(tmp, "hemi_%d.json" % i)
        cmd = [binary, "render", ec.scene_path(scene), "-o", exr, "--method", "hemicache", "--stats", stats, "--quiet"] + flags
        subprocess.run(cmd, check=True)
        with open(stats) as f:
            best = min(best, float(json.load(f)["seconds"]))
        img = ec.read_exr(exr)
    return img, best


def render_mitsuba_equal_time(scene, seconds, res):
    import mitsuba as mi
    ec.set_variant()
    with tempfile.TemporaryDirectory(prefix="gltf2mi_") as td:
        m = mi.load_dict(ec.mitsuba_scene_dict(ec.scene_path(scene), res, tmpdir=td))
        tried = []
        spp = 1
        while True:
            ec.render(m, spp, 5000 + spp)  # compiles the kernels for this spp, untimed
            dt = float("inf")
            for _ in range(2):
                t = time.perf_counter()
                img = ec.render(m, spp, 1000 + spp)
                dt = min(dt, time.perf_counter() - t)
            tried.append((abs(np.log(dt / seconds)), spp, dt, img))
            if dt >= seconds or spp >= 1 << 16:
                break
            spp *= 2
    _, spp, dt, img = min(tried, key=lambda t: t[0])
    return img, spp, dt


def main():
    argv = sys.argv[1:]
    flags = []
    if "--" in argv:
        i = argv.index("--")
        argv, flags = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--out", required=True)
    ap.add_argument("--hemifarm", default=os.path.join(ec.ROOT, "target", "release", "hemifarm"))
    ap.add_argument("--crop", default="64,64,96", help="X,Y,W of the square crop, in reference pixels")
    ap.add_argument("--zoom", type=int, default=3)
    a = ap.parse_args(argv)
    from PIL import Image

    ref = ec.read_exr(os.path.join(ec.REF_DIR, ec.scene_key(a.scene) + ".exr"))
    res = ref.shape[1]
    with tempfile.TemporaryDirectory(prefix="crop_") as tmp:
        hemi, hemi_s = render_hemicache(a.hemifarm, a.scene, ["--width", str(res), "--height", str(res)] + flags, tmp)
    mitsuba, spp, mitsuba_s = render_mitsuba_equal_time(a.scene, hemi_s, (res, res))
    x, y, w = (int(v) for v in a.crop.split(","))
    tiles = []
    for img in (ref, hemi, mitsuba):
        ldr = (ec.tonemap(img, ref)[y : y + w, x : x + w] * 255 + 0.5).astype(np.uint8)
        tiles.append(np.repeat(np.repeat(ldr, a.zoom, 0), a.zoom, 1))
    gap = np.full((w * a.zoom, 4, 3), 255, np.uint8)
    Image.fromarray(np.concatenate([tiles[0], gap, tiles[1], gap, tiles[2]], 1)).save(a.out)
    print(json.dumps({
        "scene": a.scene, "hemicache_flags": flags, "hemicache_s": round(hemi_s, 3),
        "mitsuba_spp": spp, "mitsuba_s": round(mitsuba_s, 3),
        "hemicache_relmse": ec.relmse(hemi, ref), "mitsuba_relmse": ec.relmse(mitsuba, ref),
        "hemicache_relmse_8x8": relmse_8x8(hemi, ref), "mitsuba_relmse_8x8": relmse_8x8(mitsuba, ref),
        "crop": [x, y, w], "out": a.out,
    }))


if __name__ == "__main__":
    main()
