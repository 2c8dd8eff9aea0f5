"""Where a render's error is bias: the reference beside the signed difference of a many-pass
mean from it, as one PNG.

Usage:
    python tools/eval/bias_map.py MEAN.exr tests/ref/SCENE.exr --out docs/img/bias_SCENE.png [--scale 0.1]

MEAN.exr is a render whose variance is small against its bias (for the hemicache, e.g.
`hemifarm render tests/scenes/SCENE.gltf --method hemicache --passes 32 --width 256 --height 256 -o MEAN.exr`).
The right half shows (mean - reference) / (reference + 0.1), averaged over R, G, B and 4x4
pixels: orange is too bright, blue too dark, grey right, saturating at +-SCALE. Prints one JSON
line: relMSE of the mean, the variance part the EXR's `variance` channel estimates, the share
of the error the worst 10% of pixels carry, and the mean signed difference.
"""
import argparse
import json
import os
import sys

import numpy as np
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evalcommon as ec  # noqa: E402


def read_channel(path, name):
    import OpenEXR
    import Imath

    f = OpenEXR.InputFile(path)
    dw = f.header()["dataWindow"]
    w, h = dw.max.x - dw.min.x + 1, dw.max.y - dw.min.y + 1
    if name not in f.header()["channels"]:
        return None
    raw = f.channel(name, Imath.PixelType(Imath.PixelType.FLOAT))
    return np.frombuffer(raw, dtype=np.float32).reshape(h, w).astype(np.float64)


def block_mean(a, k):
    h, w = a.shape[0] // k * k, a.shape[1] // k * k
    return a[:h, :w].reshape(h // k, k, w // k, k).mean((1, 3))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mean")
    ap.add_argument("reference")
    ap.add_argument("--out", required=True)
    ap.add_argument("--scale", type=float, default=0.1)
    a = ap.parse_args()
    # R, G, B by name: a hemicache EXR also has albedo.R and the like.
    m = np.stack([read_channel(a.mean, c) for c in "RGB"], -1)
    r = ec.read_exr(a.reference).astype(np.float64)
    if m.shape != r.shape:
        sys.exit(f"{a.mean} is {m.shape[1]}x{m.shape[0]} but {a.reference} is {r.shape[1]}x{r.shape[0]}")
    norm = r * r + 0.01
    err = ((m - r) ** 2 / norm).mean(-1)
    var = read_channel(a.mean, "variance")
    worst = np.sort(err.ravel())[::-1]
    signed = ((m - r) / (r + 0.1)).mean(-1)
    d = block_mean(signed, 4)
    t = np.clip(0.5 + d / (2 * a.scale), 0, 1)
    diff = np.stack([t, 0.5 + 0 * t, 1 - t], -1)
    diff = np.kron(diff, np.ones((4, 4, 1)))
    tm = ec.tonemap(r, r)[: diff.shape[0], : diff.shape[1]]
    both = np.concatenate([tm, diff], axis=1)
    Image.fromarray((np.clip(both, 0, 1) * 255).astype(np.uint8)).save(a.out)
    print(json.dumps({
        "relmse": float(err.mean()),
        "estimated_variance": None if var is None else float((var[..., None] / norm).mean()),
        "worst_10pct_share": float(worst[: len(worst) // 10].sum() / worst.sum()),
        "mean_signed_difference": float(signed.mean()),
    }))


if __name__ == "__main__":
    main()
