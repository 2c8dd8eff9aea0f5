#!/usr/bin/env python3
"""Generate the project's failure-case glTF 2.0 scenes into tests/scenes/.

Usage:  python tools/eval/make_scenes.py [scene ...] [--out DIR] [--preview DIR --spp 64]

Scenes: hall, mirror, tiny_light, thin_wall, corners, point_light, tiny (default: all).
Conventions (see tools/eval/README.md): metres, Y up; every polygon is a quad split into two triangles with
its own 4 vertices and a flat NORMAL agreeing with its counter-clockwise winding; emitters have albedo 0 and
emit from the front face only with radiance emissiveFactor * KHR_materials_emissive_strength; mirrors are
metallicFactor 1 / roughnessFactor 0; spots have innerConeAngle = outerConeAngle - 0.001; one perspective
camera (yfov, aspectRatio 1); scenes[0].extras has resolution, background_radiance, polygons; buffers are
base64 data URIs; all materials are doubleSided.

--preview renders each written scene with Mitsuba (needs the eval venv) and writes DIR/<scene>.png
(tone-mapped like compare.py's flip_ldr) for a visual check. Only numpy is needed to write the scenes.
"""
import argparse
import base64
import json
import math
import os
import struct
import sys
import zlib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
OUT_DIR = os.path.join(ROOT, "tests", "scenes")
LUMENS_PER_WATT = 683.0
RES = [256, 256]

# ------------------------------------------------------------------------------------------ geometry

X, Y, Z = np.eye(3)


def _v(a):
    return np.asarray(a, dtype=np.float64)


def rect(c, n, u, hu, hv):
    """Quad centred at c with unit normal n, half-extent hu along unit u (perpendicular to n) and hv along
    v = n x u. Returned counter-clockwise as seen from the side n points to (u x v = n)."""
    c, n, u = _v(c), _v(n), _v(u)
    v = np.cross(n, u)
    return [c - hu * u - hv * v, c + hu * u - hv * v, c + hu * u + hv * v, c - hu * u + hv * v]


def _axis_frame(n):
    """(u, v) axis-aligned tangents for an axis-aligned normal n with u x v = n."""
    a = int(np.argmax(np.abs(n)))
    u = np.eye(3)[(a + 1) % 3]
    return u, np.cross(n, u)


def box(lo, hi, inward=False, skip=()):
    """Six axis-aligned quads of the box [lo, hi]; normals point out (or in, for a room's shell).
    skip: face names among '-x','+x','-y','+y','-z','+z' to leave out (e.g. faces resting on the floor)."""
    lo, hi = _v(lo), _v(hi)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    quads = []
    for a in range(3):
        for s in (-1, 1):
            if "-+"[s > 0] + "xyz"[a] in skip:
                continue
            n = s * np.eye(3)[a] * (-1 if inward else 1)
            u, v = _axis_frame(n)
            fc = c + s * h[a] * np.eye(3)[a]
            quads.append(rect(fc, n, u, float(np.abs(u) @ h), float(np.abs(v) @ h)))
    return quads


def wall_with_holes(origin, U, V, n, size, holes):
    """Planar wall from origin spanning size=(su, sv) along unit U and V, facing n (must equal +/- U x V),
    with rectangular holes [(u0, u1, v0, v1), ...] that do not overlap in u. Returns quads (CCW about n)."""
    origin, U, V, n = _v(origin), _v(U), _v(V), _v(n)
    su, sv = size
    cuts = sorted(holes)
    pieces = []  # (u0, u1, v0, v1) in wall coordinates
    u = 0.0
    for (u0, u1, v0, v1) in cuts:
        if u0 > u:
            pieces.append((u, u0, 0.0, sv))
        if v0 > 0:
            pieces.append((u0, u1, 0.0, v0))
        if v1 < sv:
            pieces.append((u0, u1, v1, sv))
        u = u1
    if u < su:
        pieces.append((u, su, 0.0, sv))
    quads = []
    for (u0, u1, v0, v1) in pieces:
        p = [origin + a * U + b * V for a, b in ((u0, v0), (u1, v0), (u1, v1), (u0, v1))]
        if np.dot(np.cross(U, V), n) < 0:
            p = p[::-1]
        quads.append(p)
    return quads


