#!/usr/bin/env python3
"""Write tests/scenes/textured.gltf: a textured, smooth-shaded, alpha-masked room.

Usage:  python3 tools/eval/make_textured.py [--out DIR]

Standard library only (PNG written with zlib). What the scene exercises:
* floor: a two-tone sRGB checker baseColorTexture (PNG in a buffer view), repeated 4x4 by
  KHR_texture_transform, sampler REPEAT / bilinear;
* back wall: a vertical stripe texture on TEXCOORD_1 with CLAMP_TO_EDGE, times a baseColorFactor;
* a smooth UV sphere (32 x 16) with interpolated NORMALs and a COLOR_0 gradient;
* a "screen" quad with alphaMode MASK (cutoff 0.5): a PNG whose alpha has round holes
  (a data URI image), standing between the sphere and the light so its shadow is cut out too;
* one emissive ceiling panel (flat, constant emission: an area light for next-event estimation).
Conventions as in tools/eval/README.md: metres, Y up, counter-clockwise front faces, one
perspective camera, scenes[0].extras.resolution 256x256, black background, data-URI buffers.
"""
import argparse
import base64
import json
import math
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def png(width, height, rgba_rows):
    """Encode 8-bit RGBA rows (lists of (r, g, b, a) tuples) as a PNG."""
    raw = b"".join(b"\x00" + bytes(c for px in row for c in px) for row in rgba_rows)

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


class Builder:
    def __init__(self):
        self.bin = bytearray()
        self.g = {
            "asset": {"version": "2.0", "generator": "hemifarm tools/eval/make_textured.py"},
            "extensionsUsed": ["KHR_texture_transform", "KHR_materials_emissive_strength"],
            "scene": 0,
            "scenes": [{"nodes": [], "extras": {"resolution": [256, 256], "background_radiance": [0, 0, 0], "polygons": 0}}],
            "nodes": [], "meshes": [], "materials": [], "accessors": [], "bufferViews": [],
            "images": [], "samplers": [], "textures": [], "cameras": [],
        }
        self.polygons = 0

    def add(self, key, obj):
        self.g[key].append(obj)
        return len(self.g[key]) - 1

    def view(self, data, target=None):
        while len(self.bin) % 4:
            self.bin.append(0)
        off = len(self.bin)
        self.bin += data
        v = {"buffer": 0, "byteOffset": off, "byteLength": len(data)}
        if target:
            v["target"] = target
        return self.add("bufferViews", v)

    def floats(self, rows, typ):
        data = b"".join(struct.pack("<%df" % len(r), *r) for r in rows)
        acc = {"bufferView": self.view(data, 34962), "componentType": 5126, "count": len(rows), "type": typ}
        if typ == "VEC3":
            acc["min"] = [min(r[k] for r in rows) for k in range(3)]
            acc["max"] = [max(r[k] for r in rows) for k in range(3)]
        return self.add("accessors", acc)

    def indices(self, idx):
        data = struct.pack("<%dI" % len(idx), *idx)
        return self.add("accessors", {"bufferView": self.view(data, 34963), "componentType": 5125, "count": len(idx), "type": "SCALAR"})

    def material(self, name, color=(0.8, 0.8, 0.8, 1.0), **extra):
        m = {"name": name, "doubleSided": True,
             "pbrMetallicRoughness": {"baseColorFactor": list(color), "metallicFactor": 0.0, "roughnessFactor": 1.0}}
        for k, v in extra.items():
            if k in ("baseColorTexture",):
                m["pbrMetallicRoughness"][k] = v
            else:
                m[k] = v
        return self.add("materials", m)

    def texture(self, png_bytes, sampler, as_data_uri=False):
        if as_data_uri:
            img = {"uri": "data:image/png;base64," + base64.b64encode(png_bytes).decode(), "mimeType": "image/png"}
        else:
            img = {"bufferView": self.view(png_bytes), "mimeType": "image/png"}
        i = self.add("images", img)
        s = self.add("samplers", sampler)
        return self.add("textures", {"source": i, "sampler": s})

    def mesh(self, name, positions, indices, material, polygons, **attrs):
        a = {"POSITION": self.floats(positions, "VEC3")}
        for k, (rows, typ) in attrs.items():
            a[k] = self.floats(rows, typ)
        m = self.add("meshes", {"name": name, "primitives": [{"attributes": a, "indices": self.indices(indices), "material": material, "mode": 4}]})
        n = self.add("nodes", {"name": name, "mesh": m})
        self.g["scenes"][0]["nodes"].append(n)
        self.polygons += polygons

    def write(self, path):
        self.g["buffers"] = [{"byteLength": len(self.bin), "uri": "data:application/octet-stream;base64," + base64.b64encode(bytes(self.bin)).decode()}]
        self.g["scenes"][0]["extras"]["polygons"] = self.polygons
        for k in list(self.g):
            if isinstance(self.g[k], list) and not self.g[k]:
                del self.g[k]
        with open(path, "w") as f:
            json.dump(self.g, f, indent=1)


def sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def quad(b, name, corners, material, uv=((0, 1), (1, 1), (1, 0), (0, 0)), uv1=None):
    """One quad (4 own vertices, flat NORMAL from its counter-clockwise winding)."""
    n = cross(sub(corners[1], corners[0]), sub(corners[2], corners[0]))
    ln = math.sqrt(sum(c * c for c in n))
    n = [c / ln for c in n]
    attrs = {"NORMAL": ([n] * 4, "VEC3"), "TEXCOORD_0": ([list(t) for t in uv], "VEC2")}
    if uv1 is not None:
        attrs["TEXCOORD_1"] = ([list(t) for t in uv1], "VEC2")
    b.mesh(name, [list(c) for c in corners], [0, 1, 2, 0, 2, 3], material, 1, **attrs)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(ROOT, "tests", "scenes"))
    args = ap.parse_args()
    b = Builder()
    W, H, D = 4.0, 3.0, 4.0  # room x in [-2, 2], y in [0, 3], z in [-2, 2]
    x0, x1, z0, z1 = -W / 2, W / 2, -D / 2, D / 2

    # Textures.
    n = 64
    checker = [[(230, 220, 200, 255) if ((x // 8) + (y // 8)) % 2 == 0 else (60, 70, 110, 255) for x in range(n)] for y in range(n)]
    stripes = [[(240, 240, 240, 255) if (x // 4) % 2 == 0 else (200, 60, 40, 255) for x in range(32)] for _ in range(4)]
    holes = []
    for y in range(n):
        row = []
        for x in range(n):
            cx, cy = (x % 16) - 7.5, (y % 16) - 7.5
            row.append((255, 255, 255, 0 if cx * cx + cy * cy < 30 else 255))
        holes.append(row)
    t_checker = b.texture(png(n, n, checker), {"magFilter": 9729, "minFilter": 9729, "wrapS": 10497, "wrapT": 10497})
    t_stripes = b.texture(png(32, 4, stripes), {"magFilter": 9729, "wrapS": 33071, "wrapT": 33071})
    t_holes = b.texture(png(n, n, holes), {"magFilter": 9728, "wrapS": 33071, "wrapT": 33071}, as_data_uri=True)

    m_floor = b.material("Floor", (1, 1, 1, 1), baseColorTexture={
        "index": t_checker, "extensions": {"KHR_texture_transform": {"scale": [4.0, 4.0]}}})
    m_wall = b.material("Walls", (0.75, 0.75, 0.75, 1))
    m_back = b.material("BackWall", (0.9, 0.9, 0.9, 1), baseColorTexture={"index": t_stripes, "texCoord": 1})
    m_sphere = b.material("Sphere", (0.9, 0.9, 0.9, 1))
    m_screen = b.material("Screen", (0.7, 0.75, 0.3, 1), baseColorTexture={"index": t_holes}, alphaMode="MASK", alphaCutoff=0.5)
    m_light = b.material("Light", (0, 0, 0, 1), emissiveFactor=[1.0, 1.0, 1.0],
                         extensions={"KHR_materials_emissive_strength": {"emissiveStrength": 15.0}})

    # Room shell, faces pointing inward.
    quad(b, "Floor", [(x0, 0, z1), (x1, 0, z1), (x1, 0, z0), (x0, 0, z0)], m_floor)
    quad(b, "Ceiling", [(x0, H, z0), (x1, H, z0), (x1, H, z1), (x0, H, z1)], m_wall)
    quad(b, "BackWall", [(x0, 0, z0), (x1, 0, z0), (x1, H, z0), (x0, H, z0)], m_back,
         uv1=((-0.1, 1), (1.1, 1), (1.1, 0), (-0.1, 0)))
    quad(b, "FrontWall", [(x1, 0, z1), (x0, 0, z1), (x0, H, z1), (x1, H, z1)], m_wall)
    quad(b, "LeftWall", [(x0, 0, z1), (x0, 0, z0), (x0, H, z0), (x0, H, z1)], m_wall)
    quad(b, "RightWall", [(x1, 0, z0), (x1, 0, z1), (x1, H, z1), (x1, H, z0)], m_wall)
    # Ceiling light panel, 1 x 1 m, 1 cm below the ceiling, facing down.
    yl = H - 0.01
    quad(b, "Light", [(-0.5, yl, -0.5), (0.5, yl, -0.5), (0.5, yl, 0.5), (-0.5, yl, 0.5)], m_light)

    # Smooth sphere with COLOR_0, radius 0.6, resting on the floor.
    cx, cy, cz, r = -0.6, 0.6, -0.3, 0.6
    rings, segs = 16, 32
    pos, nrm, col, idx = [], [], [], []
    for i in range(rings + 1):
        th = math.pi * i / rings
        for j in range(segs + 1):
            ph = 2 * math.pi * j / segs
            d = [math.sin(th) * math.cos(ph), math.cos(th), -math.sin(th) * math.sin(ph)]
            pos.append([cx + r * d[0], cy + r * d[1], cz + r * d[2]])
            nrm.append(d)
            t = i / rings
            col.append([1.0, 0.55 + 0.45 * t, 0.3 + 0.7 * t, 1.0])
    w = segs + 1
    tris = 0
    for i in range(rings):
        for j in range(segs):
            a, bb, c, d = i * w + j, (i + 1) * w + j, (i + 1) * w + j + 1, i * w + j + 1
            if i != 0:
                idx += [a, bb, d]
                tris += 1
            if i != rings - 1:
                idx += [d, bb, c]
                tris += 1
    b.mesh("Sphere", pos, idx, m_sphere, tris, NORMAL=(nrm, "VEC3"), COLOR_0=(col, "VEC4"))

    # Alpha-masked screen, 1.2 x 1.6 m, standing on the right, facing the camera (+Z).
    sx0, sx1, sz = 0.2, 1.4, 0.3
    quad(b, "Screen", [(sx0, 0.05, sz), (sx1, 0.05, sz), (sx1, 1.65, sz), (sx0, 1.65, sz)], m_screen,
         uv=((0, 1.5), (1, 1.5), (1, 0), (0, 0)))

    # Camera near the front wall, looking slightly down into the room.
    cam = b.add("cameras", {"type": "perspective", "perspective": {"yfov": 0.9, "aspectRatio": 1.0, "znear": 0.05}})
    eye, at = (0.0, 1.5, 1.9), (0.0, 0.9, -1.0)
    f = sub(at, eye)
    fl = math.sqrt(sum(c * c for c in f))
    f = [c / fl for c in f]
    # Rotation about X only (the camera looks along -Z, pitched down).
    pitch = math.asin(f[1])
    q = [math.sin(pitch / 2), 0.0, 0.0, math.cos(pitch / 2)]
    n = b.add("nodes", {"name": "Camera", "camera": cam, "translation": list(eye), "rotation": q})
    b.g["scenes"][0]["nodes"].append(n)

    os.makedirs(args.out, exist_ok=True)
    out = os.path.join(args.out, "textured.gltf")
    b.write(out)
    print(f"wrote {out} ({b.polygons} polygons)")


if __name__ == "__main__":
    main()
