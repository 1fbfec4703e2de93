"""Writing a bake to disk, all or nothing: into a temporary folder, renamed when complete."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from bonevat.errors import InputError
from bonevat.io.exr import write_exr
from bonevat.io.glb_writer import encode_glb
from bonevat.io.metadata import build_metadata, dumps
from bonevat.shaders import emit_shaders

METADATA_FILE = "bonevat.json"
SHADER_FOLDER = "shaders"
SOURCE_FOLDER = "source"


def write_bake(
    result, out_dir: str | Path, include_source: bool = False, build_hash: str | None = None
) -> Path:
    """Write ``result`` into ``out_dir`` (bonevat.json, <name>.exr, <name>.glb and shaders/ with the
    skinning shaders specialised for this bake); returns the folder.

    include_source : copy the source file into the folder and record it by a relative path (the
    demo does, since its source exists only while it bakes).
    build_hash : recorded as ``build_hash`` for ``bonevat batch`` to tell an up-to-date output.
    An existing ``out_dir`` is replaced only if it is empty or holds an earlier bake.
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / METADATA_FILE).exists())):
        raise InputError(out, "exists and is not a bonevat output folder", "choose another -o")
    out.parent.mkdir(parents=True, exist_ok=True)
    files = {"texture": f"{result.name}.exr", "meshes": f"{result.name}.glb"}
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)
    try:
        write_exr(tmp / files["texture"], result.image)
        meta = build_metadata(result, files)
        glb = encode_glb(
            result.meshes,
            result.character.scene.materials,
            extras={"bonevat": {"schema": meta["schema"], "metadata": METADATA_FILE}},
        )
        (tmp / files["meshes"]).write_bytes(glb)
        meta["shaders"] = {"folder": SHADER_FOLDER, **emit_shaders(meta, tmp / SHADER_FOLDER)}
        if build_hash:
            meta["build_hash"] = build_hash
        if include_source:
            src = Path(result.character.scene.path)
            (tmp / SOURCE_FOLDER).mkdir()
            shutil.copyfile(src, tmp / SOURCE_FOLDER / src.name)
            meta["source"]["path"] = meta["sources"][0]["path"] = f"{SOURCE_FOLDER}/{src.name}"
        (tmp / METADATA_FILE).write_text(dumps(meta))
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def source_path(folder: str | Path, record: dict) -> Path:
    """A recorded source of a bake (``meta["source"]`` or an entry of ``meta["sources"]``):
    absolute, or relative to the bake folder."""
    path = Path(record["path"])
    return path if path.is_absolute() else Path(folder) / path
