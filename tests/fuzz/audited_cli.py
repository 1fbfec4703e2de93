"""``bonevat`` exactly as its console script runs it (``bonevat.cli:main``), under an audit hook.

The hook refuses to open any file outside the folders in ``BONEVAT_FUZZ_ALLOW`` (and Python's own
install), and appends each refused path with the innermost bonevat frame to ``BONEVAT_FUZZ_AUDIT``.
It prints nothing, so the command's stdout and stderr are what a user would see.
"""

import os
import sys
import traceback


class OutsideRead(BaseException):
    """A file outside the source folder was opened."""


def _allowed() -> list[str]:
    paths = [p for p in os.environ.get("BONEVAT_FUZZ_ALLOW", "").split(os.pathsep) if p]
    paths += [p for p in sys.path if p and os.path.isdir(p)]
    paths += [sys.prefix, sys.base_prefix, "/dev/null", f"/proc/{os.getpid()}"]  # threadpoolctl reads maps
    # numba, imported with bonevat's compiled kernels, reads the CPU's features and its own cache
    paths += ["/proc/cpuinfo", "/sys/devices/system/cpu", os.path.expanduser("~/.cache/numba")]
    paths += [os.environ.get("NUMBA_CACHE_DIR", "")] if os.environ.get("NUMBA_CACHE_DIR") else []
    return [os.path.realpath(p).rstrip("/") for p in paths]


ALLOWED = _allowed()
LOG = os.environ.get("BONEVAT_FUZZ_AUDIT")
_busy = False


def _site() -> str:
    for fr in reversed(traceback.extract_stack()):
        if f"{os.sep}bonevat{os.sep}" in fr.filename and "fuzz" not in fr.filename:
            return f"bonevat/{fr.filename.rsplit(os.sep + 'bonevat' + os.sep, 1)[1]}:{fr.lineno}"
    return "?"


def _hook(event, args):
    global _busy
    if event != "open" or _busy or LOG is None:
        return
    path, mode = args[0], args[1]
    if isinstance(path, int) or path is None:
        return
    if isinstance(mode, str) and mode and not any(c in mode for c in "r+"):
        return
    name = os.fsdecode(path)
    real = os.path.realpath(os.path.abspath(name))
    if not os.path.isabs(name) and not os.path.lexists(real):
        return  # relative to a dir_fd (shutil.rmtree), not to the working directory
    if any(real == a or real.startswith(a + "/") for a in ALLOWED):
        return
    _busy = True
    try:
        with open(LOG, "a") as f:
            f.write(f"{real}\t{_site()}\n")
    finally:
        _busy = False
    raise OutsideRead(f"opened {real!r}")


if __name__ == "__main__":
    sys.addaudithook(_hook)
    from bonevat.cli import main

    sys.exit(main())
