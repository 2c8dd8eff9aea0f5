"""The add-on, headless, against a real farm (run by tests/tests/farm_blender.rs):

    python3 tools/blender/test_addon.py --server URL --zip hemifarm_addon.zip --hemifarm BIN --work DIR

Builds the example room (make_blender_room.py), installs the add-on from its zip, submits the
scene from the panel's operator at 25 % of its 320 × 240 resolution, refreshes until the job is
done, and checks that the EXR was loaded into Blender as a (multilayer) image whose bytes are
exactly `hemifarm render` of the very .glb the add-on exported (the farm is bit-identical to
a local render). Then the same for a frame range of the scene, animated: each frame's EXR,
loaded as an image sequence, equals `hemifarm render --frames`. Last, a farm that cannot be
reached is reported as an error, not a crash.
Exits non-zero (an AssertionError) on any failure.
"""

import argparse
import os
import runpy
import subprocess
import sys
import time
from pathlib import Path

ap = argparse.ArgumentParser()
ap.add_argument("--server", required=True)
ap.add_argument("--zip", required=True)
ap.add_argument("--hemifarm", required=True)
ap.add_argument("--work", required=True)
args = ap.parse_args()
work = Path(args.work)
work.mkdir(parents=True, exist_ok=True)
here = Path(__file__).resolve().parent

# The example room, built in this process's Blender (it also writes a .glb we do not use).
sys.argv = [str(here / "make_blender_room.py"), str(work / "room_example.glb")]
runpy.run_path(str(here / "make_blender_room.py"), run_name="__main__")

import bpy  # noqa: E402

scene = bpy.context.scene
scene.render.resolution_percentage = 25  # 320 × 240 → 80 × 60

assert bpy.ops.preferences.addon_install(filepath=args.zip, overwrite=True) == {"FINISHED"}
bpy.ops.preferences.addon_enable(module="hemifarm_addon")
prefs = bpy.context.preferences.addons["hemifarm_addon"].preferences
prefs.server = args.server
props = scene.hemifarm
props.spp = 2
props.method = "path"

exported = work / "scene.glb"
assert bpy.ops.hemifarm.submit(keep_scene=str(exported)) == {"FINISHED"}
assert props.job_id and props.state in ("queued", "running"), (props.job_id, props.state)
print(f"submitted job {props.job_id} ({props.message})")

deadline = time.monotonic() + 300
while props.state not in ("done", "failed", "canceled"):
    assert time.monotonic() < deadline, f"job {props.job_id} still {props.state} ({props.message})"
    time.sleep(0.5)
    assert bpy.ops.hemifarm.refresh() == {"FINISHED"}
assert props.state == "done", (props.state, props.message)
assert abs(props.progress - 1.0) < 1e-9, props.progress
assert props.message.startswith("6/6 tiles"), props.message  # 80 × 60 in 32-pixel tiles: 3 × 2

image = bpy.data.images[props.image]
assert image.filepath.endswith(props.job_id + ".exr"), image.filepath
# hemifarm's EXR has R, G, B and the denoiser's albedo.* / normal.* and samples channels, so
# Blender reads it as a multilayer EXR (its passes are picked in the Image Editor; Python gets
# no `pixels` of a multilayer image without a render). Asking for the pixels makes Blender
# open the file, and then it tells.
image.pixels[:]
assert image.type == "MULTILAYER", image.type

# Bit-identical to `hemifarm render` of the scene the add-on exported, at the same settings.
local = work / "local.exr"
subprocess.run(
    [args.hemifarm, "render", str(exported), "-o", str(local), "--width", "80", "--height", "60", "--spp", "2", "--method", "path", "--quiet"],
    check=True,
)
farm_bytes = Path(bpy.path.abspath(image.filepath)).read_bytes()
assert farm_bytes == local.read_bytes(), "the farm's EXR differs from hemifarm render of the exported scene"

# A frame range of an animated scene: one EXR per frame, loaded as an image sequence, each
# bit-identical to `hemifarm render --frames`.
def wait_done():
    deadline = time.monotonic() + 300
    while props.state not in ("done", "failed", "canceled"):
        assert time.monotonic() < deadline, f"job {props.job_id} still {props.state} ({props.message})"
        time.sleep(0.5)
        assert bpy.ops.hemifarm.refresh() == {"FINISHED"}
    assert props.state == "done", (props.state, props.message)


cube = next(o for o in scene.objects if o.type == "MESH" and o.name.startswith("Cube"))
cube.keyframe_insert("location", frame=1)
cube.location.x += 0.5
cube.keyframe_insert("location", frame=2)
scene.frame_start, scene.frame_end = 1, 2
scene.render.resolution_percentage = 10  # 32 × 24
props.use_frame_range = True
animated_glb = work / "animated.glb"
assert bpy.ops.hemifarm.submit(keep_scene=str(animated_glb)) == {"FINISHED"}
wait_done()
sequence = bpy.data.images[props.image]
assert sequence.source == "SEQUENCE", sequence.source
subprocess.run(
    [args.hemifarm, "render", str(animated_glb), "-o", str(work / "local_####.exr"), "--frames", "1-2", "--fps", "24"]
    + ["--width", "32", "--height", "24", "--spp", "2", "--method", "path", "--quiet"],
    check=True,
)
folder = Path(bpy.path.abspath(sequence.filepath)).parent
for f in (1, 2):
    got = (folder / f"frame_{f:04d}.exr").read_bytes()
    assert got == (work / f"local_{f:04d}.exr").read_bytes(), f"frame {f} differs from hemifarm render --frames"
assert (folder / "frame_0001.exr").read_bytes() != (folder / "frame_0002.exr").read_bytes(), "the cube did not move"

# An unreachable farm: the operator reports an error and leaves the last job as it was.
prefs.server = "http://127.0.0.1:9"
job = props.job_id
try:
    result = bpy.ops.hemifarm.submit()
except RuntimeError as e:  # background mode raises an operator's ERROR report
    assert "cannot reach the farm" in str(e), e
else:
    assert result == {"CANCELLED"}, result
assert props.job_id == job

print(f"add-on OK: {image.name!r} and the sequence {sequence.name!r} loaded, bit-identical to hemifarm render")
sys.stdout.flush()
# bpy 4.2 as a module can crash while the interpreter shuts down; the verdict is in already.
os._exit(0)
