"""Writing a bake to disk, all or nothing: into a temporary folder, renamed when complete."""

from __future__ import annotations

import ctypes
import dataclasses
import glob
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from bonevat.encode.layout import BONE_MODES
from bonevat.engines import emit_engines
from bonevat.errors import InputError
from bonevat.io.exr import write_exr
from bonevat.io.glb_writer import encode_glb
from bonevat.io.metadata import build_metadata, dumps
from bonevat.shaders import emit_shaders

METADATA_FILE = "bonevat.json"
SHADER_FOLDER = "shaders"
SOURCE_FOLDER = "source"


#: Temporary folders a bake is written into beside its output: ``.<name>.bonevat-<pid>-<random>``.
TEMP_MARK = ".bonevat-"


def write_bake(
    result, out_dir: str | Path, include_source: bool = False, build_hash: str | None = None
) -> Path:
    """Write ``result`` into ``out_dir`` (bonevat.json, <name>.exr, <name>.glb and shaders/ with the
    skinning shaders specialised for this bake); returns the folder.

    include_source : copy the source file into the folder and record it by a relative path (the
    demo does, since its source exists only while it bakes).
    build_hash : recorded as ``build_hash`` for ``bonevat batch`` to tell an up-to-date output.
    An existing ``out_dir`` is replaced only if it is empty or holds an earlier bake.

    All or nothing: the bake is written into a temporary folder beside ``out_dir`` and swapped in
    by one atomic exchange of the two folders, so a process killed at any moment leaves
    ``out_dir`` holding the complete earlier bake or the complete new one. Temporary folders left
    by a killed bake are removed by the next bake of the same folder. Nothing is written when the
    bake holds NaN or infinity anywhere (:func:`check_finite`).
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / METADATA_FILE).exists())):
        raise InputError(out, "exists and is not a bonevat output folder", "choose another -o")
    files = {"texture": f"{result.name}.exr", "meshes": f"{result.name}.glb"}
    files.update({f"lod{lv.level}": lv.file(result.name) for lv in result.mesh_lods})
    meta = build_metadata(result, files)
    check_finite(result, meta)
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}{TEMP_MARK}{os.getpid()}-", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)
    try:
        _write_files(result, meta, files, tmp, include_source, build_hash)
        if out.exists():
            exchange(tmp, out)  # tmp now holds the earlier bake
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _write_files(result, meta: dict, files: dict, folder: Path, include_source: bool, build_hash) -> None:
    write_exr(folder / files["texture"], result.image)
    extras = {"bonevat": {"schema": meta["schema"], "metadata": METADATA_FILE}}
    materials = result.character.scene.materials
    (folder / files["meshes"]).write_bytes(encode_glb(result.meshes, materials, extras=extras))
    for lv in result.mesh_lods:  # the same items and encoding, fewer vertices: the one texture skins them
        (folder / files[f"lod{lv.level}"]).write_bytes(encode_glb(lv.meshes, materials, extras=extras))

    def write_mesh(path: Path, colors) -> None:  # an engine's own copy of the GLB (bonevat.engines)
        path.write_bytes(encode_glb(recolored(result.meshes, colors), materials, extras=extras))

    meta["shaders"] = {"folder": SHADER_FOLDER, **emit_shaders(meta, folder / SHADER_FOLDER)}
    if meta["mode"] in BONE_MODES:
        meta["engines"] = emit_engines(meta, folder / SHADER_FOLDER, result.options.engines, write_mesh)
    if build_hash:
        meta["build_hash"] = build_hash
    if include_source:
        src = Path(result.character.scene.path)
        (folder / SOURCE_FOLDER).mkdir()
        shutil.copyfile(src, folder / SOURCE_FOLDER / src.name)
        meta["source"]["path"] = meta["sources"][0]["path"] = f"{SOURCE_FOLDER}/{src.name}"
    (folder / METADATA_FILE).write_text(dumps(meta))


def recolored(meshes, colors) -> list:
    """Copies of encoded meshes with COLOR_0 mapped by ``colors`` (the rest shared, not copied)."""

    def primitive(p):
        return dataclasses.replace(p, attributes={**p.attributes, "COLOR_0": colors(p.attributes["COLOR_0"])})

    return [dataclasses.replace(m, primitives=[primitive(p) for p in m.primitives]) for m in meshes]


def check_finite(result, meta: dict) -> None:
    """Raise InputError if the texture, an encoded mesh or the metadata holds NaN or infinity.

    The reader refuses non-finite input, so this is the last guard: a value that overflowed on
    the way (a transform chain that multiplies past float64) never reaches a file.
    """
    path = result.character.scene.path
    if not np.all(np.isfinite(result.image)):
        bad = int(np.count_nonzero(~np.isfinite(result.image).all(axis=-1)))
        raise InputError(
            path, f"the bone texture would hold NaN or infinity in {bad} texels (a transform overflows)"
        )
    for mesh in result.meshes:
        for p in mesh.primitives:
            arrays = [p.positions, p.normals, p.tangents, p.uv0, *p.attributes.values()]
            if any(a is not None and a.dtype.kind == "f" and not np.all(np.isfinite(a)) for a in arrays):
                raise InputError(
                    path, f"mesh '{mesh.name}' would hold NaN or infinity (a transform overflows)"
                )
    try:
        json.dumps(meta, allow_nan=False)
    except ValueError:
        raise InputError(
            path, "the bake's figures would hold NaN or infinity (a transform overflows)"
        ) from None


def exchange(a: Path, b: Path) -> None:
    """Swap two folders atomically (Linux renameat2 RENAME_EXCHANGE). Where the system cannot,
    fall back to two renames with the earlier folder parked beside, restored if the second fails."""
    if _renameat2 is not None:
        if _renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
            return
    parked = b.with_name(f".{b.name}{TEMP_MARK}{os.getpid()}-parked")
    b.rename(parked)
    try:
        a.rename(b)
    except BaseException:
        parked.rename(b)
        raise
    parked.rename(a)


def remove_stale_temporaries(out: Path) -> None:
    """Remove temporary folders of ``out`` left by bakes whose process is gone."""
    for tmp in out.parent.glob(f".{glob.escape(out.name)}{TEMP_MARK}*"):
        pid = tmp.name[len(out.name) + 1 + len(TEMP_MARK) :].split("-", 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(tmp, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def _load_renameat2():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_renameat2 = _load_renameat2() if sys.platform.startswith("linux") else None


def source_path(folder: str | Path, record: dict) -> Path:
    """A recorded source of a bake (``meta["source"]`` or an entry of ``meta["sources"]``):
    absolute, or relative to the bake folder."""
    path = Path(record["path"])
    return path if path.is_absolute() else Path(folder) / path
