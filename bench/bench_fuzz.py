"""Reliability under bad input: a long mutation-fuzzing run, counted into docs/reliability.md.

    python bench/bench_fuzz.py [--count 10000] [--seed 0] [--jobs N] [--cli-share 0.1]
                               [--bases small|all] [--timeout 20] [--out docs/reliability.md]

Every mutant (see tests/fuzz/mutate.py) runs through the oracle of tests/fuzz/oracle.py: in-process
``bake`` + ``write_bake`` + ``inspect_file`` (``verify`` on every 8th), or, for a share of them,
the ``bonevat bake`` command in a subprocess. Each must bake with finite outputs or fail with one
clean line; everything else is an escape, grouped by kind, exception type and the innermost bonevat
frame. Up to three mutants of each group are saved under build/fuzz-escapes/ for triage.
"""

from __future__ import annotations

import argparse
import collections
import os
import platform
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

from _docs import write_sections  # noqa: E402
from fuzz.mutate import BASES, SMALL_BASES  # noqa: E402
from fuzz.runner import Task, cpu_jobs, run_and_collect  # noqa: E402

import bonevat  # noqa: E402


def tasks_for(count: int, seed: int, cli_share: float, bases: tuple[str, ...]) -> list[Task]:
    every = max(1, round(1 / cli_share)) if cli_share > 0 else 0
    return [
        Task(s, "cli" if every and (s - seed) % every == every - 1 else "api", bases, verify=s % 8 == 0)
        for s in range(seed, seed + count)
    ]


def document(results, seconds: float, args, command: str) -> str:
    outcomes = [o for _, o, _ in results]
    by_status = collections.Counter(o.status for o in outcomes)
    by_mode = collections.Counter(o.mode for o in outcomes)
    groups: dict[str, list] = collections.defaultdict(list)
    for task, o, path in results:
        for key in dict.fromkeys(f.key for f in o.failures):
            groups[key].append((task, o, path))
    lines = [
        "# Reliability under bad input",
        "",
        "Every input that cannot be baked must fail with one line on stderr naming the file, exit status 2,",
        "no traceback and nothing written; every input that bakes must write only finite numbers; no file",
        "outside the source's folder may be read. A structure-aware mutation fuzzer checks it",
        "(`tests/fuzz/`: mutator, oracle and worker pool; `tests/test_fuzz.py` runs a short slice of it in",
        "the suite and `tests/fuzz_cases/` holds the regression mutants).",
        "",
        f"Regenerate: `{command}`",
        "",
        f"bonevat {bonevat.__version__}, Python {platform.python_version()}, {platform.machine()}, "
        f"{cpu_jobs()} cores available, {args.jobs} worker(s).",
        "",
        "| | count |",
        "|---|---:|",
        f"| mutants run | {len(outcomes):,} ({by_mode['api']:,} in-process, "
        f"{by_mode['cli']:,} through the command) |",
        f"| clean errors | {by_status['clean']:,} |",
        f"| successful bakes | {by_status['baked']:,} |",
        f"| escapes (mutants breaking the contract) | {by_status['failed']:,} |",
        f"| time | {seconds:,.0f} s ({len(outcomes) / seconds:.1f} mutants/s) |",
        "",
    ]
    if groups:
        lines += [
            "## Escapes by site",
            "",
            "kind, exception type and the innermost bonevat frame; one saved mutant per row (under",
            "`build/fuzz-escapes/`, not committed; its README.txt says how to reproduce it).",
            "",
            "| mutants | escape | example mutation | reproducer |",
            "|---:|---|---|---|",
        ]
        for key, items in sorted(groups.items(), key=lambda kv: -len(kv[1])):
            task, o, path = next(((t, o, p) for t, o, p in items if p), items[0])
            what = "; ".join(o.mutations)[:140].replace("|", "\\|").replace("\n", "\\n")
            where = path.relative_to(ROOT) if path and path.is_relative_to(ROOT) else path
            lines.append(
                f"| {len(items)} | `{key}` | seed {o.seed} ({o.mode}, {o.base}): {what} | `{where}` |"
            )
        lines.append("")
    else:
        lines += ["No escapes.", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0, help="first seed; mutants use seed .. seed+count-1")
    ap.add_argument("--jobs", type=int, default=cpu_jobs())
    ap.add_argument("--cli-share", type=float, default=0.1, help="share of mutants run through the command")
    ap.add_argument("--bases", choices=["small", "all"], default="all")
    ap.add_argument("--timeout", type=float, default=20.0, help="seconds per mutant before it is a timeout")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "reliability.md")
    ap.add_argument("--escapes", type=Path, default=ROOT / "build" / "fuzz-escapes")
    args = ap.parse_args()
    bases = SMALL_BASES if args.bases == "small" else tuple(BASES)
    tasks = tasks_for(args.count, args.seed, args.cli_share, bases)
    command = " ".join(["python", "bench/bench_fuzz.py", *map(shlex.quote, sys.argv[1:])])

    from tqdm import tqdm

    counts = collections.Counter()
    bar = tqdm(total=len(tasks), unit="mutant", file=sys.stderr, smoothing=0.05)

    def progress(outcome) -> None:
        counts[outcome.status] += 1
        bar.set_postfix(clean=counts["clean"], baked=counts["baked"], escapes=counts["failed"], refresh=False)
        bar.update()

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    t0 = time.perf_counter()
    results = run_and_collect(
        tasks, jobs=args.jobs, timeout=args.timeout, save_to=args.escapes, per_group=3, progress=progress
    )
    bar.close()
    seconds = time.perf_counter() - t0
    results.sort(key=lambda r: r[0].seed)
    text = document(results, seconds, args, command)
    write_sections(args.out, text)  # other benches' sections (bench_fuzz_files.py) stay
    print(text)


if __name__ == "__main__":
    main()
