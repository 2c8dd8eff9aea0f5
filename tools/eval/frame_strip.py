"""A strip of consecutive frames of an animated scene: reference, path and hemicache at equal
time, each with its frame-to-frame differences, as one PNG (flicker made visible).

Usage:
    python tools/eval/frame_strip.py SCENE.gltf --frames 12-15 --out docs/img/strip.png \
        [--res 128] [--ref-spp 512] [--hemifarm target/release/hemifarm] [--zoom 2]

Renders the frames with `hemifarm render --frames` three times: a path-traced reference at
--ref-spp (its own seed, so it shares no sample with the path row), the hemicache at its defaults, and path tracing at the spp that takes the
hemicache's time (calibrated from a 16-spp run of the same frames, as render/tests/animation.rs's
flicker table does). Rows, top to bottom: reference, path, hemicache (tone-mapped with one
exposure for every frame, from the reference's first frame), then each one's difference to the
previous frame (|ΔF| × --diff-gain, same exposure), so still noise stays dark and flicker lights
up. Prints one JSON line with the spp, the seconds per frame and the per-row mean |ΔF − ΔR| /
mean |ΔR|.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evalcommon as ec  # noqa: E402


def render(binary, scene, frames, res, tmp, tag, flags):
    out = os.path.join(tmp, tag + "_####.exr")
    stats = os.path.join(tmp, tag + "_####.json")
    cmd = [binary, "render", scene, "--frames", frames, "-o", out, "--stats", stats, "--quiet",
           "--width", str(res), "--height", str(res)] + flags
    subprocess.run(cmd, check=True)
    a, b = (int(v) for v in frames.split("-"))
    imgs, secs = [], 0.0
    for f in range(a, b + 1):
        imgs.append(ec.read_exr(out.replace("####", "%04d" % f)))
        with open(stats.replace("####", "%04d" % f)) as fh:
            secs += float(json.load(fh)["seconds"])
    return imgs, secs / (b - a + 1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--frames", default="12-15")
    ap.add_argument("--out", required=True)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--ref-spp", type=int, default=512)
    ap.add_argument("--hemifarm", default=os.path.join(ec.ROOT, "target", "release", "hemifarm"))
    ap.add_argument("--zoom", type=int, default=2)
    ap.add_argument("--diff-gain", type=float, default=4.0)
    a = ap.parse_args()
    from PIL import Image

    with tempfile.TemporaryDirectory(prefix="strip_") as tmp:
        ref, _ = render(a.hemifarm, a.scene, a.frames, a.res, tmp, "ref", ["--method", "path", "--spp", str(a.ref_spp), "--seed", "1000003"])
        hemi, t_hemi = render(a.hemifarm, a.scene, a.frames, a.res, tmp, "hemi", ["--method", "hemicache"])
        _, t16 = render(a.hemifarm, a.scene, a.frames, a.res, tmp, "cal", ["--method", "path", "--spp", "16"])
        spp = max(1, round(16 * t_hemi / t16))
        path, t_path = render(a.hemifarm, a.scene, a.frames, a.res, tmp, "path", ["--method", "path", "--spp", str(spp)])

    def ldr(img):
        return (ec.tonemap(img, ref[0]) * 255 + 0.5).astype(np.uint8)

    def zoom(x):
        return np.repeat(np.repeat(x, a.zoom, 0), a.zoom, 1)

    rows, flicker = [], {}
    for name, seq in (("reference", ref), ("path", path), ("hemicache", hemi)):
        rows.append([ldr(f) for f in seq])
    for name, seq in (("reference", ref), ("path", path), ("hemicache", hemi)):
        diffs = [np.abs(seq[i] - seq[i - 1]) for i in range(1, len(seq))]
        rows.append([np.zeros_like(rows[0][0])] + [ldr(d * a.diff_gain) for d in diffs])
        dref = [ref[i] - ref[i - 1] for i in range(1, len(ref))]
        num = np.mean([np.abs((seq[i] - seq[i - 1]) - dref[i - 1]).mean() for i in range(1, len(seq))])
        flicker[name] = float(num / max(np.mean([np.abs(d).mean() for d in dref]), 1e-12))
    size = a.res * a.zoom
    gap = 4
    canvas = np.full((len(rows) * (size + gap) - gap, len(rows[0]) * (size + gap) - gap, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        for c, img in enumerate(row):
            canvas[r * (size + gap):r * (size + gap) + size, c * (size + gap):c * (size + gap) + size] = zoom(img)
    Image.fromarray(canvas).save(a.out)
    print(json.dumps({
        "scene": os.path.basename(a.scene), "frames": a.frames, "res": a.res, "ref_spp": a.ref_spp,
        "path_spp": spp, "path_s_per_frame": round(t_path, 3), "hemicache_s_per_frame": round(t_hemi, 3),
        "difference_error_over_reference_change": flicker, "out": a.out,
    }))


if __name__ == "__main__":
    main()
