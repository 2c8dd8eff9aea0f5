"""Builds tests/scenes/blender/blender_textured.glb with Blender's own glTF exporter.

    pip install bpy            # Blender as a Python module (bpy 5.0 was used)
    python3 tools/blender/make_blender_textured.py [OUT.glb]

A small textured interior, everything an artist would set up in the material editor and
nothing hand-edited in the file: a 4 x 4 x 3 m room of separate wall planes (facing inward)
with
* a checker floor (PNG image texture, Repeat: glTF REPEAT, UVs over 0..3 so it tiles),
* a plank left wall (JPEG image texture, Mirror: glTF MIRRORED_REPEAT),
* a clapboard back wall with a tangent-space normal map (Normal Map node on a Non-Color PNG;
  TANGENT exported): boards tilted up toward the light, so a flipped green channel darkens it,
* a smooth-shaded torus (Shade Smooth: interpolated NORMAL),
* an alpha-clipped fence card (RGBA PNG, Closest, Extend: glTF NEAREST, CLAMP_TO_EDGE; Alpha
  through Math Less Than 0.5 and 1 - x, Blender's Alpha Clip setup: glTF alphaMode MASK) that
  casts a cut-out shadow,
* a 1 x 1 m emissive ceiling panel (strength 10) and a 60 W point lamp, a camera, and the
  scene custom property resolution = [256, 256] (scenes[0].extras).
The images are computed here (no randomness), written by Blender's PNG / JPEG writers and
embedded byte for byte by the exporter. Exporter options as docs/blender.md recommends.
"""

import math
import shutil
import sys
import tempfile
from pathlib import Path

import bpy

OUT = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[2] / "tests/scenes/blender/blender_textured.glb"
TMP = Path(tempfile.mkdtemp(prefix="blender_textured_"))

bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.resolution_x = 256  # square: the exported camera's aspectRatio is 1
scene.render.resolution_y = 256
scene["resolution"] = [256, 256]
scene["background_radiance"] = [0.0, 0.0, 0.0]


# ---------------------------------------------------------------------------------- images


def image(name, w, h, texel, fmt="PNG", non_color=False):
    """An image file written by Blender from texel(x, y) -> (r, g, b, a) in [0, 1] (x right,
    y up from the bottom row, Blender's order), loaded back and packed, so the exporter embeds
    the encoded bytes unchanged."""
    im = bpy.data.images.new(name, w, h, alpha=True)
    px = []
    for y in range(h):
        for x in range(w):
            px.extend(texel(x, y))
    im.pixels.foreach_set(px)
    path = TMP / (name + (".png" if fmt == "PNG" else ".jpg"))
    im.filepath_raw = str(path)
    im.file_format = fmt
    if fmt == "JPEG":
        im.save(quality=92)
    else:
        im.save()
    bpy.data.images.remove(im)
    im = bpy.data.images.load(str(path))
    im.name = name
    if non_color:
        im.colorspace_settings.name = "Non-Color"
    im.pack()
    return im


