"""What reading USD in the confined worker costs, against reading it in the bake's own process.

Run from the repository root::

    python bench/bench_usd_worker.py                              # prints the Markdown section
    python bench/bench_usd_worker.py --write docs/benchmarks.md   # ... and replaces it there
    python bench/bench_usd_worker.py --rounds 1                   # a smoke run

Two small characters are authored with ``pxr`` into a temporary folder (tests/usd_rigs.py): the
two-joint box rig (.usda, 27 vertices) and CesiumMan (.usdc, 19 joints, 3,273 vertices, two
clips). For each, ``bonevat bake`` runs as a fresh child process (``run_measured``: wall time and
CPU time of that child alone), once reading through the worker (``read_usd``, as shipped) and
once with ``read_usd`` replaced by ``read_usd_here`` (the same reading in the bake's process,
unconfined), the order alternating round by round; then, in this process with USD already
imported, one read each way. Medians over the rounds; the ratios are worker / in-process.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _docs import write_sections
from _harness import machine_info, markdown_table, run_measured

REPO = Path(__file__).resolve().parents[1]
SECTION = "## USD read in the confined worker against in-process"
SHIM = """
import sys
from bonevat.cli import main
if sys.argv[1] == "in-process":
    import bonevat.io.usd_reader as reader
    reader.read_usd = reader.read_usd_here
sys.exit(main(["bake", sys.argv[2], "-o", sys.argv[3]]))
"""


def inputs(folder: Path) -> dict[str, Path]:
    sys.path.insert(0, str(REPO / "tests"))
    from usd_rigs import author_usdskel, box_rig

    cesium = REPO / "tests" / "assets" / "CesiumMan.glb"
    return {
        "box rig (.usda)": box_rig(folder / "box.usda"),
        "CesiumMan (.usdc)": author_usdskel(cesium, folder / "cesium.usdc"),
    }


def bake_round(path: Path, how: str, out: Path) -> tuple[float, float]:
    cmd = [sys.executable, "-c", SHIM, how, str(path), str(out)]
    code, wall, _, cpu = run_measured(cmd, stdout=subprocess.DEVNULL)
    if code != 0:
        raise SystemExit(f"bake of {path} ({how}) exited {code}")
    return wall, cpu


def read_once(path: Path, how: str) -> float:
    from bonevat.io import usd_open
    from bonevat.io.usd_reader import read_usd, read_usd_here

    usd_open._REPLIES.clear()  # a fresh worker every time, not the kept reply
    start = time.perf_counter()
    (read_usd if how == "worker" else read_usd_here)(path)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--write", type=Path)
    args = parser.parse_args()
    from bonevat.io.usd_open import containment

    hows = ("worker", "in-process")
    rows = []
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bonevat-usdbench-") as tmp:
        for name, path in inputs(Path(tmp)).items():
            bake = {h: [] for h in hows}
            read = {h: [] for h in hows}
            read_once(path, "in-process")  # USD imported and warm before the clock
            for r in range(args.rounds):
                for how in hows if r % 2 == 0 else hows[::-1]:
                    bake[how].append(bake_round(path, how, Path(tmp) / f"out-{how}-{r}"))
                    read[how].append(read_once(path, how))
            med = {h: [statistics.median(x[i] for x in bake[h]) for i in (0, 1)] for h in hows}
            rd = {h: statistics.median(read[h]) for h in hows}
            w, n = med["worker"], med["in-process"]
            rows.append(
                [
                    name,
                    f"{med['worker'][0]:.2f} s ({med['worker'][1]:.2f} s CPU)",
                    f"{med['in-process'][0]:.2f} s ({med['in-process'][1]:.2f} s CPU)",
                    f"{w[0] / n[0]:.2f}× ({w[1] / n[1]:.2f}× CPU)",
                    f"{rd['worker'] * 1e3:.0f} ms",
                    f"{rd['in-process'] * 1e3:.0f} ms",
                ]
            )
    head = ["input", "bake, worker", "bake, in-process", "ratio", "read, worker", "read, in-process"]
    text = "\n".join(
        [
            SECTION,
            "",
            f"`python bench/bench_usd_worker.py --rounds {args.rounds}`: `bonevat bake` as a fresh child "
            "process reading USD through the confined worker (containment: "
            f"{containment()}) or in its own process (`read_usd_here`, unconfined), alternating "
            f"round by round; medians of {args.rounds} rounds (wall time, and the child's CPU time). "
            "The read columns are one read in a process with USD already imported: the worker's "
            "figure is its start (Python, numpy, USD imported anew, plugins loaded, Landlock rules "
            "added) plus the read. Inputs authored by tests/usd_rigs.py. Load average (1 min) "
            f"{load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end: on a shared machine "
            "compare within a row, and the CPU times over the wall times.",
            "",
            *machine_info(),
            "",
            markdown_table(head, rows),
            "",
        ]
    )
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
