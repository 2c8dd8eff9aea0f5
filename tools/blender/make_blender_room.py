"""Builds tests/scenes/blender/blender_room.glb with Blender's own glTF exporter.

    pip install bpy            # Blender as a Python module (bpy 5.0 was used)
    python3 tools/blender/make_blender_room.py [OUT.glb]

The scene is what an artist would make in a few minutes: a 4 × 4 × 3 m room (walls facing
inward), a bevelled cube (the Bevel modifier is applied by the exporter), a metal sphere, an
emissive ceiling panel (Principled BSDF emission, strength 8), a 150 W point light, a 300 W
spot light with Blender's default blend, and a sun. The exporter options are the ones
docs/blender.md recommends. Three things in it are deliberately unsupported by hemifarm, so
that the test can check the loader names them: the sun (directional), the spot's soft edge,
and the sphere's metallic-but-rough material.
"""

import math
import sys
from pathlib import Path

import bpy
import bmesh  # noqa: E402  (bmesh exists only once bpy is imported)

OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[2] / "tests/scenes/blender/blender_room.glb"

bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.resolution_x = 320
scene.render.resolution_y = 240
# hemifarm reads scenes[0].extras (exported from the scene's custom properties).
scene["resolution"] = [160, 120]
scene["background_radiance"] = [0.0, 0.0, 0.0]


def material(name, color, roughness=1.0, metallic=0.0, emission=None, strength=0.0):
    m = bpy.data.materials.new(name)
    m.use_nodes = True  # still needed by bpy 5.0 for a node tree
    bsdf = m.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Metallic"].default_value = metallic
    if emission is not None:
        bsdf.inputs["Emission Color"].default_value = (*emission, 1.0)
        bsdf.inputs["Emission Strength"].default_value = strength
    return m


def box(name, size, location, inward=False):
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    bmesh.ops.scale(bm, vec=size, verts=bm.verts)
    if inward:
        bmesh.ops.reverse_faces(bm, faces=bm.faces)
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    scene.collection.objects.link(obj)
    return obj


# The room: floor at z = 0, ceiling at z = 3 (Blender is Z-up; the exporter writes +Y up).
room = box("Room", (4.0, 4.0, 3.0), (0.0, 0.0, 1.5), inward=True)
room.data.materials.append(material("Walls", (0.8, 0.8, 0.8)))

cube = box("Cube", (0.8, 0.8, 0.8), (0.4, 0.5, 0.4))
cube.rotation_euler = (0.0, 0.0, math.radians(25.0))
cube.data.materials.append(material("Red", (0.7, 0.12, 0.08), roughness=0.6))
bevel = cube.modifiers.new("Bevel", "BEVEL")
bevel.width = 0.05
bevel.segments = 2

bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=0.35, location=(-0.8, 0.3, 0.35))
sphere = bpy.context.active_object
sphere.name = "MetalSphere"
sphere.data.materials.append(material("BrushedMetal", (0.9, 0.9, 0.9), roughness=0.35, metallic=1.0))

# The ceiling panel: a 1 × 1 m plane just below the ceiling, facing down.
bpy.ops.mesh.primitive_plane_add(size=1.0, location=(0.0, 0.4, 2.98))
panel = bpy.context.active_object
panel.name = "CeilingPanel"
panel.rotation_euler = (math.pi, 0.0, 0.0)
panel.data.materials.append(material("PanelEmission", (0.0, 0.0, 0.0), emission=(1.0, 0.95, 0.85), strength=8.0))


def lamp(name, kind, energy, location, rotation=(0.0, 0.0, 0.0), color=(1.0, 1.0, 1.0)):
    data = bpy.data.lights.new(name, type=kind)
    data.energy = energy
    data.color = color
    obj = bpy.data.objects.new(name, data)
    obj.location = location
    obj.rotation_euler = rotation
    scene.collection.objects.link(obj)
    return obj


lamp("PointLamp", "POINT", 150.0, (-1.2, -0.8, 2.2), color=(1.0, 0.9, 0.8))
spot = lamp("SpotLamp", "SPOT", 300.0, (1.4, -1.4, 2.6), rotation=(math.radians(35.0), 0.0, math.radians(45.0)))
spot.data.spot_size = math.radians(50.0)  # Blender's default spot_blend 0.15 gives a soft edge
lamp("Sun", "SUN", 3.0, (0.0, 0.0, 5.0))

cam_data = bpy.data.cameras.new("Camera")
cam_data.lens = 24.0
cam = bpy.data.objects.new("Camera", cam_data)
cam.location = (0.0, -1.85, 1.4)
cam.rotation_euler = (math.radians(82.0), 0.0, 0.0)
scene.collection.objects.link(cam)
scene.camera = cam

OUT.parent.mkdir(parents=True, exist_ok=True)
bpy.ops.export_scene.gltf(
    filepath=str(OUT),
    export_format="GLB",
    export_yup=True,                                  # +Y up, as glTF requires
    export_apply=True,                                # apply modifiers (the cube's bevel)
    export_lights=True,                               # "Punctual Lights"
    export_import_convert_lighting_mode="SPEC",       # "Standard": W → cd with 683 lm/W
    export_cameras=True,
    export_extras=True,                               # scene custom properties → scenes[0].extras
    export_materials="EXPORT",
    export_image_format="NONE",                       # no textures needed
    export_texcoords=False,
    export_normals=True,
    export_animations=False,
)
print(f"wrote {OUT} ({OUT.stat().st_size} bytes) with Blender {bpy.app.version_string}")
