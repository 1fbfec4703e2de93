"""What every benchmark shares: the machine and source description, Markdown tables, peak memory.

Each ``bench_*.py`` script holds only what it measures and imports these (run from the repository
root, ``python bench/bench_x.py``, the script's folder is on ``sys.path``).
"""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import bonevat


def markdown_table(head: list[str], rows: list[list[str]], right: set[int] | None = None) -> str:
    """A Markdown table; columns in ``right`` (default: all but the first) are right-aligned."""
    right = set(range(1, len(head))) if right is None else right
    rule = ["---:" if i in right else "---" for i in range(len(head))]
    lines = [head, rule, *rows]
    return "\n".join("| " + " | ".join(r) + " |" for r in lines)


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far (MiB); 0 where the platform cannot say."""
    try:
        import resource
    except ImportError:
        return 0.0
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kib / (2**20 if sys.platform == "darwin" else 2**10)


def run_measured(cmd: list[str], **popen) -> tuple[int, float, float, float]:
    """Run ``cmd`` as a fresh child process → (exit status, wall seconds, peak resident MiB, CPU
    seconds).

    The peak and the CPU time (user + system, every thread) are the kernel's ru_maxrss and
    ru_utime + ru_stime of that one child (os.wait4), so each command is measured alone, with
    nothing of this process or earlier children in it. On a shared machine the CPU time moves far
    less with the load than the wall time does. Linux and macOS only.
    """
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, **popen)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    kib = usage.ru_maxrss / (1024 if sys.platform == "darwin" else 1)
    return proc.returncode, wall, kib / 1024, usage.ru_utime + usage.ru_stime


def source_state() -> tuple[str, str]:
    """(a line naming the bonevat source that was measured, a digest of its .py files).

    The digest is taken again at the end of the run: an edit to src/ mid-run is then reported
    (the running process keeps the modules it imported at the start).
    """
    src = Path(bonevat.__file__).resolve().parent
    digest = hashlib.sha256()
    for f in sorted(src.rglob("*.py")):
        digest.update(f.relative_to(src).as_posix().encode() + b"\0" + f.read_bytes())
    line = f"bonevat {bonevat.__version__} from `{src}`"
    try:
        run = lambda *a: subprocess.run(  # noqa: E731
            ["git", "-C", str(src), *a], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()
        head = run("rev-parse", "--short", "HEAD")
        dirty = [x for x in run("status", "--porcelain", "--", ".").splitlines() if x.strip()]
        line += f", git commit {head}"
        line += (
            f" with {len(dirty)} uncommitted change(s) under src/" if dirty else ", no uncommitted changes"
        )
    except (OSError, subprocess.SubprocessError):
        pass
    return line + f" (sources digest {digest.hexdigest()[:12]})", digest.hexdigest()


def machine_info() -> list[str]:
    """Markdown list lines: platform, CPU and memory, Python and numpy, BLAS thread settings."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    threads = {
        k: os.environ[k]
        for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
        if k in os.environ
    }
    return [
        f"- platform: {platform.platform()}",
        f"- CPU: {cpu}, {os.cpu_count()} logical cores{mem}",
        f"- Python {platform.python_version()} ({platform.python_implementation()}), numpy {np.__version__}",
        f"- thread settings: {threads or 'none set (numpy/BLAS defaults)'}",
    ]
