"""A Blender scene as a farm job: the scene through Blender's own glTF exporter (the options
docs/blender.md recommends), and the job's settings from the scene's render settings.
"""

import os
import tempfile

import bpy


def scene_samples(scene):
    """The samples the scene's own engine would take (Cycles' or EEVEE's render samples)."""
    if scene.render.engine == "CYCLES" and hasattr(scene, "cycles"):
        return int(scene.cycles.samples)
    eevee = getattr(scene, "eevee", None)
    return int(getattr(eevee, "taa_render_samples", 64))


def animated(scene):
    """Whether any object of the scene has an action (then frames matter)."""
    return any(o.animation_data and o.animation_data.action for o in scene.objects)


def render_settings(scene, props):
    """The job's `settings` (the farm's JSON): the resolution (with its percentage), samples
    (the add-on's, else the scene engine's), the frame range or the current frame of an
    animated scene, and the add-on's method and target error."""
    r = scene.render
    scale = r.resolution_percentage / 100.0
    settings = {
        "width": max(1, int(r.resolution_x * scale)),
        "height": max(1, int(r.resolution_y * scale)),
        "method": props.method,
        "spp": props.spp if props.spp > 0 else scene_samples(scene),
    }
    if props.target_error > 0.0:
        # Passes of `spp` until the estimated relMSE is under the target (at most max_passes).
        settings["target_error"] = props.target_error
        settings["passes"] = props.max_passes
    fps = r.fps / r.fps_base
    # The farm refuses frames of a scene without animation: a still scene is one image.
    if props.use_frame_range and animated(scene) and scene.frame_end > scene.frame_start:
        settings["frames"] = f"{scene.frame_start}-{scene.frame_end}"
        settings["fps"] = fps
    elif animated(scene):
        settings["frame"] = scene.frame_current
        settings["fps"] = fps
    return settings


def export_glb(path, with_animation):
    """Writes the current scene to `path` as one .glb (buffers inside, as the farm needs)."""
    bpy.ops.export_scene.gltf(
        filepath=path,
        export_format="GLB",
        export_yup=True,
        export_apply=True,
        export_lights=True,
        export_import_convert_lighting_mode="SPEC",
        export_cameras=True,
        export_extras=True,
        export_materials="EXPORT",
        export_animations=with_animation,
    )


def scene_bytes(scene, keep=None):
    """The exported scene's bytes (kept at `keep` if given, else in a temporary file)."""
    path = keep or os.path.join(tempfile.mkdtemp(prefix="hemifarm-"), "scene.glb")
    export_glb(path, with_animation=animated(scene))
    with open(path, "rb") as f:
        return f.read()
