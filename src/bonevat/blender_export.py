"""The Blender add-on's export: an armature in the running Blender → a verified bonevat bake.

Runs inside Blender (``bpy`` imported by the caller's process, as the add-on's operator is). The
armature and every mesh its modifiers deform are written with Blender's own glTF exporter, with the
options that bonevat's FBX / .blend reading uses (every action a clip, sampled per frame; see
:mod:`bonevat.io.blender_import_worker`), and that glTF is baked like any source. The bake carries
it (``source/`` in the folder), so ``bonevat verify`` can measure it later, anywhere.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from bonevat.errors import InputError


def addon_folder() -> Path:
    """The folder of the add-on package (``bonevat.blender_addon``), without importing it."""
    return Path(__file__).resolve().parent / "blender_addon"


def _armature(context):
    obj = context.active_object
    if obj is not None and obj.type == "MESH":
        for m in obj.modifiers:
            if m.type == "ARMATURE" and m.object is not None:
                return m.object
    if obj is None or obj.type != "ARMATURE":
        raise InputError(
            "Blender scene", "no armature is active", "select the armature (or one of its meshes)"
        )
    return obj


def export_armature(
    context,
    folder: str | Path,
    *,
    mode: str = "lbs",
    fps: float = 30.0,
    precision: str = "auto",
    weight_bits: int = 8,
    max_size: int = 8192,
    actions: list[str] | None = None,
    verify: bool = True,
) -> dict:
    """Bake the active armature with its meshes and ``actions`` (None: every action) into
    ``folder``; returns the summary the add-on shows: ``text`` (one line), ``lines``, ``folder``,
    and with ``verify`` the figures (``max_rel_error``, ``p99_rel_error``, ``pass``)."""
    import bpy

    from bonevat.bake import BakeOptions, bake
    from bonevat.io.blender_import_worker import GLTF_EXPORT
    from bonevat.output import write_bake

    if not str(folder):
        raise InputError("bonevat export", "no output folder chosen")
    armature = _armature(context)
    meshes = [
        o
        for o in context.scene.objects
        if o.type == "MESH" and any(m.type == "ARMATURE" and m.object == armature for m in o.modifiers)
    ]
    if not meshes:
        raise InputError(armature.name, "deforms no mesh: nothing to bake")
    selected = [o for o in context.scene.objects if o.select_get()]
    active = context.view_layer.objects.active
    name = bpy.path.clean_name(armature.name) or "armature"
    try:
        for o in context.scene.objects:
            o.select_set(o == armature or o in meshes)
        context.view_layer.objects.active = armature
        with tempfile.TemporaryDirectory(prefix="bonevat-addon-") as tmp:
            src = Path(tmp) / f"{name}.glb"
            bpy.ops.export_scene.gltf(filepath=str(src), **{**GLTF_EXPORT, "use_selection": True})
            options = BakeOptions(
                mode=mode,
                fps=fps,
                precision=precision,
                weight_bits=weight_bits,
                max_size=max_size,
                clips=tuple(actions) if actions else None,
                name=name,
            )
            result = bake(src, options)
            out = write_bake(result, Path(bpy.path.abspath(str(folder))), include_source=True)
    finally:
        for o in context.scene.objects:
            o.select_set(o in selected)
        context.view_layer.objects.active = active
    lines = [
        f"{len(result.clips)} clips, {result.character.skeleton.count} bones, "
        f"{sum(m.vertex_count for m in result.character.meshes):,} vertices, {result.precision}",
    ]
    summary = {"folder": str(out), "clips": [c.name for c in result.clips], "warnings": len(result.warnings)}
    if verify:
        from bonevat.verify import verify as verify_bake

        report = verify_bake(out, midpoints=False)
        figures = report.overall()
        summary.update(
            max_rel_error=figures["max_rel_error"],
            p99_rel_error=figures["p99_rel_error"],
            passed=report.passed,
        )
        lines.append(
            f"verify {'PASS' if report.passed else 'FAIL'}: max {figures['max_rel_error']:.2e}, "
            f"p99 {figures['p99_rel_error']:.2e} of the diagonal"
        )
    summary["lines"] = lines
    summary["text"] = f"bonevat: {out}: " + "; ".join(lines)
    return summary
