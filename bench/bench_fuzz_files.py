"""The long USD and FBX mutation campaigns, counted into docs/reliability.md.

    python bench/bench_fuzz_files.py [--usd 2000] [--fbx 500] [--seed 0] [--jobs 1] [--timeout 90]
                                     [--log build/fuzz-files.jsonl] [--report-only]

Every mutant (tests/fuzz/usd_mutate.py, tests/fuzz/fbx_mutate.py, over the seeds of
tests/fuzz/seeds.py) runs through the ``bonevat bake`` command (tests/fuzz/oracle.py ``run_cli``):
it must exit 0 with valid outputs or exit 2 with one stderr line naming the file and nothing
written; anything else (another exit status, a traceback, a signal, a run past the limit, a file
opened in the canary folder, seen by inotify, or anything left in TMPDIR) is an escape. USD and FBX
mutants are interleaved (``--usd-per-fbx``, four to one), so a run cut short still samples both; each outcome
is appended to the log as it finishes, and the report is written from the log, with the commit
the mutants ran on. Up to three mutants of each escape class are saved under build/fuzz-escapes/.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

from _docs import write_sections  # noqa: E402
from fuzz.runner import Task, run_tasks, save_mutant  # noqa: E402

#: Seeds of the campaigns start here, apart from the CI slice's (tests/test_fuzz.py uses 0..).
USD_SEED, FBX_SEED = 1_000_000, 2_000_000
HEADING = "## USD and FBX mutation campaigns"


def tasks_for(usd: int, fbx: int, seed: int, usd_per_fbx: int = 4) -> list[Task]:
    u = [Task(USD_SEED + seed + k, "cli", family="usd") for k in range(usd)]
    f = [Task(FBX_SEED + seed + k, "cli", family="fbx") for k in range(fbx)]
    out = []
    while u or f:
        out += [u.pop(0) for _ in range(min(usd_per_fbx, len(u)))]
        if f:
            out.append(f.pop(0))
    return out


def _commit() -> str:
    if os.environ.get("BONEVAT_FUZZ_COMMIT"):  # a snapshot outside git names its commit
        return os.environ["BONEVAT_FUZZ_COMMIT"]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "src"], cwd=ROOT, capture_output=True, text=True
        )
        return head.stdout.strip() + (" (src modified)" if dirty.stdout.strip() else "")
    except OSError:
        return "?"


def _record(task: Task, outcome, saved: Path | None, commit: str) -> dict:
    return {
        "family": task.family,
        "seed": task.seed,
        "base": outcome.base,
        "status": outcome.status,
        "seconds": round(outcome.seconds, 2),
        "mutations": outcome.mutations,
        "message": outcome.message[:300],
        "failures": [{"key": f.key, "kind": f.kind, "detail": f.detail[:300]} for f in outcome.failures],
        "saved": str(saved.relative_to(ROOT)) if saved and saved.is_relative_to(ROOT) else None,
        "commit": commit,
    }


def _escape_class(rec: dict) -> str:
    """One name per cause: the first failure's kind and where; USD's raw diagnostics by kind."""
    f = rec["failures"][0]
    if f["kind"] == "stderr" and "posix_madvise" in f["detail"]:
        return "USD's posix_madvise message printed raw (2 lines)"
    if f["kind"] == "outside-read":
        return f"outside read ({'inotify' if f['key'].endswith(' os') else 'audit hook'})"
    if f["kind"] == "exit-status":  # named by the exception the command's last-resort handler caught
        caught = next((g["key"] for g in rec["failures"] if g["kind"] == "exception"), None)
        if caught:
            return f"exit 70: {caught.removeprefix('exception ')}"
        status = f["detail"].split(":")[0].removeprefix("exit status ")
        if status.lstrip("-").isdigit() and int(status) < 0:
            return f"killed by {signal.Signals(-int(status)).name}"
        return f["detail"][:60]
    return f["key"]


def report(records: list[dict], command: str, jobs: int) -> str:
    lines = [HEADING, ""]
    lines += [
        "Mutants of UsdSkel rigs (written by Blender 5.0's USD exporter and authored with pxr; .usda,",
        ".usdc, .usdz) and of FBX / .blend files written by Blender's exporters, each run through the",
        "`bonevat bake` command (`tests/fuzz/oracle.py` `run_cli`): exit 0 with valid outputs, or exit 2",
        "with one stderr line naming the file and nothing written. Anything else is an escape: another",
        "exit status, a traceback, a signal, a run past the time limit, a file opened in the canary folder",
        "(watched with inotify, so reads from USD's C++ and from Blender count), anything left in the",
        "command's TMPDIR.",
        "",
        f"Regenerate: `{command}`",
        "",
    ]
    commits = sorted({r["commit"] for r in records})
    lines.append(
        f"Ran on commit {', '.join(commits)}, Python {platform.python_version()}, {platform.machine()}, "
        f"{len(os.sched_getaffinity(0))} cores available, {jobs} worker(s)."
    )
    lines += ["", "| | USD | FBX / .blend |", "|---|---:|---:|"]
    by = {fam: [r for r in records if r["family"] == fam] for fam in ("usd", "fbx")}
    for label, pick in [
        ("mutants run", lambda rs: len(rs)),
        ("clean errors", lambda rs: sum(r["status"] == "clean" for r in rs)),
        ("successful bakes", lambda rs: sum(r["status"] == "baked" for r in rs)),
        ("escapes", lambda rs: sum(r["status"] == "failed" for r in rs)),
        ("time", lambda rs: f"{sum(r['seconds'] for r in rs):,.0f} s"),
    ]:
        lines.append(f"| {label} | {pick(by['usd'])} | {pick(by['fbx'])} |")
    lines.append("")
    for fam, title in (("usd", "USD"), ("fbx", "FBX / .blend")):
        groups: dict[str, list[dict]] = collections.defaultdict(list)
        for r in by[fam]:
            if r["failures"]:
                groups[_escape_class(r)].append(r)
        if not groups:
            lines += [f"{title}: no escapes in {len(by[fam])} mutants.", ""]
            continue
        lines += [f"{title} escapes by class (one example each; its mutant under `build/fuzz-escapes/`):", ""]
        lines += ["| mutants | class | example | reproducer |", "|---:|---|---|---|"]
        for key, items in sorted(groups.items(), key=lambda kv: -len(kv[1])):
            ex = next((r for r in items if r["saved"]), items[0])
            what = "; ".join(ex["mutations"])[:140].replace("|", "\\|").replace("\n", "\\n")
            example = f"seed {ex['seed']} ({ex['base']}): {what}"
            where = f"`{ex['saved']}`" if ex["saved"] else "regenerate it from its seed"
            lines.append(f"| {len(items)} | `{key[:120]}` | {example} | {where} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--usd", type=int, default=2000)
    ap.add_argument("--fbx", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0, help="offset of the first seed of each family")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--usd-per-fbx", type=int, default=4, help="USD mutants run between two FBX ones")
    ap.add_argument("--timeout", type=float, default=90.0, help="seconds per mutant before it is a hang")
    ap.add_argument("--log", type=Path, default=ROOT / "build" / "fuzz-files.jsonl")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "reliability.md")
    ap.add_argument("--escapes", type=Path, default=ROOT / "build" / "fuzz-escapes")
    ap.add_argument("--report-only", action="store_true", help="write the report from the log, run nothing")
    args = ap.parse_args()
    argv = [a for a in sys.argv[1:] if a != "--report-only"]
    command = " ".join(["python", "bench/bench_fuzz_files.py", *map(shlex.quote, argv)])
    if not args.report_only:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        tasks = tasks_for(args.usd, args.fbx, args.seed, args.usd_per_fbx)
        done = set()
        if args.log.exists():
            done = {(r["family"], r["seed"]) for r in map(json.loads, args.log.read_text().splitlines())}
        tasks = [t for t in tasks if (t.family, t.seed) not in done]
        commit = _commit()
        args.log.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        with args.log.open("a") as log:
            for n, (task, outcome, saved) in enumerate(
                _collect(tasks, args.jobs, args.timeout, args.escapes), start=1
            ):
                log.write(json.dumps(_record(task, outcome, saved, commit)) + "\n")
                log.flush()
                if n % 25 == 0:
                    print(
                        f"{n}/{len(tasks)} in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True
                    )
    records = [json.loads(x) for x in args.log.read_text().splitlines()] if args.log.exists() else []
    text = report(records, command, args.jobs)
    write_sections(args.out, text)
    print(text)


def _collect(tasks, jobs, timeout, escapes):
    """Yield (task, outcome, saved path) as each finishes (run_and_collect, one at a time)."""
    per_key: dict[str, int] = {}
    for task, outcome in run_tasks(tasks, jobs=jobs, timeout=timeout):
        saved = None
        if outcome.failures:
            key = outcome.failures[0].key
            if key != "harness" and per_key.get(key, 0) < 3:
                per_key[key] = per_key.get(key, 0) + 1
                try:
                    saved = save_mutant(task, outcome, escapes)
                except Exception:  # a mutant that cannot be written again is still counted
                    saved = None
        yield task, outcome, saved


if __name__ == "__main__":
    main()
