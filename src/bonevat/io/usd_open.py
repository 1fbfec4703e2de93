"""Every USD file is read in a confined worker process; this is the caller's side.

:func:`contained_call` runs a reading function (``"module:function"``, called as
``function(source, *args)``) in :mod:`bonevat.io.usd_worker` and returns its result, which the
function builds from plain data (numpy arrays, bonevat's model classes) while the stage is open,
so that no USD object and no lazily read value outlives the worker.
:func:`bonevat.io.usd_reader.read_usd` and :func:`bonevat.reference.usd.usd_positions` read
through it; ``contained_call(path, "bonevat.io.usd_reader:read_usd_here")`` is one read.

What that guarantees:

* **Containment** (``containment() == "landlock"``: Linux with Landlock, 5.13 and later): the
  worker's kernel lets it open for reading only the regular files below the source's folder
  whose suffix is a USD format's, and the packages of bonevat and numpy (which hold none), and
  write nothing. Every asset USD would open elsewhere (an absolute sublayer in a .usdz, a
  symlink, a search-path lookup from the working directory, a value clip) fails to open, and the
  failure refuses the file (:func:`check_composed`,
  :func:`bonevat.io.usd_worker.failed_opens`). A FIFO or device node is never readable, so it
  cannot block the read. Without Landlock (``"none"``: other systems, older kernels,
  ``BONEVAT_USD_CONTAIN=none``) the same worker runs with only bonevat's own walk of the layer
  dependencies (:func:`bonevat.io.usd_reader._check_layers`): routes it does not follow (those
  above) are not refused, and may read outside the folder.
* **Crashes and hangs**: a worker killed by a signal (deep nesting overflows USD's stack), one
  past the time limit (:data:`TIMEOUT`, ``BONEVAT_USD_TIMEOUT``) and every exception USD raises
  become one :class:`~bonevat.errors.InputError` naming the file; nothing is written. USD's own
  diagnostics go to the worker's stderr, which is never printed (its last line may end the
  error's text when the worker gave no reply).
* **The reply**: unpickled with only bonevat's model classes and numpy arrays allowed, so a worker
  subverted by a hostile file cannot run code in this process through it.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path

from bonevat.errors import InputError, one_line

WORKER = "bonevat.io.usd_worker"
#: The suffixes of usd-core's file formats (``Sdf.FileFormat.FindAllFileFormatExtensions``); a
#: worker that reports others (a format plugin) is not answered from the cache.
LAYER_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
#: Seconds one read may take (``BONEVAT_USD_TIMEOUT`` overrides it).
TIMEOUT = 600.0
#: ``BONEVAT_USD_CONTAIN=none`` runs the worker without Landlock even where the kernel has it.
CONTAIN_VARIABLE = "BONEVAT_USD_CONTAIN"


class UsdWorkerBug(RuntimeError):
    """The worker failed in bonevat's own code (a bug, not the file's fault)."""


def containment() -> str:
    """``"landlock"`` where the worker confines itself with Landlock, else ``"none"``."""
    from bonevat.io import landlock

    if os.environ.get(CONTAIN_VARIABLE, "").lower() == "none":
        return "none"
    return "landlock" if landlock.abi_version() >= 1 else "none"


def timeout() -> float:
    raw = os.environ.get("BONEVAT_USD_TIMEOUT")
    try:
        return float(raw) if raw else TIMEOUT
    except ValueError:
        return TIMEOUT


_MODEL = {"Node", "Channel", "Clip", "Skin", "Primitive", "Mesh", "Scene"}
_NUMPY = {
    ("numpy", "dtype"),
    ("numpy", "ndarray"),
    *(
        (f"numpy.{core}.{mod}", fn)
        for core in ("core", "_core")
        for mod, fn in [("numeric", "_frombuffer"), ("multiarray", "_reconstruct"), ("multiarray", "scalar")]
    ),
}


class _ReplyUnpickler(pickle.Unpickler):
    """Unpickles plain data, numpy arrays and bonevat's model classes; nothing else."""

    def find_class(self, module: str, name: str):
        if (module == "bonevat.model" and name in _MODEL) or (module, name) in _NUMPY:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"the USD worker's reply names {module}.{name}")


def load_reply(data: bytes) -> tuple:
    """The worker's reply tuple out of its stdout bytes."""
    return _ReplyUnpickler(io.BytesIO(data)).load()


