"""Measuring a change against the commit before it, side by side in one run.

A benchmark that compares two versions of bonevat runs the same measurement in child processes, one
importing the working tree's ``src/`` and one importing a baseline commit's ``src/`` (exported with
``git archive`` into ``build/baseline/<sha>/``), alternating the two round by round so that the
machine's noise falls on both alike. The ratio of the medians is what the documents quote.

The measurement itself is the bench script run with ``--worker ...``: it prints one JSON object as
its last line of standard output. The default baseline, :data:`DEFAULT_BASELINE`, is the commit
before the bake was split into stages and sped up (tagged ``bench-base-stages`` where tags travel).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the commit the current figures are compared against unless ``--against`` names another
DEFAULT_BASELINE = "01e4191"


def resolve(rev: str) -> str:
    """The full commit id of ``rev`` in this repository."""
    return subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--verify", f"{rev}^{{commit}}"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()


def checkout(rev: str) -> Path:
    """The ``src`` folder of commit ``rev``, exported once into ``build/baseline/<sha>/``."""
    sha = resolve(rev)
    root = REPO / "build" / "baseline" / sha
    src = root / "src"
    if not (src / "bonevat" / "__init__.py").exists():
        root.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(
            ["git", "-C", str(REPO), "archive", sha, "src"], capture_output=True, check=True
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(root)], input=archive, check=True)
    return src


def sources(against: str | None) -> dict[str, Path]:
    """{label: src folder}: "before" (the baseline commit, short id in the label) and "now"."""
    out = {}
    if against:
        out[f"before ({resolve(against)[:7]})"] = checkout(against)
    out["now"] = REPO / "src"
    return out


def run_worker(src: Path, script: Path, args: list[str], timeout: float = 3600) -> dict:
    """Run ``script --worker *args`` importing bonevat from ``src``; its last stdout line as JSON."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(src), str(script.parent), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, str(script), "--worker", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=REPO,
    )
    if proc.returncode != 0:
        cmd = f"{script.name} --worker {' '.join(args)}"
        raise RuntimeError(f"{cmd} under {src}: {proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def interleaved(srcs: dict[str, Path], script: Path, args: list[str], rounds: int) -> dict[str, list[dict]]:
    """Each source's worker results over ``rounds`` rounds, the order of the sources alternating."""
    results: dict[str, list[dict]] = {label: [] for label in srcs}
    labels = list(srcs)
    for r in range(rounds):
        for label in labels if r % 2 == 0 else labels[::-1]:
            results[label].append(run_worker(srcs[label], script, args))
    return results


def medians(runs: list[dict]) -> dict[str, float]:
    """The median of every numeric field over a list of worker results."""
    keys = [k for k, v in runs[0].items() if isinstance(v, int | float)]
    return {k: statistics.median(r[k] for r in runs) for k in keys}
