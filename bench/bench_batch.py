"""``bonevat batch --jobs N``: BLAS threads per worker, shared out among the jobs or left as they are.

Run from the repository root::

    python bench/bench_batch.py --write docs/benchmarks.md

Each round bakes the same items (the test assets, each twice, at 30 fps) through ``run_batch`` with
``--jobs`` workers, once with every worker's BLAS pool left at the machine's size
(``blas_threads=0``) and once shared out (the default, :func:`bonevat.batch.worker_blas_threads`),
the order alternating round by round; each run writes into fresh folders, so nothing is skipped as
up to date. Medians of the rounds' wall times, and their ratio.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from _docs import write_sections
from _harness import machine_info, markdown_table

from bonevat.batch import Item, run_batch, worker_blas_threads

SECTION = "## Batch baking: BLAS threads per worker"
ASSETS = Path(__file__).resolve().parents[1] / "tests" / "assets"
NAMES = ("RiggedSimple", "CesiumMan", "Soldier", "RobotExpressive")


def items(out: Path, copies: int) -> list[Item]:
    return [
        Item(f"{n}-{k}", (str(ASSETS / f"{n}.glb"),), str(out / f"{n}-{k}"), {"fps": 30.0})
        for k in range(copies)
        for n in NAMES
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--copies", type=int, default=2, help="times each asset is baked per run")
    ap.add_argument("--write", type=Path)
    args = ap.parse_args()
    shared = worker_blas_threads(args.jobs)
    variants = {"left as the libraries set them": 0, f"shared out: {shared} per worker": None}
    times: dict[str, list[float]] = {k: [] for k in variants}
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bonevat-batch-") as tmp:
        for r in range(args.rounds):
            order = list(variants) if r % 2 == 0 else list(variants)[::-1]
            for label in order:
                out = Path(tmp) / f"r{r}-{variants[label]}"
                batch = items(out, args.copies)
                t0 = time.perf_counter()
                outcomes = run_batch(batch, jobs=args.jobs, blas_threads=variants[label])
                times[label].append(time.perf_counter() - t0)
                failed = [o for o in outcomes if o.status != "baked"]
                if failed:
                    raise SystemExit(f"{failed[0].name}: {failed[0].status} {failed[0].message}")
                print(f"round {r}: {label}: {times[label][-1]:.1f} s", flush=True)
    base = statistics.median(times[next(iter(variants))])
    rows = []
    for label, t in times.items():
        med = statistics.median(t)
        rows.append([label, f"{med:.1f}", ", ".join(f"{x:.1f}" for x in t), f"{base / med:.2f}×"])
    text = "\n".join(
        [
            SECTION,
            "",
            f"`python bench/bench_batch.py --jobs {args.jobs} --rounds {args.rounds} --copies {args.copies}"
            f" --write docs/benchmarks.md`: {len(NAMES) * args.copies} bakes ({', '.join(NAMES)}, each "
            f"{args.copies}×, 30 fps) through `run_batch` with {args.jobs} workers on {os.cpu_count()} "
            "cores, the two settings alternating round by round; medians of the rounds' wall times. "
            f"Load average (1 min) at the start {load_start:.1f}, at the end {os.getloadavg()[0]:.1f}: "
            "other work on the machine adds to the contention this measures.",
            "",
            *machine_info(),
            "",
            markdown_table(["BLAS threads per worker", "median s", "rounds s", "speed-up"], rows),
            "",
        ]
    )
    print(text)
    if args.write:
        write_sections(args.write, text)


if __name__ == "__main__":
    main()
