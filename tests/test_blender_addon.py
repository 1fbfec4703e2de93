"""The Blender add-on, headless through bpy.

In bonevat's environment: enabled as ``bonevat.blender_addon``, File > Export > bonevat registered,
the operator run on a scene (a glTF character imported by Blender), and the bake it writes verifies.

In a stock Blender: a bpy whose Python sees Blender's own modules (bpy, numpy and what bpy's wheel
requires, as Blender's bundled Python has them) and nothing else — no bonevat, no pygltflib, no
OpenEXR — installs the extension ``bonevat blender-addon --zip`` writes with Blender's own
operator (``extensions.package_install_files``), enables it, exports CesiumMan, and the bake
verifies here; without the extension the operator's error is one line with the fix.
"""

from __future__ import annotations

import base64
import hashlib
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
import tomllib
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from conftest import ASSETS, IN_CI, need_tool

from bonevat.blender_extension import (
    BLENDER_OWN,
    BUNDLED,
    EXTENSION_ID,
    labelled_wheel,
    repack_installed,
    this_platform,
)
from bonevat.cli import main
from bonevat.errors import InputError
from bonevat.reference.blender import blender_available
from bonevat.reference.blender_worker import IMPORT_OPTIONS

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


def _result(stdout: str) -> dict:
    line = next(ln for ln in stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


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
    got = _result(proc.stdout)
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


def test_addon_folder_is_printed(capsys):
    assert main(["blender-addon"]) == 0
    assert capsys.readouterr().out.strip().endswith("blender_addon")


# --- a stock Blender: the extension ---------------------------------------------------------------


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _distribution_closure(name: str) -> dict[str, metadata.Distribution]:
    """``name``'s installed distribution and everything it requires (extras left out)."""
    seen: dict[str, metadata.Distribution] = {}
    todo = [name]
    while todo:
        key = _canonical(todo.pop())
        if key in seen:
            continue
        try:
            dist = metadata.distribution(key)
        except metadata.PackageNotFoundError:
            continue
        seen[key] = dist
        todo += [
            re.split(r"[\s<>=!~;\[(]", r, maxsplit=1)[0] for r in dist.requires or [] if "extra ==" not in r
        ]
    return seen


@pytest.fixture(scope="module")
def stock_site(tmp_path_factory) -> Path:
    """A site-packages folder holding what a stock Blender's Python has: bpy and what its wheel
    requires (numpy among them), linked from this environment, and nothing else; bonevat's
    editable install (a .pth file in the real site-packages) is not in it."""
    need_tool(blender_available(), "Blender's Python module (bpy)")
    site = tmp_path_factory.mktemp("stock-site")
    dists = _distribution_closure("bpy")
    assert "numpy" in dists and "bonevat" not in dists
    for dist in dists.values():
        for top in {f.parts[0] for f in dist.files or [] if f.parts[0] not in ("..", "__pycache__")}:
            src = Path(dist.locate_file(top))
            if src.exists() and not (site / top).exists():
                (site / top).symlink_to(src)
    return site


def _run_stock(site: Path, user: Path, script: str, *args: str) -> subprocess.CompletedProcess:
    """``script`` in an isolated Python (``-I -S``: no site-packages, no .pth files, no PYTHON*
    variables) whose path is the standard library and ``site``; Blender's user folders in ``user``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "BLENDER_"))}
    env["BLENDER_USER_RESOURCES"] = str(user)
    code = f"import sys; sys.path.append({str(site)!r})\n" + script
    return subprocess.run(
        [sys.executable, "-I", "-S", "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=user.parent,
    )


STOCK_PRELUDE = textwrap.dedent(
    """
    import importlib.util, json, sys
    absent = [m for m in ("bonevat", "pygltflib", "OpenEXR", "tqdm", "click") if importlib.util.find_spec(m)]
    assert not absent, f"not a stock Blender: {absent} importable"
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    """
)

STOCK_INSTALL = STOCK_PRELUDE + textwrap.dedent(
    """
    zip_path, src, out, import_options = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4])
    installed = bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True
    )
    addons = [a.module for a in bpy.context.preferences.addons]
    import bonevat, numpy
    menu = [f.__module__ for f in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()]
    bpy.ops.import_scene.gltf(filepath=src, **import_options)
    mesh = next(o for o in bpy.data.objects if o.type == "MESH")
    bpy.context.view_layer.objects.active = mesh
    result = bpy.ops.export_scene.bonevat(directory=out, fps=24.0, mode="dqs")
    summary = json.loads(bpy.context.scene["bonevat_last_export"])
    # the same extension rebuilt from changed bonevat code (one module more), installed over it
    import os
    bpy.ops.extensions.package_install_files(
        filepath=sys.argv[5], repo="user_default", enable_on_install=True
    )
    rebuilt = os.path.join(os.path.dirname(bonevat.__file__), "_rebuilt.py")
    print("RESULT " + json.dumps({
        "installed": sorted(installed), "addons": addons, "menu": menu, "result": sorted(result),
        "bonevat": bonevat.__file__, "numpy": numpy.__file__,
        "extensions": bpy.utils.user_resource("EXTENSIONS"), "summary": summary,
        "rebuilt": os.path.isfile(rebuilt),
    }))
    """
)


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory) -> Path:
    """The extension for this machine, as ``bonevat blender-addon --zip`` writes it (bonevat's
    wheel built from this checkout; the others from the package index, which CI reaches)."""
    from bonevat.blender_extension import write_extension

    folder = tmp_path_factory.mktemp("extension")
    # downloaded wheels are kept between test sessions (their names carry their versions)
    cache = Path(tempfile.gettempdir()) / "bonevat-test-extension-wheels"
    try:
        return write_extension(folder / "bonevat_addon.zip", cache=cache).path
    except InputError as exc:
        if "pip failed" in str(exc) and not IN_CI:
            pytest.skip(f"the package index is out of reach ({exc})")
        raise


def test_extension_zip_is_a_valid_blender_extension(extension_zip):
    """The manifest names every bundled wheel and nothing else, bonevat's among them, no numpy;
    Blender's own validator (bl_pkg's ``blender_ext.py validate``) accepts the zip."""
    with zipfile.ZipFile(extension_zip) as z:
        names = z.namelist()
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
        addon = z.read("__init__.py").decode()
    assert manifest["id"] == EXTENSION_ID and manifest["type"] == "add-on"
    assert manifest["platforms"] == [this_platform()]
    wheels = sorted(n for n in names if n.startswith("wheels/"))
    assert sorted(w.removeprefix("./") for w in manifest["wheels"]) == wheels
    dists = {_canonical(Path(w).name.split("-")[0]) for w in wheels}
    assert {"bonevat", *BUNDLED} <= dists
    assert not dists & {_canonical(n) for n in BLENDER_OWN}
    assert "TOPBAR_MT_file_export" in addon and "import bonevat" not in addon.split("def ", 1)[0]
    spec = importlib.util.find_spec("bpy")
    need_tool(spec is not None, "Blender's Python module (bpy)")
    (validator,) = Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py")
    proc = subprocess.run(
        [sys.executable, str(validator), "validate", str(extension_zip)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_extension_in_a_stock_blender_exports_a_bake_that_verifies(
    extension_zip, stock_site, tmp_path, capsys
):
    """Installed with Blender's Install from Disk operator into a Blender that has no bonevat,
    the extension enables, File > Export > bonevat exports CesiumMan, and here the bake reads
    and verifies within the default budgets (``bonevat verify`` exit 0). bonevat and OpenEXR come
    from the extensions' own site-packages, numpy stays Blender's own. The texture equals, bit for
    bit, the one this checkout bakes from the glTF the add-on exported (same options): the wheel
    installed in Blender is this bonevat. The extension rebuilt from changed code and installed
    over it brings the changed code (the version label of its bonevat wheel is new)."""
    from bonevat.bake import BakeOptions, bake
    from bonevat.io.bake_reader import read_bake

    out, user = tmp_path / "bake", tmp_path / "blender-user"
    rebuilt = _rebuilt_extension(extension_zip, tmp_path)
    proc = _run_stock(
        stock_site,
        user,
        STOCK_INSTALL,
        str(extension_zip),
        str(ASSETS / "CesiumMan.glb"),
        str(out),
        json.dumps(IMPORT_OPTIONS),
        str(rebuilt),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stdout + proc.stderr
    got = _result(proc.stdout)
    module = f"bl_ext.user_default.{EXTENSION_ID}"
    assert got["installed"] == ["FINISHED"] and module in got["addons"] and module in got["menu"]
    site_packages = Path(got["extensions"]) / ".local"
    assert Path(got["bonevat"]).is_relative_to(site_packages)
    assert Path(got["numpy"]).is_relative_to(stock_site)
    assert got["result"] == ["FINISHED"]
    summary = got["summary"]
    assert summary["passed"] and summary["clips"] == ["Anim_0"]

    files = read_bake(out)
    assert files.meta["mode"] == "dqs" and files.meta["fps"] == 24.0
    assert main(["verify", str(out), "--no-midpoints", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert abs(figures["max_rel_error"] - summary["max_rel_error"]) <= 1e-12
    assert got["rebuilt"]
    src = out / files.meta["source"]["path"]
    here = bake(src, BakeOptions(mode="dqs", fps=24.0, name=src.stem))
    assert np.array_equal(here.image, files.texture.image.astype(here.image.dtype))


STOCK_MISSING = STOCK_PRELUDE + textwrap.dedent(
    """
    import addon_utils
    addons, src, bonevat_src, out, import_options = sys.argv[1:5] + [json.loads(sys.argv[5])]
    sys.path.append(addons)
    module = addon_utils.enable("bonevat_addon", default_set=True, handle_error=None)

    def export():
        try:
            bpy.ops.export_scene.bonevat(directory=out)
        except RuntimeError as exc:
            return str(exc)

    no_bonevat = export()
    # bonevat itself importable, but not what it imports when it bakes (pygltflib, OpenEXR)
    sys.path.append(bonevat_src)
    bpy.ops.import_scene.gltf(filepath=src, **import_options)
    bpy.context.view_layer.objects.active = next(o for o in bpy.data.objects if o.type == "MESH")
    no_dependencies = export()
    print("RESULT " + json.dumps({"enabled": module is not None, "messages": [no_bonevat, no_dependencies]}))
    """
)


def test_addon_without_bonevat_says_so_in_one_line(stock_site, tmp_path):
    """The add-on alone (its file, no wheels) in a stock Blender: it enables, and the export's
    error is one line naming what is missing and the command that writes the extension for this
    platform and Python; the same where bonevat is importable but a module it bakes with is not.
    No traceback, nothing written."""
    from bonevat.blender_export import addon_folder

    addons, out = tmp_path / "addons", tmp_path / "bake"
    (addons / "bonevat_addon").mkdir(parents=True)
    shutil.copy(addon_folder() / "__init__.py", addons / "bonevat_addon" / "__init__.py")
    bonevat_src = addon_folder().parents[1]
    args = [
        str(addons),
        str(ASSETS / "CesiumMan.glb"),
        str(bonevat_src),
        str(out),
        json.dumps(IMPORT_OPTIONS),
    ]
    proc = _run_stock(stock_site, tmp_path / "blender-user", STOCK_MISSING, *args)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stdout + proc.stderr
    got = _result(proc.stdout)
    assert got["enabled"]
    python = f"{sys.version_info[0]}.{sys.version_info[1]}"
    from bonevat.blender_extension import BUNDLED

    for message, missing in zip(got["messages"], (("bonevat",), BUNDLED), strict=True):
        assert message is not None and "\n" not in message.strip()
        assert any(f"No module named '{m}'" in message for m in missing), message
        assert f"bonevat blender-addon --zip bonevat_addon.zip --platform {this_platform()}" in message
        assert f"--python-version {python}" in message and "Install from Disk" in message
    assert not out.exists()


def _bonevat_wheel(extension_zip: Path, folder: Path) -> Path:
    with zipfile.ZipFile(extension_zip) as z:
        (name,) = [n for n in z.namelist() if n.startswith("wheels/bonevat-")]
        path = folder / Path(name).name  # pip reads the tags from the wheel's name
        path.write_bytes(z.read(name))
    return path


def _members(wheel: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(wheel) as z:
        return {n: z.read(n) for n in z.namelist()}


def _rebuilt_extension(extension_zip: Path, folder: Path) -> Path:
    """The extension with bonevat's wheel rebuilt from changed code (one module added), its
    version unchanged: what a rebuild after editing bonevat writes."""
    (folder / "rebuilt").mkdir()
    old = _bonevat_wheel(extension_zip, folder)
    new = labelled_wheel(
        dict(_members(old), **{"bonevat/_rebuilt.py": b"REBUILT = True\n"}), folder / "rebuilt"
    )
    path = folder / "rebuilt.zip"
    with zipfile.ZipFile(extension_zip) as z, zipfile.ZipFile(path, "w") as out:
        for name in z.namelist():
            if name == f"wheels/{old.name}":
                out.writestr(f"wheels/{new.name}", new.read_bytes())
            elif name == "blender_manifest.toml":
                out.writestr(name, z.read(name).decode().replace(old.name, new.name))
            else:
                out.writestr(name, z.read(name))
    return path


def test_installed_bonevat_repacks_into_the_same_wheel(extension_zip, tmp_path):
    """Where bonevat is installed from a wheel (no source tree), the extension's bonevat wheel is
    repacked from the installed files: the same name (version and content label) and members with
    the same bytes as the wheel built from the source tree, and a RECORD whose hashes match."""
    built = _bonevat_wheel(extension_zip, tmp_path)
    target = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", "--no-compile"]
    subprocess.run([*pip, "--target", str(target), str(built)], check=True, capture_output=True)
    (info,) = target.glob("bonevat-*.dist-info")
    (tmp_path / "out").mkdir()
    repacked = repack_installed(metadata.PathDistribution(info), tmp_path / "out")
    assert repacked.name == built.name
    record = f"{info.name}/RECORD"
    again = _members(repacked)
    assert {n: d for n, d in again.items() if n != record} == {
        n: d for n, d in _members(built).items() if n != record
    }
    for line in again[record].decode().splitlines():
        path, digest, _size = line.split(",")
        if path != record:
            want = base64.urlsafe_b64encode(hashlib.sha256(again[path]).digest()).rstrip(b"=").decode()
            assert digest == f"sha256={want}"


def test_bonevat_wheel_version_follows_its_code(extension_zip, tmp_path):
    """The bundled wheel's version carries a label of its code (Blender re-extracts a wheel only
    when its name-version is new): the same files give the same wheel name, one changed byte in
    one module a different one, and METADATA states the version the name has."""
    built = _bonevat_wheel(extension_zip, tmp_path)
    members = _members(built)
    version = built.name.split("-")[1]
    assert re.fullmatch(r"\d+\.\d+\.\d+\+[0-9a-f]{12}", version)
    (info,) = {n.split("/")[0] for n in members if n.split("/")[0].endswith(".dist-info")}
    assert f"\nVersion: {version}\n".encode() in members[f"{info}/METADATA"]
    (tmp_path / "same").mkdir()
    (tmp_path / "changed").mkdir()
    assert labelled_wheel(members, tmp_path / "same").name == built.name
    changed = dict(members, **{"bonevat/decode/spec.py": members["bonevat/decode/spec.py"] + b"\n"})
    other = labelled_wheel(changed, tmp_path / "changed")
    assert other.name != built.name and other.name.split("+")[0] == built.name.split("+")[0]


def test_blender_addon_refuses_an_unknown_platform_or_python(tmp_path, capsys):
    """Bad --platform / --python-version: one line on stderr naming the option, exit 2, no zip;
    the command's default Python is the module's."""
    from bonevat.blender_extension import DEFAULT_PYTHON
    from bonevat.cli import blender_addon_cmd

    path = tmp_path / "bonevat_addon.zip"
    for bad in (["--python-version", "3"], ["--platform", "linux-ppc64le"]):
        assert main(["blender-addon", "--zip", str(path), *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and bad[0] in err and bad[1] in err and not path.exists()
    (option,) = [p for p in blender_addon_cmd.params if p.name == "python_version"]
    assert option.default == DEFAULT_PYTHON