def look_at(eye, target, up=(0, 1, 0)):
    """4x4 world matrix of a camera/spot at eye looking at target (local -Z forward, +Y up)."""
    eye, target, up = _v(eye), _v(target), _v(up)
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, u, -f, eye
    return m


def quat_y(deg):
    t = math.radians(deg) / 2
    return [0.0, math.sin(t), 0.0, math.cos(t)]


# ------------------------------------------------------------------------------------------ glTF builder


class Scene:
    def __init__(self, name, resolution=RES):
        self.name = name
        self.resolution = list(resolution)
        self.nodes, self.meshes, self.materials, self.accessors, self.views = [], [], [], [], []
        self.lights, self.cameras = [], []
        self.blob = bytearray()
        self.polygons = 0
        self.ext = set()
        self._mat_by_name = {}

    # materials
    def diffuse(self, name, albedo):
        return self._material(name, albedo)

    def mirror(self, name, reflectance=(0.9, 0.9, 0.9)):
        return self._material(name, reflectance, metallic=1.0, roughness=0.0)

    def emitter(self, name, radiance):
        """Black (albedo 0) emitter of the given RGB radiance, front face only."""
        radiance = [float(x) for x in radiance]
        s = max(radiance)
        return self._material(name, (0, 0, 0), emissive=[x / s for x in radiance], strength=s)

    def _material(self, name, albedo, metallic=0.0, roughness=1.0, emissive=None, strength=None):
        if name in self._mat_by_name:
            return self._mat_by_name[name]
        m = {"name": name, "doubleSided": True,
             "pbrMetallicRoughness": {"baseColorFactor": [float(a) for a in albedo] + [1.0],
                                      "metallicFactor": float(metallic), "roughnessFactor": float(roughness)}}
        if emissive is not None:
            m["emissiveFactor"] = [float(e) for e in emissive]
            if strength != 1.0:
                m["extensions"] = {"KHR_materials_emissive_strength": {"emissiveStrength": float(strength)}}
                self.ext.add("KHR_materials_emissive_strength")
        self.materials.append(m)
        self._mat_by_name[name] = len(self.materials) - 1
        return len(self.materials) - 1

    # buffers
    def _view(self, data, target):
        while len(self.blob) % 4:
            self.blob.append(0)
        self.views.append({"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data), "target": target})
        self.blob += data
        return len(self.views) - 1

    def _accessor(self, arr, ctype, typ, target, minmax=False):
        a = {"bufferView": self._view(arr.tobytes(), target), "componentType": ctype, "count": int(len(arr)),
             "type": typ}
        if minmax:
            a["min"] = [float(x) for x in arr.min(0)]
            a["max"] = [float(x) for x in arr.max(0)]
        self.accessors.append(a)
        return len(self.accessors) - 1

    # meshes / nodes
    def mesh(self, name, quads, material):
        pos, nrm, idx = [], [], []
        for q in quads:
            q = [_v(p) for p in q]
            n = np.cross(q[1] - q[0], q[2] - q[0])
            n2 = np.cross(q[2] - q[0], q[3] - q[0])
            assert np.linalg.norm(n) > 1e-12 and np.dot(n, n2) > 0, "degenerate or non-convex quad in " + name
            n /= np.linalg.norm(n)
            # planarity check
            assert abs(np.dot(q[3] - q[0], n)) < 1e-6, "non-planar quad in " + name
            b = len(pos)
            pos += q
            nrm += [n] * 4
            idx += [b, b + 1, b + 2, b, b + 2, b + 3]
        self.polygons += len(quads)
        pos = np.array(pos, np.float32)
        nrm = np.array(nrm, np.float32)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)  # unit length after float32 rounding
        idx = np.array(idx, np.uint32)
        prim = {"attributes": {"POSITION": self._accessor(pos, 5126, "VEC3", 34962, minmax=True),
                               "NORMAL": self._accessor(nrm, 5126, "VEC3", 34962)},
                "indices": self._accessor(idx, 5125, "SCALAR", 34963), "material": material, "mode": 4}
        self.meshes.append({"name": name, "primitives": [prim]})
        return len(self.meshes) - 1

    def node(self, name, quads=None, material=None, translation=None, rotation=None, matrix=None, **extra):
        n = {"name": name}
        if quads is not None:
            n["mesh"] = self.mesh(name, quads, material)
        if translation is not None:
            n["translation"] = [float(x) for x in translation]
        if rotation is not None:
            n["rotation"] = [float(x) for x in rotation]
        if matrix is not None:
            n["matrix"] = [float(x) + 0.0 for x in np.asarray(matrix).T.reshape(-1)]
        n.update(extra)
        self.nodes.append(n)
        return len(self.nodes) - 1

    def camera(self, eye, target, yfov_deg=60.0, up=(0, 1, 0)):
        self.cameras.append({"type": "perspective", "name": "camera",
                             "perspective": {"yfov": math.radians(yfov_deg), "aspectRatio": 1.0, "znear": 0.01}})
        return self.node("camera", matrix=look_at(eye, target, up), camera=len(self.cameras) - 1)

    def spot(self, name, pos, target, candela, outer_rad, color=(1, 1, 1)):
        self.ext.add("KHR_lights_punctual")
        self.lights.append({"name": name, "type": "spot", "color": [float(c) for c in color],
                            "intensity": float(candela),
                            "spot": {"innerConeAngle": float(outer_rad) - 0.001, "outerConeAngle": float(outer_rad)}})
        up = (0, 0, 1) if abs(np.dot(_v(target) - _v(pos), Y)) > 0.99 * np.linalg.norm(_v(target) - _v(pos)) \
            else (0, 1, 0)
        return self.node(name, matrix=look_at(pos, target, up),
                         extensions={"KHR_lights_punctual": {"light": len(self.lights) - 1}})

    def point(self, name, pos, candela, color=(1, 1, 1)):
        self.ext.add("KHR_lights_punctual")
        self.lights.append({"name": name, "type": "point", "color": [float(c) for c in color],
                            "intensity": float(candela)})
        return self.node(name, translation=pos, extensions={"KHR_lights_punctual": {"light": len(self.lights) - 1}})

    def gltf(self, **extras):
        ex = {"background_radiance": [0.0, 0.0, 0.0], "resolution": self.resolution, "polygons": self.polygons}
        ex.update(extras)
        g = {"asset": {"version": "2.0", "generator": "tools/eval/make_scenes.py"}, "scene": 0,
             "scenes": [{"name": self.name, "nodes": list(range(len(self.nodes))), "extras": ex}],
             "nodes": self.nodes, "meshes": self.meshes, "materials": self.materials, "cameras": self.cameras,
             "accessors": self.accessors, "bufferViews": self.views,
             "buffers": [{"byteLength": len(self.blob),
                          "uri": "data:application/octet-stream;base64," + base64.b64encode(bytes(self.blob)).decode()}]}
        if self.ext:
            g["extensionsUsed"] = sorted(self.ext)
        if self.lights:
            g["extensions"] = {"KHR_lights_punctual": {"lights": self.lights}}
        return g


def cd(watts_per_sr):
    """Radiant intensity (W/sr) -> KHR_lights_punctual intensity (candela)."""
    return watts_per_sr * LUMENS_PER_WATT


# ------------------------------------------------------------------------------------------ scenes

WHITE = (0.75, 0.75, 0.75)


def room_shell(s, lo, hi, mat, names=("floor", "ceiling", "wall_left", "wall_right", "wall_back", "wall_front")):
    """Inward-facing axis-aligned room, one node per face, laid out like room.gltf."""
    lo, hi = _v(lo), _v(hi)
    faces = dict(zip(("-y", "+y", "-x", "+x", "-z", "+z"), names))
    for key in ("-y", "+y", "-x", "+x", "-z", "+z"):
        q = box(lo, hi, inward=True, skip=[k for k in faces if k != key])
        s.node(faces[key], q, mat)


def light_box(s, c, size, drop, radiance, housing_mat, name="light", flush=False):
    """A thin open-bottom housing (5 quads) whose bottom opening is an emitter facing down (like room.gltf).
    c = centre of the emitting face, size = (sx, sz), drop = housing height; flush: the housing's top touches the
    ceiling, so it is left out (4 quads)."""
    c = _v(c)
    hx, hz = size[0] / 2, size[1] / 2
    lo, hi = c - [hx, 0, hz], c + [hx, drop, hz]
    s.node(name + "_housing", box(lo, hi, skip=["-y", "+y"] if flush else ["-y"]), housing_mat)
    s.node(name, [rect(c, -Y, X, hz, hx)], s.emitter(name + "_emitter", radiance))


def scene_hall():
    """Large hall 20x6x12 m: four window emitters, two spots, pillars, a table, two sofas (~150 quads)."""
    s = Scene("hall")
    wall = s.diffuse("wall", (0.75, 0.75, 0.72))
    floor = s.diffuse("floor", (0.55, 0.5, 0.42))
    ceil = s.diffuse("ceiling", (0.8, 0.8, 0.8))
    pillar = s.diffuse("pillar", (0.7, 0.68, 0.62))
    wood = s.diffuse("wood", (0.6, 0.45, 0.3))
    sofa_a = s.diffuse("sofa_red", (0.75, 0.4, 0.3))
    sofa_b = s.diffuse("sofa_blue", (0.35, 0.45, 0.7))
    metal = s.diffuse("fixture", (0.5, 0.5, 0.5))
    win = s.emitter("window", (4.2, 4.6, 5.0))
    W, H, D = 10.0, 6.0, 6.0  # half width (x), height, half depth (z)
    s.node("floor", [rect((0, 0, 0), Y, Z, D, W)], floor)
    s.node("ceiling", [rect((0, H, 0), -Y, X, W, D)], ceil)
    # back wall z=-D facing +z with two windows; side walls with one window each; plain front wall
    back_holes = [(4.0, 7.0, 2.0, 4.5), (13.0, 16.0, 2.0, 4.5)]
    s.node("wall_back", wall_with_holes((-W, 0, -D), X, Y, Z, (2 * W, H), back_holes), wall)
    side_hole = [(4.5, 7.5, 2.0, 4.5)]
    s.node("wall_left", wall_with_holes((-W, 0, -D), Z, Y, X, (2 * D, H), side_hole), wall)
    s.node("wall_right", wall_with_holes((W, 0, -D), Z, Y, -X, (2 * D, H), side_hole), wall)
    s.node("wall_front", [rect((0, H / 2, D), -Z, X, W, H / 2)], wall)
    # windows fill the holes, in the wall plane, emitting into the hall
    wq = []
    for (u0, u1, v0, v1) in back_holes:
        wq.append(rect((-W + (u0 + u1) / 2, (v0 + v1) / 2, -D), Z, X, (u1 - u0) / 2, (v1 - v0) / 2))
    u0, u1, v0, v1 = side_hole[0]
    wq.append(rect((-W, (v0 + v1) / 2, -D + (u0 + u1) / 2), X, Z, (u1 - u0) / 2, (v1 - v0) / 2))
    wq.append(rect((W, (v0 + v1) / 2, -D + (u0 + u1) / 2), -X, Z, (u1 - u0) / 2, (v1 - v0) / 2))
    for i, q in enumerate(wq):
        s.node("window_%d" % i, [q], win)
    # pillars (4 sides each; top/bottom touch ceiling/floor)
    for i, (px, pz) in enumerate([(-4.5, -3.2), (4.5, -3.2), (-7, 1.0), (7, 1.0), (-8.5, -4.5), (8.5, -4.5)]):
        s.node("pillar_%d" % i, box((px - 0.3, 0, pz - 0.3), (px + 0.3, H, pz + 0.3), skip=["-y", "+y"]), pillar)
    # table (top + 4 legs), built around the origin and placed by a node transform
    tq = box((-1.2, 0.72, -0.6), (1.2, 0.78, 0.6))
    for lx in (-1.1, 1.0):
        for lz in (-0.5, 0.4):
            tq += box((lx, 0, lz), (lx + 0.1, 0.72, lz + 0.1), skip=["-y", "+y"])
    s.node("table", tq, wood, translation=(0.0, 0.0, -1.0), rotation=quat_y(10))

    def sofa(width):
        q = box((-width / 2, 0, -0.45), (width / 2, 0.45, 0.45), skip=["-y", "-x", "+x"])  # seat (sides under arms)
        q += box((-width / 2, 0.45, -0.45), (width / 2, 0.95, -0.25), skip=["-y"])  # back
        q += box((-width / 2 - 0.2, 0, -0.45), (-width / 2, 0.65, 0.45), skip=["-y"])  # arms
        q += box((width / 2, 0, -0.45), (width / 2 + 0.2, 0.65, 0.45), skip=["-y"])
        return q
    s.node("sofa_0", sofa(2.4), sofa_a, translation=(-3.2, 0.0, 0.3), rotation=quat_y(70))
    s.node("sofa_1", sofa(2.0), sofa_b, translation=(2.8, 0.0, 1.0), rotation=quat_y(-110))
    s.node("cabinet", box((-1.5, 0, -5.95), (1.5, 1.1, -5.45), skip=["-y"]), wood)
    s.node("coffee_table", box((-0.5, 0, -0.35), (0.5, 0.4, 0.35), skip=["-y"]), wood, translation=(-1.6, 0, 1.6),
           rotation=quat_y(-20))
    for i, x0 in enumerate((-9.9, 9.3)):  # benches along the side walls: seat + two slab legs
        q = box((x0, 0.42, -2.0), (x0 + 0.6, 0.48, 2.0))
        q += box((x0 + 0.05, 0, -1.9), (x0 + 0.55, 0.42, -1.8), skip=["-y", "+y"])
        q += box((x0 + 0.05, 0, 1.8), (x0 + 0.55, 0.42, 1.9), skip=["-y", "+y"])
        s.node("bench_%d" % i, q, wood)
    # spot fixtures on the ceiling (open-bottom cans) with the spots just below their openings
    targets = [(0.0, 0.78, -1.0), (-3.2, 0.45, 0.3)]
    for i, t in enumerate(targets):
        top = (t[0] + 0.6 * (i * 2 - 1), H, t[2] - 0.8)
        s.node("spot_can_%d" % i, box((top[0] - 0.15, H - 0.3, top[2] - 0.15), (top[0] + 0.15, H, top[2] + 0.15),
                                      skip=["-y", "+y"]), metal)
        s.spot("spot_%d" % i, (top[0], H - 0.31, top[2]), t, cd(40.0), 0.38, color=(1.0, 0.93, 0.8))
    s.camera((0.0, 1.7, 5.6), (0.0, 1.4, -2.0), yfov_deg=65)
    return s


def scene_mirror():
    """room.gltf-like room with a large floor-standing perfect mirror angled to show the lit room and a box."""
    s = Scene("mirror")
    white = s.diffuse("white", WHITE)
    room_shell(s, (-2.5, 0, -2.5), (2.5, 3, 2.5), white)
    light_box(s, (0, 2.5, -0.3), (1, 1), 0.05, (12, 11, 9.5), white)
    frame = s.diffuse("frame", (0.5, 0.5, 0.5))
    mir = s.mirror("mirror", (0.9, 0.9, 0.9))
    # mirror panel 2.0 x 2.4 m, 4 cm thick, standing on the floor near the back wall, turned towards the right
    w, h, t = 1.0, 2.4, 0.04
    glass = [rect((0, h / 2 + 0.05, t / 2), Z, X, w, h / 2)]
    s.node("mirror", glass, mir, translation=(-0.8, 0.0, -1.9), rotation=quat_y(30))
    s.node("mirror_frame", box((-w, 0.05, -t / 2), (w, h + 0.05, t / 2), skip=["+z", "-y"])
           + box((-0.8, 0, -0.4), (0.8, 0.05, 0.3)), frame, translation=(-0.8, 0.0, -1.9), rotation=quat_y(30))
    cube = s.diffuse("cube_green", (0.15, 0.6, 0.3))
    s.node("cube", box((-0.4, 0, -0.4), (0.4, 0.8, 0.4)), cube, translation=(1.5, 0.0, 0.2), rotation=quat_y(20))
    red = s.diffuse("cube_red", (0.7, 0.15, 0.08))
    s.node("cube_small", box((-0.25, 0, -0.25), (0.25, 0.5, 0.25)), red, translation=(1.0, 0.0, 1.6),
           rotation=quat_y(-15))
    s.camera((0.9, 1.5, 2.3), (-0.7, 1.1, -1.9), yfov_deg=60)
    return s


def scene_tiny_light():
    """Closed room lit only by a 5x5 cm emitter of radiance ~4000 hanging just under the ceiling."""
    s = Scene("tiny_light")
    white = s.diffuse("white", WHITE)
    room_shell(s, (-2, 0, -2), (2, 2.8, 2), white)
    light_box(s, (0.3, 2.6, -0.6), (0.05, 0.05), 0.03, (4000, 3800, 3400), s.diffuse("housing", (0.5, 0.5, 0.5)))
    s.node("rod", box((0.29, 2.63, -0.61), (0.31, 2.8, -0.59), skip=["-y", "+y"]), white)
    s.node("tall_box", box((-0.3, 0, -0.3), (0.3, 1.4, 0.3), skip=["-y"]), s.diffuse("blue", (0.3, 0.4, 0.7)),
           translation=(-0.8, 0, -0.9), rotation=quat_y(25))
    s.node("cube", box((-0.35, 0, -0.35), (0.35, 0.7, 0.35), skip=["-y"]), s.diffuse("red", (0.7, 0.2, 0.1)),
           translation=(0.9, 0, 0.1), rotation=quat_y(-20))
    s.camera((0, 1.4, 1.9), (0.0, 0.9, -2.0), yfov_deg=60)
    return s


def scene_thin_wall():
    """Two rooms sharing one zero-thickness partition (x=0) with a doorway at the back (z<-1.75). Room A (x<0) is
    lit by a wall panel facing the partition; room B (x>0), where the camera is, gets light only through the
    doorway, which is behind the camera. Floor and ceiling are single quads spanning both rooms (T-junctions with
    the partition). Light leaking through the partition or its seams shows up on room B's side of it."""
    s = Scene("thin_wall")
    white = s.diffuse("white", WHITE)
    H, D = 2.8, 3.0
    s.node("floor", [rect((0, 0, 0), Y, Z, D, 4.0)], white)
    s.node("ceiling", [rect((0, H, 0), -Y, X, 4.0, D)], white)
    s.node("wall_left", [rect((-4, H / 2, 0), X, Z, D, H / 2)], white)
    s.node("wall_right", [rect((4, H / 2, 0), -X, Z, D, H / 2)], white)
    s.node("wall_back", [rect((0, H / 2, -D), Z, X, 4.0, H / 2)], white)
    s.node("wall_front", [rect((0, H / 2, D), -Z, X, 4.0, H / 2)], white)
    # partition in the plane x=0, facing +x (room B); doorway z in [-2.85,-1.75], y in [0, 2.1]
    s.node("partition", wall_with_holes((0, 0, D), -Z, Y, X, (2 * D, H), [(4.75, 5.85, 0.0, 2.1)]), white)
    # room A's area light: a panel 1 cm in front of its far wall, facing the partition (lighting the partition's
    # room-A face directly) and, through the doorway, a patch of room B's far wall
    s.node("light", [rect((-3.99, 1.2, -2.3), X, Z, 0.55, 0.8)], s.emitter("light_emitter", (20, 19, 17)))
    s.node("cube_a", box((-0.4, 0, -0.4), (0.4, 0.8, 0.4), skip=["-y"]), s.diffuse("red", (0.7, 0.15, 0.08)),
           translation=(-2.2, 0, 0.5), rotation=quat_y(20))
    s.node("cube_b", box((-0.3, 0, -0.3), (0.3, 0.6, 0.3), skip=["-y"]), s.diffuse("green", (0.2, 0.6, 0.3)),
           translation=(1.6, 0, 2.0), rotation=quat_y(-10))
    s.camera((3.0, 1.6, -1.2), (0.0, 0.9, 1.8), yfov_deg=60)
    return s



def scene_thin_wall_top():
    """The thin-wall leak seen from above: two open-topped rooms side by side, separated by one zero-thickness
    partition (x=0, 2.5 m high). Room A (x<0) is lit by a downward emitter at 2 m; room B (x>0) gets no direct
    light and almost no indirect light (only what bounces over the partition). The camera looks down on both
    rooms, so screen tiles straddle the partition: a cache that reuses room-A points on room-B hemispheres
    (closest point per cell, no visibility test) brightens room B's floor along the wall."""
    s = Scene("thin_wall_top")
    white = s.diffuse("white", WHITE)
    H = 2.5
    s.node("floor", [rect((0, 0, 0), Y, Z, 2.0, 3.0)], white)
    s.node("wall_left", [rect((-3, H / 2, 0), X, Z, 2.0, H / 2)], white)
    s.node("wall_right", [rect((3, H / 2, 0), -X, Z, 2.0, H / 2)], white)
    s.node("wall_back", [rect((0, H / 2, -2), Z, X, 3.0, H / 2)], white)
    s.node("wall_front", [rect((0, H / 2, 2), -Z, X, 3.0, H / 2)], white)
    s.node("partition", [rect((0, H / 2, 0), X, Z, 2.0, H / 2)], white)
    s.node("light", [rect((-1.5, 2.0, 0), -Y, X, 0.5, 0.5)], s.emitter("light_emitter", (10, 10, 10)))
    s.node("cube_b", box((-0.3, 0, -0.3), (0.3, 0.6, 0.3), skip=["-y"]), s.diffuse("green", (0.2, 0.6, 0.3)),
           translation=(1.5, 0, 0.6), rotation=quat_y(-10))
    s.camera((0.37, 6.5, 0.6), (0.37, 0.0, -0.1), yfov_deg=40)  # the wall falls inside screen tiles
    return s

def scene_corners():
    """Room with tight gaps: box 2 cm from two walls, a low shelf 4 cm off the floor, a slot of 3 cm between two
    boxes, a box hovering 1 cm above the floor; ceiling area light."""
    s = Scene("corners")
    white = s.diffuse("white", WHITE)
    room_shell(s, (-2, 0, -2), (2, 2.6, 2), white)
    light_box(s, (0.2, 2.59, -0.2), (0.8, 0.8), 0.01, (10, 9.5, 8.5), white, flush=True)
    a = s.diffuse("orange", (0.75, 0.45, 0.2))
    b = s.diffuse("blue", (0.3, 0.4, 0.7))
    g = s.diffuse("grey", (0.6, 0.6, 0.6))
    s.node("box_corner", box((-1.98, 0, -1.98), (-1.38, 0.9, -1.38), skip=["-y"]), a)  # 2 cm from back+left
    s.node("box_wall", box((-0.9, 0, -1.98), (-0.1, 1.3, -1.6), skip=["-y"]), b)  # 2 cm from the back wall
    s.node("box_slot", box((-0.07, 0, -1.98), (0.6, 1.3, -1.6), skip=["-y"]), g)  # 3 cm slot next to box_wall
    # low shelf: a plank 4 cm above the floor on two blocks, against the right wall
    s.node("shelf", box((1.0, 0.04, -1.9), (1.98, 0.07, -0.6)) +
           box((1.05, 0, -1.85), (1.15, 0.04, -1.75), skip=["-y", "+y"]) +
           box((1.05, 0, -0.75), (1.15, 0.04, -0.65), skip=["-y", "+y"]), g)
    s.node("box_hover", box((-0.3, 0.01, -0.3), (0.3, 0.5, 0.3)), s.diffuse("red", (0.7, 0.15, 0.08)),
           translation=(-1.0, 0, 0.2), rotation=quat_y(35))
    s.camera((0.6, 1.4, 1.9), (0.0, 0.4, -1.6), yfov_deg=62)
    return s


def scene_point_light():
    """room.gltf-like room lit by a single KHR_lights_punctual point light (no emissive geometry)."""
    s = Scene("point_light")
    white = s.diffuse("white", WHITE)
    room_shell(s, (-2.5, 0, -2.5), (2.5, 3, 2.5), white)
    s.node("cube", box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)), s.diffuse("cube_red", (0.7, 0.15, 0.08)),
           translation=(0.7, 0.5, -0.6), rotation=quat_y(30))
    s.node("tall_box", box((-0.3, 0, -0.3), (0.3, 1.6, 0.3), skip=["-y"]), s.diffuse("blue", (0.3, 0.4, 0.7)),
           translation=(-1.2, 0, -1.2), rotation=quat_y(-20))
    s.point("point", (0.2, 2.3, 0.2), cd(8.0), color=(1.0, 0.92, 0.8))
    s.camera((0, 1.5, 2.4), (0, 1.2, -2.5), yfov_deg=60)
    return s


