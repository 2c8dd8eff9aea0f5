"""hemifarm for Blender: render the open scene on a hemifarm farm from the Render properties.

Submit exports the scene with Blender's own glTF exporter (export.py) and sends it with the
render settings (resolution, samples, frame range) over the farm's HTTP API (client.py); the
panel then follows the job (a timer polls its status) and, once it is done, loads the EXR (each
frame's, as an image sequence, for a frame range) into Blender as an image. The server URL and
token are the add-on's preferences. Install: Edit → Preferences → Add-ons → Install… the zip
that tools/blender/build_addon.sh writes (docs/blender.md, "The add-on").
"""

bl_info = {
    "name": "hemifarm",
    "author": "hemifarm",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "Properties > Render > hemifarm",
    "description": "Render the scene on a hemifarm render farm and load the EXR back",
    "category": "Render",
}

import os
import tempfile

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from . import client as farm_client
from . import export

ADDON = __package__ or __name__


class HemifarmPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    server: StringProperty(name="Server", description="The farm's HTTP address", default="http://127.0.0.1:8080")
    token: StringProperty(name="Token", description="An API token (submitter or admin); empty for an open farm", subtype="PASSWORD")
    poll_seconds: FloatProperty(name="Poll every (s)", default=1.0, min=0.2, max=60.0)

    def draw(self, context):
        self.layout.prop(self, "server")
        self.layout.prop(self, "token")
        self.layout.prop(self, "poll_seconds")


class HemifarmSettings(bpy.types.PropertyGroup):
    method: EnumProperty(
        name="Method",
        items=[("path", "Path tracing", "Path tracing with next-event estimation"), ("hemicache", "Hemisphere cache", "The hemisphere cache")],
        default="path",
    )
    spp: IntProperty(name="Samples", description="Samples per pixel (0: the scene's render samples)", default=0, min=0, max=65536)
    target_error: FloatProperty(name="Target error", description="Render passes until the estimated relMSE is under this (0: off)", default=0.0, min=0.0, max=10.0)
    max_passes: IntProperty(name="Max passes", default=16, min=2, max=1024)
    use_frame_range: BoolProperty(name="Frame range", description="Render the scene's frame range, one EXR per frame", default=False)
    job_id: StringProperty(name="Job")
    state: StringProperty(name="State")
    progress: FloatProperty(name="Progress", min=0.0, max=1.0, subtype="FACTOR")
    message: StringProperty(name="Message")
    image: StringProperty(name="Image", description="The loaded result's image")


def prefs(context):
    return context.preferences.addons[ADDON].preferences


def farm(context):
    p = prefs(context)
    return farm_client.Client(p.server, p.token)


def result_dir(job_id):
    """Where a job's EXRs go: next to the .blend if it is saved, else a temporary folder."""
    base = bpy.path.abspath("//hemifarm") if bpy.data.filepath else os.path.join(tempfile.gettempdir(), "hemifarm")
    path = os.path.join(base, job_id)
    os.makedirs(path, exist_ok=True)
    return path


def load_result(context, scene, status):
    """Downloads a done job's EXR (every frame's, for several) and loads it as an image."""
    props = scene.hemifarm
    c = farm(context)
    folder = result_dir(props.job_id)
    frames = status["frames"]["list"]
    if len(frames) > 1:
        paths = []
        for f in frames:
            path = os.path.join(folder, "frame_%04d.exr" % f["frame"])
            with open(path, "wb") as out:
                out.write(c.frame_result(props.job_id, f["frame"]))
            paths.append(path)
        image = bpy.data.images.load(paths[0], check_existing=False)
        image.source = "SEQUENCE"
    else:
        path = os.path.join(folder, props.job_id + ".exr")
        with open(path, "wb") as out:
            out.write(c.result(props.job_id))
        image = bpy.data.images.load(path, check_existing=False)
    image.name = "hemifarm " + props.job_id
    props.image = image.name
    return image


