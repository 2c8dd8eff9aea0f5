#!/usr/bin/env python3
"""Writes the animated test scenes from room.gltf (run from this folder: python3 make_animated.py).

- room_camera_move.gltf: the room with its camera moving through it over 2 s (frames 0-48 at
  24 fps): LINEAR translation and LINEAR (slerped) rotation keys at 0, 1 and 2 s.
- room_moving_cube.gltf: the room's camera kept still and its cube moving across the floor:
  CUBICSPLINE translation (zero tangents at the ends, so it eases in and out), LINEAR rotation
  about y, STEP scale (the cube is 0.8 m wide for the middle second).
- room_moving_light.gltf: the room's camera and geometry kept still and a KHR_lights_punctual
  point light (beside the room's ceiling light) carried across the room under the ceiling by a
  LINEAR node translation: the moving light's shading and shadows change every frame while
  nothing moves in the image itself (issue 22's flicker and ghosting measurement).

Only the animation buffer is new; every other part of room.gltf is kept as written.
"""
import base64
import json
import math
import struct


def quat_y_then_x(yaw_deg, pitch_deg):
    """q = yaw about y times pitch about x, as glTF's (x, y, z, w)."""
    y, p = math.radians(yaw_deg) / 2, math.radians(pitch_deg) / 2
    qy = (0.0, math.sin(y), 0.0, math.cos(y))
    qx = (math.sin(p), 0.0, 0.0, math.cos(p))
    ax, ay, az, aw = qy
    bx, by, bz, bw = qx
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def add_animation(g, name, channels):
    """channels: (node, path, interpolation, times, values as lists of tuples)."""
    blob = b""
    buffer = len(g["buffers"])
    anim = {"name": name, "channels": [], "samplers": []}
    for node, path, interp, times, values in channels:
        for data, typ, count in ((times, "SCALAR", len(times)), (values, "VEC4" if path == "rotation" else "VEC3", len(values))):
            flat = [x for v in data for x in (v if isinstance(v, tuple) else (v,))]
            raw = struct.pack("<%df" % len(flat), *flat)
            g["bufferViews"].append({"buffer": buffer, "byteOffset": len(blob), "byteLength": len(raw)})
            acc = {"bufferView": len(g["bufferViews"]) - 1, "componentType": 5126, "count": count, "type": typ}
            if typ == "SCALAR":
                acc["min"], acc["max"] = [min(data)], [max(data)]
            g["accessors"].append(acc)
            blob += raw
        n = len(g["accessors"])
        anim["samplers"].append({"input": n - 2, "output": n - 1, "interpolation": interp})
        anim["channels"].append({"sampler": len(anim["samplers"]) - 1, "target": {"node": node, "path": path}})
    g["buffers"].append({"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()})
    g.setdefault("animations", []).append(anim)


def base():
    g = json.load(open("room.gltf"))
    g["asset"]["generator"] = "tests/scenes/make_animated.py from room.gltf"
    extras = g["scenes"][0]["extras"]
    extras["fps"] = 24
    # The still room's expected mean radiance does not hold for other frames.
    extras.pop("expected_mean_radiance", None)
    return g


def camera_move():
    g = base()
    g["scenes"][0]["name"] = "room_camera_move"
    cam = next(i for i, n in enumerate(g["nodes"]) if n.get("camera") is not None)
    del g["nodes"][cam]["matrix"]
    times = [0.0, 1.0, 2.0]
    # Start where room.gltf's camera stands (pitch −4.085° there), walk in, turn toward the cube,
    # then cross to the right and look back to the left wall.
    translations = [(0.0, 1.5, 2.4), (-1.0, 1.4, 1.4), (1.2, 1.2, 0.8)]
    rotations = [quat_y_then_x(0.0, -4.085), quat_y_then_x(-40.0, -10.0), quat_y_then_x(36.0, -6.0)]
    add_animation(g, "camera_move", [
        (cam, "translation", "LINEAR", times, translations),
        (cam, "rotation", "LINEAR", times, rotations),
    ])
    return g


def moving_cube():
    g = base()
    g["scenes"][0]["name"] = "room_moving_cube"
    cube = next(i for i, n in enumerate(g["nodes"]) if n.get("name") == "cube")
    times = [0.0, 1.0, 2.0]
    zero = (0.0, 0.0, 0.0)
    # CUBICSPLINE output per key: in-tangent, value, out-tangent.
    keys = [(0.7, 0.5, -0.6), (-0.2, 0.5, -0.1), (-1.0, 0.5, -1.0)]
    mid_tangent = (-0.85, 0.0, -0.2)
    translation = [zero, keys[0], zero, mid_tangent, keys[1], mid_tangent, zero, keys[2], zero]
    rotation = [quat_y_then_x(30.0, 0.0), quat_y_then_x(100.0, 0.0), quat_y_then_x(170.0, 0.0)]
    scale = [(1.0, 1.0, 1.0), (0.8, 0.8, 0.8), (1.0, 1.0, 1.0)]
    add_animation(g, "cube_move", [
        (cube, "translation", "CUBICSPLINE", times, translation),
        (cube, "rotation", "LINEAR", times, rotation),
        (cube, "scale", "STEP", times, scale),
    ])
    return g


def moving_light():
    g = base()
    g["scenes"][0]["name"] = "room_moving_light"
    g.setdefault("extensionsUsed", []).append("KHR_lights_punctual")
    # Warm, about as bright as point_light.gltf's: it visibly moves the room's shading.
    g.setdefault("extensions", {})["KHR_lights_punctual"] = {
        "lights": [{"name": "moving", "type": "point", "color": [1.0, 0.85, 0.7], "intensity": 2000.0}]}
    g["nodes"].append({"name": "moving_light", "translation": [-1.2, 2.2, -1.0],
                       "extensions": {"KHR_lights_punctual": {"light": 0}}})
    node = len(g["nodes"]) - 1
    g["scenes"][0]["nodes"].append(node)
    times = [0.0, 1.0, 2.0]
    add_animation(g, "light_move", [
        (node, "translation", "LINEAR", times, [(-1.2, 2.2, -1.0), (0.2, 2.0, 0.4), (1.3, 2.2, -0.8)]),
    ])
    return g


for fname, g in (("room_camera_move.gltf", camera_move()), ("room_moving_cube.gltf", moving_cube()),
                 ("room_moving_light.gltf", moving_light())):
    with open(fname, "w") as f:
        json.dump(g, f, indent=1)
        f.write("\n")
    print("wrote", fname)
