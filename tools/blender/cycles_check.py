"""Renders the example Blender scene with Cycles, so hemifarm's reading of Blender's units can be
checked against Blender's own renderer (docs/blender.md, "Units").

    python3 tools/blender/cycles_check.py /tmp/cycles.exr 64
    hemifarm render tests/scenes/blender/blender_room.glb -o /tmp/hemifarm.exr --spp 256
    hemifarm compare /tmp/hemifarm.exr /tmp/cycles.exr

The scene is rebuilt by make_blender_room.py (exported to a scratch .glb), then rendered by
Cycles at the extras' 160 × 120 with nothing that would bias the comparison: no denoising, no
clamping, no caustics blur, path depth 64 like hemifarm's default. Expected differences: the
Principled BSDF's specular layer and the glossy metal sphere (hemifarm is Lambertian) and the
spot's soft edge (hemifarm cuts it hard). A unit error would show as a factor of 683 or 4π.
"""

import runpy
import sys
import tempfile
from pathlib import Path

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("cycles.exr")
samples = int(sys.argv[2]) if len(sys.argv) > 2 else 256
here = Path(__file__).resolve().parent
scratch = Path(tempfile.mkdtemp()) / "scratch.glb"
sys.argv = [str(here / "make_blender_room.py"), str(scratch)]
runpy.run_path(str(here / "make_blender_room.py"), run_name="__main__")

import bpy  # noqa: E402

scene = bpy.context.scene
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = samples
scene.cycles.use_adaptive_sampling = False
scene.cycles.use_denoising = False
scene.cycles.sample_clamp_direct = 0.0
scene.cycles.sample_clamp_indirect = 0.0
scene.cycles.blur_glossy = 0.0
scene.cycles.caustics_reflective = True
scene.cycles.caustics_refractive = True
for attr in ["max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces", "transparent_max_bounces"]:
    setattr(scene.cycles, attr, 64)
# Point lamps as points (glTF's punctual lights have no radius).
for light in bpy.data.lights:
    if hasattr(light, "shadow_soft_size"):
        light.shadow_soft_size = 0.0
# The world: black, as the extras' background_radiance.
world = bpy.data.worlds.new("Black")
world.color = (0.0, 0.0, 0.0)
scene.world = world
scene.render.resolution_x, scene.render.resolution_y = 160, 120
scene.render.resolution_percentage = 100
scene.render.film_transparent = False
scene.view_settings.view_transform = "Standard"
scene.view_settings.exposure = 0.0
scene.render.image_settings.file_format = "OPEN_EXR"
scene.render.image_settings.color_depth = "32"
scene.render.image_settings.exr_codec = "ZIP"
scene.render.filepath = str(out)
bpy.ops.render.render(write_still=True)
print(f"wrote {out} ({samples} spp, Cycles, Blender {bpy.app.version_string})")