def scene_tiny():
    """16x16 smoke-test scene: floor, back wall and a one-sided emitter facing down (3 quads)."""
    s = Scene("tiny", resolution=(16, 16))
    s.node("floor", [rect((0, 0, 0), Y, Z, 1.0, 1.0)], s.diffuse("floor", (0.6, 0.6, 0.6)))
    s.node("wall", [rect((0, 1.0, -1.0), Z, X, 1.0, 1.0)], s.diffuse("wall", (0.7, 0.5, 0.3)))
    s.node("light", [rect((0, 1.5, 0), -Y, X, 0.3, 0.3)], s.emitter("light_emitter", (5, 5, 5)))
    s.camera((0, 0.9, 2.5), (0, 0.6, 0), yfov_deg=50)
    return s


SCENES = {"hall": scene_hall, "mirror": scene_mirror, "tiny_light": scene_tiny_light, "thin_wall": scene_thin_wall, "thin_wall_top": scene_thin_wall_top,
          "corners": scene_corners, "point_light": scene_point_light, "tiny": scene_tiny}

# ------------------------------------------------------------------------------------------ preview


def write_png(path, rgb8):
    h, w, _ = rgb8.shape
    raw = b"".join(b"\x00" + rgb8[y].tobytes() for y in range(h))

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def preview(path, out_png, spp, scale=2):
    sys.path.insert(0, HERE)
    import evalcommon as ec
    if not getattr(preview, "variant", None):
        preview.variant = ec.set_variant()
    img = ec.render(ec.load_mitsuba_scene(path, spp=spp), spp, seed=0)
    ldr = (ec.tonemap(img, img) * 255 + 0.5).astype(np.uint8)
    ldr = ldr.repeat(scale, 0).repeat(scale, 1)
    write_png(out_png, ldr)
    return img


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="*", default=list(SCENES))
    ap.add_argument("--out", default=OUT_DIR)
    ap.add_argument("--preview", default=None, help="directory for tone-mapped PNG previews (needs mitsuba)")
    ap.add_argument("--spp", type=int, default=64, help="preview spp")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for name in args.scenes:
        s = SCENES[name]()
        path = os.path.join(args.out, name + ".gltf")
        with open(path, "w") as f:
            json.dump(s.gltf(), f, indent=1)
            f.write("\n")
        msg = "%-12s %4d polygons %2d lights  -> %s" % (name, s.polygons, len(s.lights), path)
        if args.preview:
            os.makedirs(args.preview, exist_ok=True)
            img = preview(path, os.path.join(args.preview, name + ".png"), args.spp, scale=1 if s.resolution[0] > 64
                          else 8)
            msg += "   preview mean %.4f max %.4g" % (img.mean(), img.max())
        print(msg, flush=True)


if __name__ == "__main__":
    main()
