#!/usr/bin/env python3
"""Render ground-truth references with Mitsuba 3's path tracer (glTF -> Mitsuba via evalcommon.py).

Usage:  python reference.py [scene ...] [--spp 4096] [--time-limit 300] [--pass-spp 128] [--size WxH] [--halves]
Scenes are names (room -> tests/scenes/room.gltf) or paths to .gltf/.glb files.
Writes $EVAL_REF_DIR/<scene>.exr (default tests/ref/; linear float32 RGB, box filter) and updates meta.json there.
The image is accumulated from independent passes (different seeds); even passes form half A, odd passes
half B; the noise of the reference is reported as RMSE(A, B). The stored reference is (A+B)/2, whose own
noise RMSE is about RMSE(A,B)/2. Stops early (at an even number of passes) when --time-limit is reached.
"""
import argparse
import json
import os
import time

import numpy as np

import evalcommon as ec

DEFAULT = ["room", "cornell"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="*", default=DEFAULT)
    ap.add_argument("--spp", type=int, default=4096)
    ap.add_argument("--pass-spp", type=int, default=128)
    ap.add_argument("--time-limit", type=float, default=300.0, help="seconds per scene")
    ap.add_argument("--res", type=int, default=None, help="square resolution (default: scene's extras, 256)")
    ap.add_argument("--size", default=None, help="WxH resolution, e.g. 1280x720 (overrides --res)")
    ap.add_argument("--halves", action="store_true",
                    help="also write the halves A and B (<scene>_a.exr, <scene>_b.exr), so a caller can measure the floor")
    args = ap.parse_args()
    variant = ec.set_variant()
    os.makedirs(ec.REF_DIR, exist_ok=True)
    meta_path = os.path.join(ec.REF_DIR, "meta.json")
    meta = json.load(open(meta_path)) if os.path.exists(meta_path) else {}
    for name in args.scenes:
        res = tuple(int(v) for v in args.size.lower().split("x")) if args.size else (args.res, args.res) if args.res else None
        scene = ec.load_mitsuba_scene(name, res=res)
        halves = [None, None]
        t0 = time.time()
        npass = 0
        while npass * args.pass_spp < args.spp:
            img = ec.render(scene, args.pass_spp, seed=npass)
            h = npass % 2
            halves[h] = img if halves[h] is None else halves[h] + img
            npass += 1
            if npass % 2 == 0 and time.time() - t0 > args.time_limit:
                break
        wall = time.time() - t0
        a, b = halves[0] / (npass // 2), halves[1] / (npass // 2)
        ref = 0.5 * (a + b)
        key = ec.scene_key(name)  # tests/scenes/blender/room_blender.glb -> tests/ref/room_blender.exr
        out = os.path.join(ec.REF_DIR, key + ".exr")
        ec.write_exr(out, ref)
        if args.halves:
            ec.write_exr(os.path.join(ec.REF_DIR, key + "_a.exr"), a)
            ec.write_exr(os.path.join(ec.REF_DIR, key + "_b.exr"), b)
        info = {"resolution": list(ref.shape[1::-1]), "spp": npass * args.pass_spp, "seconds": round(wall, 1),
                "variant": variant, "integrator": "path max_depth=%d rr_depth=5" % ec.MAX_DEPTH,
                "halves_rmse": ec.rmse(a, b), "halves_relmse": ec.relmse(a, b),
                "ref_noise_rmse_est": ec.rmse(a, b) / 2, "mean_radiance": float(ref.mean()),
                "mean_luminance": float(ec.luminance(ref).mean())}
        info["scene_file"] = os.path.relpath(os.path.abspath(ec.scene_path(name)), ec.ROOT)
        meta[key] = info
        json.dump(meta, open(meta_path, "w"), indent=1)
        print("%-11s %dx%d %5d spp %6.1fs  halves RMSE %.4g relMSE %.3g  (mean L %.4f)  -> %s"
              % (key, info["resolution"][0], info["resolution"][1], info["spp"], wall, info["halves_rmse"],
                 info["halves_relmse"], info["mean_luminance"], out), flush=True)


if __name__ == "__main__":
    main()
