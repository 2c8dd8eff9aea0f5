#!/usr/bin/env python3
"""`--denoise-aux prefiltered` (three OIDN filters) against `raw` (one), error against time.

Usage:  python tools/eval/denoise_aux.py [--scenes room,hall] [--spp 1,4,16] [--size 256x256]
            [--method path] [--reuse restir] [--ref-dir DIR] [--floor F --floor-8x8 F8]
            [--hemifarm target/release/hemifarm] [--out DIR]
        python tools/eval/denoise_aux.py --summary TABLE.md   (seconds to each target, per mode)

For each scene and spp, renders `hemifarm render SCENE --denoise` once per mode, one after the
other (2 threads), and prints a Markdown table: render and denoise seconds (the `--stats` file),
relMSE at full resolution and after an 8x8 box downsample against the reference
(tests/ref/SCENE.exr, or --ref-dir: e.g. the bench's cached 1280x720 Mitsuba references), minus
the reference's own noise floor when --floor/--floor-8x8 are given (as `hemifarm bench --only-hd`
subtracts it), and the mean-luminance ratio. Needs HEMIFARM_OIDN_LIB and the OpenEXR module.
"""
import argparse
import json
import os
import subprocess

import numpy as np

import evalcommon as ec


def downsample8(img):
    return ec.box_downsample(img, (img.shape[0] // 8, img.shape[1] // 8))


TARGETS = (0.01, 0.003, 0.001)


def summary(path):
    """From this tool's tables in `path`: per scene, method and mode, the total seconds of the
    cheapest run that reached each relMSE target, and 8x8 <= 0.0003 ('>' = not reached)."""
    rows = {}
    for line in open(path):
        c = [x.strip() for x in line.strip().strip("|").split("|")]
        if len(c) != 10 or not c[2].isdigit():
            continue
        rows.setdefault((c[0], c[1], c[3]), []).append((float(c[6]), float(c[7]), float(c[8])))
    cols = " | ".join(f"relMSE {t}" for t in TARGETS)
    print(f"| scene | method | features | {cols} | 8×8 0.0003 |")
    print("|---|---|---|" + "---:|" * (len(TARGETS) + 1))
    for (scene, method, mode), runs in rows.items():
        def first(ok):
            hit = [t for t, e, e8 in sorted(runs) if ok(e, e8)]
            return f"{hit[0]:.2f}" if hit else ">"
        cells = [first(lambda e, e8, t=t: e <= t) for t in TARGETS] + [first(lambda e, e8: e8 <= 0.0003)]
        print(f"| {scene} | {method} | {mode} | " + " | ".join(cells) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--summary", default=None)
    ap.add_argument("--scenes", default="room,hall,mirror,thin_wall,tiny_light,cornell")
    ap.add_argument("--spp", default="1,2,4,8,16,32")
    ap.add_argument("--size", default="256x256")
    ap.add_argument("--method", default="path")
    ap.add_argument("--reuse", default=None)
    ap.add_argument("--ref-dir", default=ec.REF_DIR)
    ap.add_argument("--floor", type=float, default=0.0)
    ap.add_argument("--floor-8x8", type=float, default=0.0)
    ap.add_argument("--hemifarm", default=os.path.join(ec.ROOT, "target", "release", "hemifarm"))
    ap.add_argument("--out", default="denoise-aux-out")
    a = ap.parse_args()
    if a.summary:
        return summary(a.summary)
    w, h = a.size.split("x")
    os.makedirs(a.out, exist_ok=True)
    print("| scene | method | spp | features | render s | denoise s | total s | relMSE | 8×8 | mean-lum ratio |")
    print("|---|---|---:|---|---:|---:|---:|---:|---:|---:|")
    for scene in a.scenes.split(","):
        ref = ec.read_exr(os.path.join(a.ref_dir, scene + ".exr"))
        for spp in a.spp.split(","):
            for mode in ("prefiltered", "raw"):
                stem = os.path.join(a.out, f"{scene}-{a.method}-{spp}-{mode}")
                cmd = [a.hemifarm, "render", ec.scene_path(scene), "--width", w, "--height", h, "--method", a.method,
                       "--spp", spp, "--denoise", "--denoise-aux", mode, "--threads", "2", "--quiet",
                       "-o", stem + ".exr", "--stats", stem + ".json"]
                if a.reuse:
                    cmd += ["--reuse", a.reuse]
                subprocess.run(cmd, check=True)
                st = json.load(open(stem + ".json"))
                x = ec.read_exr(stem + ".exr")
                if x.shape != ref.shape:
                    x = ec.box_downsample(x, ref.shape)
                e = ec.relmse(x, ref) - a.floor
                e8 = ec.relmse(downsample8(x), downsample8(ref)) - a.floor_8x8
                lum = float(ec.luminance(x).mean() / ec.luminance(ref).mean())
                render_s, dn = st["seconds"], st["denoise_seconds"]
                label = a.method + (f" ({a.reuse})" if a.reuse else "")
                print(f"| {scene} | {label} | {spp} | {mode} | {render_s:.2f} | {dn:.2f} | {render_s + dn:.2f} | "
                      f"{e:.5f} | {e8:.6f} | {lum:.4f} |", flush=True)


if __name__ == "__main__":
    main()
