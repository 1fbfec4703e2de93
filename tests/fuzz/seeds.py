"""The unmutated FBX, .blend and USD files the FBX and USD campaigns mutate, written once and shared.

FBX and .blend seeds are written by Blender itself (bpy, one subprocess for all of them) from the
repository's glTF characters: its glTF importer, then its FBX exporter (every action a take) or
``save_as_mainfile``. USD seeds are of two kinds: written by Blender's USD exporter (armatures and
animation on) and authored with ``pxr`` by :func:`usd_rigs.author_usdskel`, as .usda, .usdc and
.usdz (a package of two layers, the root sublayering the other).

The files go under ``build/fuzz-seeds/<key>/``, the key hashing this module, the assets and the bpy
and usd-core versions, so the CI slice and the long campaign in bench/ write them once per machine.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import zipfile
from functools import cache
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
ROOT = TESTS.parent
ASSETS = TESTS / "assets"
CACHE = ROOT / "build" / "fuzz-seeds"

#: Characters Blender exports: small enough that one import + export stays near a second.
FBX_CHARACTERS = ("RiggedSimple", "CesiumMan")
USD_CHARACTERS = ("RiggedSimple", "CesiumMan")

WRITE_BLENDER = textwrap.dedent(
    """
    import sys, bpy
    from bonevat.reference.blender_worker import IMPORT_OPTIONS
    assets, out, fbx_names, usd_names = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]

    def load(name):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.ops.import_scene.gltf(filepath=f"{assets}/{name}.glb", **IMPORT_OPTIONS)

    for name in fbx_names.split(","):
        load(name)
        bpy.ops.export_scene.fbx(filepath=f"{out}/{name}.fbx", add_leaf_bones=False, bake_anim=True,
                                 bake_anim_use_all_actions=True, bake_anim_simplify_factor=0.0,
                                 object_types={"ARMATURE", "MESH"})
    load(fbx_names.split(",")[0])
    bpy.ops.wm.save_as_mainfile(filepath=f"{out}/{fbx_names.split(',')[0]}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=f"{out}/{fbx_names.split(',')[0]}-plain.blend", compress=False)
    for name in usd_names.split(","):
        load(name)
        for ext in ("usda", "usdc", "usdz"):
            bpy.ops.wm.usd_export(filepath=f"{out}/blender-{name}.{ext}", export_armatures=True,
                                  export_animation=True, export_materials=False)
    """
)


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "missing"


@cache
def seed_folder() -> Path:
    """The folder holding every seed, written on first use (a minute of Blender and pxr)."""
    h = hashlib.sha256(Path(__file__).read_bytes())
    for name in sorted(set(FBX_CHARACTERS + USD_CHARACTERS)):
        h.update((ASSETS / f"{name}.glb").read_bytes())
    h.update(f"{_version('bpy')} {_version('usd-core')}".encode())
    folder = CACHE / h.hexdigest()[:16]
    if (folder / "done").is_file():
        return folder
    tmp = Path(tempfile.mkdtemp(prefix="seeds-", dir=CACHE.mkdir(parents=True, exist_ok=True) or CACHE))
    _write_blender(tmp)
    _write_pxr(tmp)
    (tmp / "done").write_text("")
    try:
        tmp.rename(folder)
    except OSError:  # written meanwhile by another process
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _write_blender(out: Path) -> None:
    from bonevat.reference.blender import blender_available

    if not blender_available():
        return
    subprocess.run(
        [
            sys.executable,
            "-c",
            WRITE_BLENDER,
            str(ASSETS),
            str(out),
            ",".join(FBX_CHARACTERS),
            ",".join(USD_CHARACTERS),
        ],
        check=True,
        capture_output=True,
        timeout=600,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
    )


def _write_pxr(out: Path) -> None:
    try:
        import pxr  # noqa: F401
    except ImportError:
        return
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    from usd_rigs import author_usdskel

    for name in USD_CHARACTERS:
        author_usdskel(ASSETS / f"{name}.glb", out / f"pxr-{name}.usda")
        author_usdskel(ASSETS / f"{name}.glb", out / f"pxr-{name}.usdc")
    # a package of two layers: the root sublayers the rig, both inside the archive
    from pxr import Sdf

    name = USD_CHARACTERS[0]
    with tempfile.TemporaryDirectory() as tmp:
        inner = author_usdskel(ASSETS / f"{name}.glb", Path(tmp) / "rig.usdc")
        top = Sdf.Layer.CreateNew(str(Path(tmp) / "root.usda"))
        top.subLayerPaths.append("rig.usdc")
        top.Save()
        _zip_usdz(out / f"pxr-{name}.usdz", [Path(tmp) / "root.usda", inner])


def _zip_usdz(path: Path, files: list[Path]) -> None:
    """A .usdz as USD packages it: stored (no compression), each file 64-byte aligned."""
    from pxr import Usd, UsdUtils  # noqa: F401

    with tempfile.TemporaryDirectory() as tmp:
        for f in files:
            shutil.copy(f, Path(tmp) / f.name)
        from pxr import Sdf

        writer = Sdf.ZipFileWriter.CreateNew(str(path))
        for f in files:
            writer.AddFile(str(Path(tmp) / f.name), f.name)
        writer.Save()


def seeds(kind: str) -> dict[str, Path]:
    """Seed name → path, for kind "fbx" (.fbx), "blend" or "usd" (.usda, .usdc, .usdz)."""
    folder = seed_folder()
    suffixes = {"fbx": (".fbx",), "blend": (".blend",), "usd": (".usda", ".usdc", ".usdz")}[kind]
    return {p.name: p for p in sorted(folder.iterdir()) if p.suffix in suffixes}


def zip_names(path: Path) -> list[str]:
    with zipfile.ZipFile(path) as z:
        return z.namelist()