def _worker_env() -> dict[str, str]:
    import bonevat

    env = dict(os.environ)
    # the worker imports this bonevat, whatever the working directory
    here = str(Path(bonevat.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join([here, *filter(None, [os.environ.get("PYTHONPATH")])])
    # one thread until the worker is confined: numpy's BLAS would start its pool on import
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[name] = "1"
    env["PXR_AR_DEFAULT_SEARCH_PATH"] = ""
    env.pop("PXR_WORK_THREAD_LIMIT", None)
    return env


def _last_line(stderr: bytes) -> str:
    lines = [ln.strip() for ln in stderr.decode("utf-8", "replace").splitlines() if ln.strip()]
    return one_line(lines[-1])[:200] if lines else ""


#: The last few successful replies, by request and the state of every file the worker could
#: read (:func:`_fingerprint`): a bake and its verify read a source once in one process.
_REPLIES: dict[tuple, bytes] = {}
_CACHE_SIZE = 8


def _fingerprint(path: Path) -> tuple | None:
    """(name, size, mtime, inode) of every USD layer below ``path``'s folder: under Landlock
    every file the worker could read (bonevat's own code aside). None past the walk's limit."""
    from bonevat.io.usd_worker import layer_files

    files = layer_files(os.path.dirname(os.path.realpath(path)), LAYER_SUFFIXES)
    if files is None:
        return None
    state = []
    for f in sorted(files):
        try:
            st = os.stat(f, follow_symlinks=False)
        except OSError:
            return None
        state.append((f, st.st_size, st.st_mtime_ns, st.st_ino))
    return tuple(state)


def contained_call(path: str | Path, call: str, *args, limit: float | None = None):
    """``function(path, *args)`` of ``call`` (``"module:function"``) run in the USD worker; its
    result. ``args`` must be JSON values. Raises InputError naming ``path`` for anything the file
    causes (USD's errors, a crash, the time limit). A request made before, on the same files
    under Landlock, is answered from a copy of the earlier reply."""
    path = Path(path)
    limit = timeout() if limit is None else limit
    request = {"source": str(path), "call": call, "args": list(args), "contain": containment()}
    key = None
    if request["contain"] == "landlock":
        state = _fingerprint(path)
        key = None if state is None else (json.dumps(request), str(Path.cwd()), state)
    if key in _REPLIES:
        return load_reply(_REPLIES[key])[1]
    try:
        proc = subprocess.run(
            [sys.executable, "-P", "-m", WORKER],  # -P: nothing imported from the working directory
            input=json.dumps(request).encode(),
            capture_output=True,
            timeout=limit,
            env=_worker_env(),
            check=False,
        )
    except subprocess.TimeoutExpired:
        raise InputError(
            path, f"USD did not finish reading it within {limit:g} s (a layer that never ends?)"
        ) from None
    if proc.returncode < 0:
        try:
            name = signal.Signals(-proc.returncode).name
        except ValueError:
            name = f"signal {-proc.returncode}"
        why = {
            "SIGKILL": "killed: out of memory?",
            "SIGSEGV": "the file is damaged or nests prims too deeply",
            "SIGBUS": "the file is damaged or changed while it was read",
        }.get(name, "the file is damaged")
        raise InputError(path, f"USD crashed reading it ({name}): {why}")
    try:
        reply = load_reply(proc.stdout)
    except Exception:
        why = _last_line(proc.stderr) or f"exit status {proc.returncode}"
        raise InputError(path, f"USD stopped while reading it ({why})") from None
    kind = reply[0]
    if kind == "ok":
        if key is not None and tuple(reply[2]) == LAYER_SUFFIXES:
            _REPLIES[key] = proc.stdout
            while len(_REPLIES) > _CACHE_SIZE:
                _REPLIES.pop(next(iter(_REPLIES)))
        return reply[1]
    if kind == "input":
        raise InputError(path, reply[1], reply[2])
    if kind == "usd":
        raise InputError(path, reply[1])
    raise UsdWorkerBug(f"reading {one_line(str(path))}: {reply[1]}\n{reply[2]}")


def check_composed(stage, path: str | Path) -> None:
    """Refuse a stage USD composed with errors: a layer, reference or payload it could not open
    (missing, outside the folder the worker may read, or not USD), an arc to nothing, a cycle.
    USD itself goes on without what failed; bonevat bakes only the stage as authored."""
    errors = stage.GetCompositionErrors()
    if errors:
        text = str(errors[0]).split("; skipping")[0].rstrip(".")
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise InputError(path, f"does not compose: {text}{more}")