def refresh(context, scene):
    """Reads the job's status once; loads the result when it is done. True while it runs."""
    props = scene.hemifarm
    if not props.job_id:
        return False
    st = farm(context).job(props.job_id)
    props.state = st["state"]
    props.progress = st["progress"]
    tiles = st["tiles"]
    props.message = st["error"] or f'{tiles["done"]}/{tiles["total"]} tiles, {st["frames"]["done"]}/{st["frames"]["total"]} frames'
    if st["state"] == "done" and not props.image:
        load_result(context, scene, st)
    return st["state"] not in ("done", "failed", "canceled")


def _poll():
    """The timer: refreshes every scene's running job; stops when none runs."""
    running = False
    for scene in bpy.data.scenes:
        if scene.hemifarm.job_id and scene.hemifarm.state not in ("done", "failed", "canceled"):
            try:
                running |= refresh(bpy.context, scene)
            except farm_client.FarmError as e:
                scene.hemifarm.message = str(e)
    for window in getattr(bpy.context.window_manager, "windows", []):
        for area in window.screen.areas:
            if area.type == "PROPERTIES":
                area.tag_redraw()
    return prefs(bpy.context).poll_seconds if running else None


class HEMIFARM_OT_submit(bpy.types.Operator):
    """Export the scene (glTF) and submit it to the farm with the render settings"""

    bl_idname = "hemifarm.submit"
    bl_label = "Render on hemifarm"

    keep_scene: StringProperty(name="Keep the export at", description="Also keep the exported .glb here", default="", options={"SKIP_SAVE"})

    def execute(self, context):
        scene = context.scene
        props = scene.hemifarm
        settings = export.render_settings(scene, props)
        try:
            data = export.scene_bytes(scene, keep=self.keep_scene or None)
            st = farm(context).submit(data, settings)
        except farm_client.FarmError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        props.job_id, props.state, props.progress, props.image = st["id"], st["state"], 0.0, ""
        props.message = f'{settings["width"]}×{settings["height"]}, {settings["spp"]} spp'
        self.report({"INFO"}, f"hemifarm job {st['id']} {st['state']}")
        if not bpy.app.background and not bpy.app.timers.is_registered(_poll):
            bpy.app.timers.register(_poll, first_interval=prefs(context).poll_seconds)
        return {"FINISHED"}


class HEMIFARM_OT_refresh(bpy.types.Operator):
    """Read the job's status now (and load its result once done)"""

    bl_idname = "hemifarm.refresh"
    bl_label = "Refresh"

    def execute(self, context):
        try:
            refresh(context, context.scene)
        except farm_client.FarmError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class RENDER_PT_hemifarm(bpy.types.Panel):
    bl_label = "hemifarm"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"

    def draw(self, context):
        layout = self.layout
        props = context.scene.hemifarm
        layout.label(text="Farm: " + prefs(context).server)
        col = layout.column()
        col.prop(props, "method")
        col.prop(props, "spp")
        col.prop(props, "target_error")
        if props.target_error > 0.0:
            col.prop(props, "max_passes")
        col.prop(props, "use_frame_range")
        layout.operator(HEMIFARM_OT_submit.bl_idname, icon="RENDER_STILL")
        if props.job_id:
            box = layout.box()
            box.label(text=f"Job {props.job_id}: {props.state}")
            if hasattr(box, "progress"):
                box.progress(factor=props.progress, type="BAR", text=f"{props.progress * 100:.0f}%")
            else:
                box.prop(props, "progress")
            box.label(text=props.message)
            row = box.row()
            row.operator(HEMIFARM_OT_refresh.bl_idname, icon="FILE_REFRESH")
            if props.image:
                row.label(text="Loaded: " + props.image, icon="IMAGE_DATA")


CLASSES = (HemifarmPreferences, HemifarmSettings, HEMIFARM_OT_submit, HEMIFARM_OT_refresh, RENDER_PT_hemifarm)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.hemifarm = PointerProperty(type=HemifarmSettings)


def unregister():
    if bpy.app.timers.is_registered(_poll):
        bpy.app.timers.unregister(_poll)
    del bpy.types.Scene.hemifarm
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
