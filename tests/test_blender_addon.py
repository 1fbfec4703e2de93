"""The Blender add-on, headless through bpy: enabled, File > Export > bonevat registered, the
operator run on a scene (a glTF character imported by Blender), and the bake it writes verifies."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import zipfile

from conftest import ASSETS, need_tool

from bonevat.cli import main
from bonevat.reference.blender import blender_available

RUN_ADDON = textwrap.dedent(
    """
    import sys, json, bpy, addon_utils
    from bonevat.reference.blender_worker import IMPORT_OPTIONS
    src, out = sys.argv[1], sys.argv[2]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    module = addon_utils.enable("bonevat.blender_addon", default_set=True, handle_error=None)
    menu = [f.__name__ for f in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()]
    bpy.ops.import_scene.gltf(filepath=src, **IMPORT_OPTIONS)
    mesh = next(o for o in bpy.data.objects if o.type == "MESH")
    bpy.context.view_layer.objects.active = mesh  # the armature is found through the mesh
    result = bpy.ops.export_scene.bonevat(directory=out, fps=24.0, mode="dqs")
    print("RESULT " + json.dumps({
        "enabled": module is not None, "menu": menu, "result": sorted(result),
        "summary": json.loads(bpy.context.scene["bonevat_last_export"]),
        "active": bpy.context.view_layer.objects.active.name, "mesh": mesh.name,
    }))
    """
)


def test_addon_exports_a_bake_that_verifies(tmp_path, capsys):
    need_tool(blender_available(), "Blender's Python module (bpy)")
    out = tmp_path / "bake"
    proc = subprocess.run(
        [sys.executable, "-c", RUN_ADDON, str(ASSETS / "CesiumMan.glb"), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT "))
    got = json.loads(line[len("RESULT ") :])
    assert got["enabled"] and "menu_func" in got["menu"]
    assert got["result"] == ["FINISHED"]
    assert got["active"] == got["mesh"]  # the selection is given back
    summary = got["summary"]
    assert summary["passed"] and summary["clips"] == ["Anim_0"]
    meta = json.loads((out / "bonevat.json").read_text())
    assert meta["mode"] == "dqs" and meta["fps"] == 24.0
    assert main(["verify", str(out), "--no-midpoints", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert abs(figures["max_rel_error"] - summary["max_rel_error"]) <= 1e-12


def test_addon_zip_holds_the_addon(tmp_path, capsys):
    path = tmp_path / "bonevat_addon.zip"
    assert main(["blender-addon", "--zip", str(path)]) == 0
    with zipfile.ZipFile(path) as z:
        assert z.namelist() == ["bonevat_addon/__init__.py"]
        text = z.read("bonevat_addon/__init__.py").decode()
    assert "bl_info" in text and "TOPBAR_MT_file_export" in text
    assert main(["blender-addon"]) == 0
    assert capsys.readouterr().out.strip().endswith("blender_addon")
