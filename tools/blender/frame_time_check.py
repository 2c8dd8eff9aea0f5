"""Which glTF time Blender's exporter gives a Blender frame (docs/blender.md, "The add-on"):

    python3 tools/blender/frame_time_check.py

Keys the default cube at frames 5 and 20 of a 24 fps scene, exports it with animation and
prints the animation's first and last key times: 5/24 = 0.2083 and 20/24 = 0.8333 s, i.e.
Blender's frame f is glTF time f / fps, which is hemifarm's frame f.
"""

import json
import os
import struct
import sys
import tempfile

import bpy

bpy.ops.wm.read_factory_settings(use_empty=False)
scene = bpy.context.scene
scene.frame_start, scene.frame_end = 5, 20
cube = bpy.data.objects["Cube"]
cube.location = (0, 0, 0)
cube.keyframe_insert("location", frame=5)
cube.location = (3, 0, 0)
cube.keyframe_insert("location", frame=20)
path = os.path.join(tempfile.mkdtemp(), "frame_time.glb")
bpy.ops.export_scene.gltf(filepath=path, export_format="GLB", export_animations=True)
data = open(path, "rb").read()
json_len = struct.unpack("<I", data[12:16])[0]
gltf = json.loads(data[20 : 20 + json_len])
for anim in gltf["animations"]:
    for sampler in anim["samplers"]:
        acc = gltf["accessors"][sampler["input"]]
        print(f"fps {scene.render.fps}: keys from {acc['min'][0]:.4f} s to {acc['max'][0]:.4f} s")
sys.stdout.flush()
os._exit(0)  # bpy 4.2 as a module can crash at interpreter exit
