"""Time Mitsuba 3's path tracer on a glTF scene at several spp, for `hemifarm bench`.

Usage: python peer_mitsuba.py SCENE.gltf --spp 4,16,64 --out DIR [--seed S] [--res N | --size WxH]

Converts the scene with evalcommon (the same conversion as the references), then for each spp
renders once untimed (Dr.Jit compiles its kernels for that size) and twice timed with the same
seed (the same image; the faster time is kept, as the bench does for its own curves), writes the
image to DIR/<scene>_mitsuba_<spp>spp.exr and prints one CSV row per spp on stdout:
renderer,variant,scene,width,height,spp,seconds,load_s,warmup_s,exr
Scoring is left to the bench, so Mitsuba and hemifarm images go through the same metric code;
`--score` instead scores each image against tests/ref/<scene>.exr here (evalcommon.metrics) and
adds rmse,relmse,flip_ldr,mean_lum_ratio columns (the format of tests/ref/peers/*.csv). Use a
seed far from the reference's pass seeds (reference.py uses 0, 1, 2, ...), e.g. --seed 1000.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evalcommon as ec  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--spp", default="4,16,64")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--res", type=int, default=None)
    ap.add_argument("--size", default=None, help="WxH resolution, e.g. 1280x720 (overrides --res)")
    ap.add_argument("--score", action="store_true", help="score against tests/ref/<scene>.exr")
    a = ap.parse_args()
    import mitsuba as mi
    variant = ec.set_variant()
    os.makedirs(a.out, exist_ok=True)
    name = ec.scene_key(a.scene)
    t = time.perf_counter()
    res = tuple(int(v) for v in a.size.lower().split("x")) if a.size else (a.res, a.res) if a.res else None
    scene = mi.load_dict(ec.mitsuba_scene_dict(a.scene, res))
    load_s = time.perf_counter() - t
    ref = ec.read_exr(os.path.join(ec.REF_DIR, name + ".exr")) if a.score else None
    print("renderer,variant,scene,width,height,spp,seconds,load_s,warmup_s," +
          ("rmse,relmse,flip_ldr,mean_lum_ratio" if a.score else "exr"))
    for i, spp in enumerate(int(s) for s in a.spp.split(",")):
        t = time.perf_counter()
        ec.render(scene, spp, a.seed + 1000 + i)
        warm = time.perf_counter() - t
        dt = float("inf")
        for _ in range(2):
            t = time.perf_counter()
            img = ec.render(scene, spp, a.seed + i)
            dt = min(dt, time.perf_counter() - t)
        path = os.path.abspath(os.path.join(a.out, "%s_mitsuba_%dspp.exr" % (name, spp)))
        ec.write_exr(path, img)
        h, w = img.shape[:2]
        row = "mitsuba,%s,%s,%d,%d,%d,%.4f,%.3f,%.3f," % (variant or "", name, w, h, spp, dt, load_s, warm)
        if ref is not None:
            m = ec.metrics(img, ref)
            row += ",".join(repr(m[k]) for k in ("rmse", "relmse", "flip_ldr", "mean_lum_ratio"))
        else:
            row += path
        print(row, flush=True)


if __name__ == "__main__":
    main()
