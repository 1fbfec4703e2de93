"""Read FBX and .blend sources through Blender (``bpy``, the ``blender`` extra), in a subprocess.

Blender imports the file with its own FBX importer (or opens the .blend) and writes it with its
own glTF exporter (:mod:`bonevat.io.blender_import_worker`); bonevat then reads that glTF with its
glTF reader, so everything after reading is the glTF pipeline. The Scene names the FBX / .blend
file (its path, its SHA-256, its clips' source) and records in ``source_info`` what the conversion
did: the file's unit scale and axes, the units and axes of the baked positions, Blender's version
and frame rate. Why through the glTF exporter rather than reading armature, actions and vertex
groups directly is in docs/sources.md.

``bpy`` is never imported here. A file Blender cannot read, one that crashes Blender or one it
does not finish within the time limit is refused with one line (:func:`run_import_worker`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from bonevat.errors import InputError
from bonevat.model import Scene

SUFFIXES = (".fbx", ".blend")
INSTALL_HINT = "pip install 'bonevat[blender]'"
WORKER = "bonevat.io.blender_import_worker"
#: Seconds Blender may take to import and export one source (``BONEVAT_BLENDER_TIMEOUT`` sets it):
#: past it the worker and everything it started are killed and the file is refused.
TIMEOUT = 600.0
TIMEOUT_VARIABLE = "BONEVAT_BLENDER_TIMEOUT"
#: Address space the worker may use, in GiB (``BONEVAT_BLENDER_MEMORY_GB`` sets it); by default
#: three quarters of the machine's memory, so that a file declaring more than it holds (a zlib
#: stream that inflates to tens of GiB) fails in Blender as a MemoryError, not in the OOM killer.
MEMORY_VARIABLE = "BONEVAT_BLENDER_MEMORY_GB"
#: The line prefix by which the worker states why it refused a file (its other output is Blender's).
REASON_MARK = "bonevat-worker-reason: "
#: Blender's conversions of the last few sources read in this process, by (path, SHA-256): a
#: bake and its verify, or verify and its Blender reference, convert a file once.
_CONVERTED: dict[tuple[str, str], tuple[bytes, dict]] = {}
_CACHE_SIZE = 4


def time_limit(timeout: float | None = None) -> float:
    """``timeout``, else ``BONEVAT_BLENDER_TIMEOUT``, else :data:`TIMEOUT` (seconds)."""
    if timeout is not None:
        return float(timeout)
    text = os.environ.get(TIMEOUT_VARIABLE, "").strip()
    try:
        value = float(text) if text else TIMEOUT
    except ValueError:
        value = TIMEOUT
    return value if value > 0 and math.isfinite(value) else TIMEOUT


def memory_limit() -> int | None:
    """Bytes of address space for the worker (see :data:`MEMORY_VARIABLE`); None: no limit."""
    text = os.environ.get(MEMORY_VARIABLE, "").strip()
    try:
        gib = float(text) if text else None
    except ValueError:
        gib = None
    if gib is not None and gib > 0 and math.isfinite(gib):
        return int(gib * (1 << 30))
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") * 3 // 4
    except (ValueError, OSError, AttributeError):
        return None


def worker_reason(stderr: str, returncode: int) -> str:
    """One line saying why the worker failed: its own stated reason, else how it ended (a
    signal, an exit status). Blender's other output (tracebacks, its own diagnostics) is never
    part of it."""
    reasons = [ln[len(REASON_MARK) :] for ln in stderr.splitlines() if ln.startswith(REASON_MARK)]
    if reasons:
        return reasons[-1].strip()
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"Blender crashed ({name}) while reading it"
    return f"Blender stopped while reading it (exit status {returncode}, no reason given)"


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()


def run_import_worker(path: Path, request: dict, timeout: float | None = None) -> dict:
    """Run the Blender import worker on ``request`` (``source`` filled in); its .npz arrays, if
    any. Raises InputError naming ``path`` when Blender is missing, refuses the file, crashes or
    runs past the time limit.

    The worker runs in its own session (a hang kills it and anything it started) with its
    temporary folder inside ours, so that a crash leaves nothing behind; its stderr (Blender's
    tracebacks and messages) is captured and shown only with ``BONEVAT_DEBUG=1``."""
    from bonevat.reference.blender import blender_available

    if not blender_available():
        raise InputError(path, "reading FBX and .blend files needs Blender's Python module", INSTALL_HINT)
    limit = time_limit(timeout)
    source = path.resolve()
    with tempfile.TemporaryDirectory(prefix="bonevat-blender-tmp-") as tmp:
        env = {**os.environ, "TMPDIR": tmp, "TEMP": tmp, "TMP": tmp}
        proc = subprocess.Popen(
            [sys.executable, "-m", WORKER],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=env,
            start_new_session=True,
        )
        try:
            _, err = proc.communicate(
                json.dumps(
                    {**request, "source": str(source), "memory": memory_limit(), "limit": limit}
                ).encode(),
                limit,
            )
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            proc.communicate()
            raise InputError(
                path,
                f"Blender did not finish reading it within {limit:g} s",
                f"{TIMEOUT_VARIABLE} sets the limit in seconds",
            ) from None
        finally:
            if proc.poll() is None:
                _kill_group(proc)
                proc.wait()
        stderr = err.decode("utf-8", "replace")
        if os.environ.get("BONEVAT_DEBUG"):
            sys.stderr.write(stderr)
        if proc.returncode != 0:
            raise InputError(path, worker_reason(stderr, proc.returncode))
    if not str(request["output"]).endswith(".npz"):
        return {}
    import numpy as np

    with np.load(request["output"]) as data:
        return {k: data[k] for k in data.files}


def read_blender_source(path: str | Path, timeout: float | None = None) -> Scene:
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