def checker(x, y):
    on = ((x // 8) + (y // 8)) % 2 == 0
    return (0.85, 0.82, 0.75, 1.0) if on else (0.25, 0.3, 0.35, 1.0)


def planks(x, y):
    # Warm vertical planks with a smooth grain; sRGB-encoded values.
    plank = x // 16
    grain = 0.5 + 0.5 * math.sin(y * 0.21 + 3.0 * plank + 0.8 * math.sin(x * 0.4))
    base = 0.45 + 0.12 * ((plank * 7) % 3) / 2.0
    edge = 0.7 if x % 16 == 0 else 1.0
    return (edge * (base + 0.15 * grain), edge * (0.6 * base + 0.08 * grain), edge * 0.35 * base, 1.0)


BOARD = 16  # texels per clapboard, vertically
UP, DOWN = math.radians(14.0), math.radians(-22.0)


def clapboards(x, y):
    # Tangent-space normal (+X right, +Y up in the image, +Z out), encoded (n + 1) / 2: most of
    # each board tilts up, its lower lip tilts down; a gentle left-right ripple uses +X.
    t = (y % BOARD) / BOARD
    a = UP if t >= 0.3 else DOWN
    b = math.radians(8.0) * math.sin(2.0 * math.pi * x / 32.0)
    n = (math.sin(b), math.sin(a) * math.cos(b), math.cos(a) * math.cos(b))
    return (0.5 + 0.5 * n[0], 0.5 + 0.5 * n[1], 0.5 + 0.5 * n[2], 1.0)


def fence(x, y):
    # A perforated screen: a round hole (alpha 0) in every 8 x 8 cell, and a solid border row
    # and column that CLAMP_TO_EDGE stretches into a frame where the UVs leave [0, 1].
    if x in (0, 63) or y in (0, 63):
        return (0.55, 0.35, 0.2, 1.0)
    cx, cy = x % 8 - 3.5, y % 8 - 3.5
    if cx * cx + cy * cy < 7.0:
        return (0.2, 0.6, 0.2, 0.0)
    return (0.9, 0.85, 0.7, 1.0)


# ---------------------------------------------------------------------------------- materials


def principled(name, color=(0.8, 0.8, 0.8)):
    m = bpy.data.materials.new(name)
    m.use_nodes = True  # still needed by bpy 5.0 for a node tree
    bsdf = m.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    return m, bsdf


def textured(name, img, extension="REPEAT", interpolation="Linear"):
    m, bsdf = principled(name)
    nt = m.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    tex.extension = extension
    tex.interpolation = interpolation
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return m, bsdf, tex


def normal_mapped(name, color, img):
    m, bsdf = principled(name, color)
    nt = m.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = img
    nmap = nt.nodes.new("ShaderNodeNormalMap")  # tangent space, the active UV map
    nmap.inputs["Strength"].default_value = 1.0
    nt.links.new(tex.outputs["Color"], nmap.inputs["Color"])
    nt.links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
    return m


def alpha_clipped(name, img, cutoff=0.5):
    m, bsdf, tex = textured(name, img, extension="EXTEND", interpolation="Closest")
    nt = m.node_tree
    # Blender's Alpha Clip: alpha = 1 - (alpha < cutoff); the exporter reads it as MASK.
    less = nt.nodes.new("ShaderNodeMath")
    less.operation = "LESS_THAN"
    less.inputs[1].default_value = cutoff
    one_minus = nt.nodes.new("ShaderNodeMath")
    one_minus.operation = "SUBTRACT"
    one_minus.inputs[0].default_value = 1.0
    nt.links.new(tex.outputs["Alpha"], less.inputs[0])
    nt.links.new(less.outputs["Value"], one_minus.inputs[1])
    nt.links.new(one_minus.outputs["Value"], bsdf.inputs["Alpha"])
    return m


def emissive(name, color, strength):
    m, bsdf = principled(name, (0.0, 0.0, 0.0))
    bsdf.inputs["Emission Color"].default_value = (*color, 1.0)
    bsdf.inputs["Emission Strength"].default_value = strength
    return m


# ---------------------------------------------------------------------------------- geometry


def quad(name, corners, material, uv=((0, 0), (1, 0), (1, 1), (0, 1))):
    """One quad, corners counter-clockwise seen from its front, UVs in Blender's convention."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(c) for c in corners], [], [(0, 1, 2, 3)])
    layer = mesh.uv_layers.new(name="UVMap")
    for loop, t in zip(mesh.loops, uv):
        layer.data[loop.index].uv = t
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    scene.collection.objects.link(obj)
    return obj


X, Y, Z = 2.0, 2.0, 3.0  # the room spans [-X, X] x [-Y, Y] x [0, Z]
grey, _ = principled("Plaster", (0.75, 0.75, 0.75))
floor_m, _, _ = textured("CheckerFloor", image("checker", 64, 64, checker))
planks_m, _, _ = textured("PlankWall", image("planks", 128, 128, planks, fmt="JPEG"), extension="MIRROR")
clap_m = normal_mapped("Clapboards", (0.7, 0.72, 0.78), image("clapboards", 64, 64, clapboards, non_color=True))

quad("Floor", [(-X, -Y, 0), (X, -Y, 0), (X, Y, 0), (-X, Y, 0)], floor_m, uv=((0, 0), (3, 0), (3, 3), (0, 3)))
quad("Ceiling", [(-X, -Y, Z), (-X, Y, Z), (X, Y, Z), (X, -Y, Z)], grey)
# Seen from inside, each wall's u runs to the right and v up (unmirrored: TANGENT.w = +1).
quad("BackWall", [(-X, Y, 0), (X, Y, 0), (X, Y, Z), (-X, Y, Z)], clap_m, uv=((0, 0), (4, 0), (4, 3), (0, 3)))
quad("FrontWall", [(X, -Y, 0), (-X, -Y, 0), (-X, -Y, Z), (X, -Y, Z)], grey)
quad("RightWall", [(X, Y, 0), (X, -Y, 0), (X, -Y, Z), (X, Y, Z)], grey)
quad("LeftWall", [(-X, -Y, 0), (-X, Y, 0), (-X, Y, Z), (-X, -Y, Z)], planks_m, uv=((0, 0), (3, 0), (3, 2.2), (0, 2.2)))

bpy.ops.mesh.primitive_torus_add(major_segments=48, minor_segments=16, major_radius=0.42, minor_radius=0.16,
                                 location=(0.75, 0.7, 0.16))
torus = bpy.context.active_object
torus.name = "Torus"
bpy.ops.object.shade_smooth()
torus.data.materials.append(principled("BlueGlaze", (0.15, 0.35, 0.75))[0])

# The fence card: 1.1 x 1.1 m, standing on the floor, turned 20 degrees toward the camera;
# UVs -0.08..1.08 so the clamped border shows as a frame.
card = quad("FenceCard", [(-0.55, 0, 0), (0.55, 0, 0), (0.55, 0, 1.1), (-0.55, 0, 1.1)],
            alpha_clipped("Fence", image("fence", 64, 64, fence)),
            uv=((-0.08, -0.08), (1.08, -0.08), (1.08, 1.08), (-0.08, 1.08)))
card.location = (-0.8, -0.1, 0.0)
card.rotation_euler = (0.0, 0.0, math.radians(-20.0))

panel = quad("CeilingPanel", [(-0.5, -0.5, 0), (-0.5, 0.5, 0), (0.5, 0.5, 0), (0.5, -0.5, 0)],
             emissive("PanelEmission", (1.0, 0.95, 0.85), 10.0))  # counter-clockwise from below: faces down
panel.location = (0.2, 0.5, Z - 0.01)

lamp_data = bpy.data.lights.new("PointLamp", type="POINT")
lamp_data.energy = 60.0
lamp_data.color = (1.0, 0.9, 0.75)
lamp_data.shadow_soft_size = 0.0
lamp = bpy.data.objects.new("PointLamp", lamp_data)
lamp.location = (1.1, -0.6, 2.3)
scene.collection.objects.link(lamp)

cam_data = bpy.data.cameras.new("Camera")
cam_data.lens = 20.0
cam = bpy.data.objects.new("Camera", cam_data)
cam.location = (0.3, -1.85, 1.35)
cam.rotation_euler = (math.radians(80.0), 0.0, math.radians(4.0))
scene.collection.objects.link(cam)
scene.camera = cam

OUT.parent.mkdir(parents=True, exist_ok=True)
bpy.ops.export_scene.gltf(
    filepath=str(OUT),
    export_format="GLB",
    export_yup=True,                                  # +Y up, as glTF requires
    export_apply=True,                                # apply modifiers
    export_lights=True,                               # "Punctual Lights"
    export_import_convert_lighting_mode="SPEC",       # "Standard": W -> cd with 683 lm/W
    export_cameras=True,
    export_extras=True,                               # scene custom properties -> scenes[0].extras
    export_materials="EXPORT",
    export_image_format="AUTO",                       # the PNGs stay PNG, the JPEG stays JPEG
    export_texcoords=True,
    export_normals=True,
    export_tangents=True,                             # the normal map uses Blender's MikkTSpace tangents
    export_animations=False,
)
shutil.rmtree(TMP)  # the images were packed: the exporter embedded them from memory
print(f"wrote {OUT} ({OUT.stat().st_size} bytes) with Blender {bpy.app.version_string}")
