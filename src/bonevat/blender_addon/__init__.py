"""bonevat's Blender add-on: File > Export > bonevat (bone VAT).

Bakes the active armature (or the armature of the active mesh) with every mesh it deforms and the
chosen actions, with the options of ``bonevat bake``, into a folder, then verifies the bake and
shows the figures in Blender (the operator's report and the bonevat tab of the 3D view's sidebar).

The add-on runs inside Blender and imports bonevat only when it exports. ``bonevat blender-addon
--zip bonevat_addon.zip`` writes it as a Blender extension (4.2+) that carries bonevat and its
dependencies as wheels (see :mod:`bonevat.blender_extension`): install that with Edit >
Preferences > Get Extensions > Install from Disk. Where bonevat is importable already (Blender as
the ``bpy`` module in bonevat's environment), enable ``bonevat.blender_addon`` itself. This file
imports nothing of bonevat at load, so it registers in any Blender, and where bonevat cannot be
imported the operator says so in one line, with the fix. The baking itself is
:func:`bonevat.blender_export.export_armature`.
"""

bl_info = {
    "name": "bonevat (bone VAT)",
    "author": "bonevat",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "File > Export > bonevat (bone VAT)",
    "description": "Bake an armature's meshes and actions into a bone-level vertex animation texture",
    "category": "Import-Export",
}

import bpy  # noqa: E402
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty  # noqa: E402

#: The scene property holding the last export's verify figures (a JSON string).
RESULT_PROPERTY = "bonevat_last_export"


def blender_platform() -> str:
    """This machine's platform as Blender's extensions name it (``linux-x64``, ``macos-arm64``...)."""
    import platform

    system = platform.system().lower().replace("darwin", "macos")
    machine = platform.machine().lower()
    machine = {"x86_64": "x64", "amd64": "x64", "aarch64": "arm64"}.get(machine, machine)
    return f"{system}-{machine}"


def bonevat_missing(exc: ImportError) -> str:
    """One line for an export where bonevat, or a module it imports, cannot be imported: what is
    missing, and the command that writes the extension (bonevat with its wheels) for this Blender."""
    import sys

    python = f"{sys.version_info[0]}.{sys.version_info[1]}"
    reason = " ".join(str(exc).split())[:200] or exc.__class__.__name__
    return (
        f"bonevat cannot run in Blender {bpy.app.version_string}'s Python {python} ({reason}); "
        f"write the extension with 'bonevat blender-addon --zip bonevat_addon.zip --platform "
        f"{blender_platform()} --python-version {python}' and install it with Edit > Preferences > "
        "Get Extensions > Install from Disk"
    )


class BONEVAT_OT_export(bpy.types.Operator):
    """Bake the armature's meshes and actions into a bone texture, encoded GLB and bonevat.json"""

    bl_idname = "export_scene.bonevat"
    bl_label = "Export bonevat"
    bl_options = {"REGISTER"}  # noqa: RUF012 (Blender reads a set here)

    directory: StringProperty(name="Output folder", subtype="DIR_PATH")
    mode: EnumProperty(
        name="Mode",
        items=[
            ("lbs", "LBS (T + Q)", "Translation + quaternion, 2 texels per bone per frame"),
            ("matrix", "Matrix", "3×4 matrix rows, 3 texels per bone per frame"),
            ("dqs", "Dual quaternion", "Dual quaternion skinning, 2 texels per bone per frame"),
            ("vertex", "Vertex VAT", "Classic per-vertex animation texture (baseline)"),
        ],
        default="lbs",
    )
    fps: FloatProperty(
        name="FPS",
        default=0.0,
        min=0.0,
        description="Sampling rate of every clip; 0: each clip's own, chosen by measurement",
    )
    precision: EnumProperty(
        name="Precision",
        items=[
            ("auto", "Auto", "Half unless its drift is over tolerance"),
            ("half", "Half", "RGBA16F"),
            ("float", "Float", "RGBA32F"),
        ],
        default="auto",
    )
    weight_bits: EnumProperty(
        name="Weight bits", items=[("8", "8", "UNORM8 weights"), ("16", "16", "UNORM16 weights")], default="8"
    )
    max_size: IntProperty(name="Max texture size", default=8192, min=2)
    actions: StringProperty(name="Actions", description="Comma-separated action names (empty: every action)")
    verify: BoolProperty(name="Verify", default=True, description="Measure the bake against the rig")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        import json

        try:
            from bonevat.blender_export import export_armature
            from bonevat.errors import BonevatError
        except ImportError as exc:
            self.report({"ERROR"}, bonevat_missing(exc))
            return {"CANCELLED"}

        try:
            summary = export_armature(
                context,
                self.directory,
                mode=self.mode,
                fps=self.fps or None,
                precision=self.precision,
                weight_bits=int(self.weight_bits),
                max_size=self.max_size,
                actions=[a.strip() for a in self.actions.split(",") if a.strip()] or None,
                verify=self.verify,
            )
        except BonevatError as exc:
            self.report({"ERROR"}, f"bonevat: {exc}")
            return {"CANCELLED"}
        except ImportError as exc:  # bonevat is there, a module it imports when baking is not
            self.report({"ERROR"}, bonevat_missing(exc))
            return {"CANCELLED"}
        context.scene[RESULT_PROPERTY] = json.dumps(summary)
        self.report({"INFO"}, summary["text"])
        return {"FINISHED"}


class BONEVAT_PT_last_export(bpy.types.Panel):
    """The last bonevat export's verify figures, in the 3D view's sidebar."""

    bl_label = "bonevat"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "bonevat"

    def draw(self, context):
        import json

        layout = self.layout
        layout.operator(BONEVAT_OT_export.bl_idname, text="Export bonevat…")
        raw = context.scene.get(RESULT_PROPERTY)
        if not raw:
            layout.label(text="No export yet")
            return
        summary = json.loads(raw)
        layout.label(text=summary["folder"])
        for line in summary["lines"]:
            layout.label(text=line)


def menu_func(self, context):
    self.layout.operator(BONEVAT_OT_export.bl_idname, text="bonevat (bone VAT)")


CLASSES = (BONEVAT_OT_export, BONEVAT_PT_last_export)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_export.append(menu_func)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(menu_func)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
