"""Read FBX and .blend sources through Blender (``bpy``, the ``blender`` extra), in a subprocess.

Blender imports the file with its own FBX importer (or opens the .blend) and writes it with its
own glTF exporter (:mod:`bonevat.io.blender_import_worker`); bonevat then reads that glTF with its
glTF reader, so everything after reading is the glTF pipeline. The Scene names the FBX / .blend
file (its path, its SHA-256, its clips' source) and records in ``source_info`` what the conversion
did: the file's unit scale and axes, the units and axes of the baked positions, Blender's version
and frame rate. Why through the glTF exporter rather than reading armature, actions and vertex
groups directly is in docs/sources.md.

``bpy`` is never imported here; the subprocess runner is :mod:`bonevat.reference.blender`'s.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

from bonevat.errors import InputError
from bonevat.model import Scene

SUFFIXES = (".fbx", ".blend")
INSTALL_HINT = "pip install 'bonevat[blender]'"
WORKER = "bonevat.io.blender_import_worker"
#: Seconds Blender may take to import and export one source.
TIMEOUT = 600.0
#: Blender's conversions of the last few sources read in this process, by (path, SHA-256): a
#: bake and its verify, or verify and its Blender reference, convert a file once.
_CONVERTED: dict[tuple[str, str], tuple[bytes, dict]] = {}
_CACHE_SIZE = 4


def _worker_problem(exc: Exception, source: Path) -> str:
    """The worker's one-line reason out of a BlenderError's text."""
    text = str(exc)
    marker = f"{source}: "
    return text.split(marker, 1)[1] if marker in text else text


def run_import_worker(path: Path, request: dict, timeout: float = TIMEOUT) -> dict:
    """Run the Blender import worker on ``request`` (``source`` filled in); its .npz arrays, if
    any. Raises InputError naming ``path`` when Blender is missing or refuses the file."""
    from bonevat.reference.blender import BlenderError, _run_worker, blender_available

    if not blender_available():
        raise InputError(path, "reading FBX and .blend files needs Blender's Python module", INSTALL_HINT)
    source = path.resolve()
    try:
        return _run_worker({**request, "source": str(source)}, timeout, module=WORKER)
    except BlenderError as exc:
        raise InputError(path, _worker_problem(exc, source)) from None


def read_blender_source(path: str | Path, timeout: float = TIMEOUT) -> Scene:
    """Read ``path`` (.fbx or .blend) into a Scene through Blender. Raises InputError."""
    from bonevat.io.gltf_reader import read_gltf

    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise InputError(path, f"unsupported file type '{path.suffix}'", "Blender sources are .fbx or .blend")
    if not path.is_file():
        raise InputError(path, "does not exist" if not path.exists() else "is not a file")
    raw = path.read_bytes()
    digest = hashlib.sha256(raw).hexdigest()
    with tempfile.TemporaryDirectory(prefix="bonevat-convert-") as tmp:
        glb, meta = Path(tmp) / "converted.glb", Path(tmp) / "converted.json"
        key = (str(path.resolve()), digest)
        if key in _CONVERTED:
            glb.write_bytes(_CONVERTED[key][0])
            info = _CONVERTED[key][1]
        else:
            run_import_worker(path, {"task": "convert", "output": str(glb), "meta": str(meta)}, timeout)
            info = json.loads(meta.read_text())
            _CONVERTED[key] = (glb.read_bytes(), info)
            while len(_CONVERTED) > _CACHE_SIZE:
                _CONVERTED.pop(next(iter(_CONVERTED)))
        try:
            scene = read_gltf(glb)
        except InputError as exc:
            raise InputError(path, f"{exc.problem} (in Blender's glTF export of it)", exc.fix) from None
    scene.path = str(path)
    scene.sha256 = digest
    for clip in scene.clips:
        clip.source = str(path)
    record = {
        "format": info["format"],
        "converter": f"Blender {info['blender']} ({'FBX importer' if info['format'] == 'fbx' else '.blend'}"
        " + glTF exporter)",
        "fps": info["fps"],
        "meters_per_unit": info["unit_scale_length"],
        "up_axis": "Y",
    }
    if info["format"] == "fbx":
        record["file_meters_per_unit"] = info["meters_per_unit"]
        record["file_up_axis"] = info["up_axis"]
        record["file_forward_axis"] = info["forward_axis"]
    scene.source_info = record
    for name in info.get("images_dropped", []):
        scene.notes.append(f"image '{name}' is outside the source's folder or missing; not carried")
    return scene
