"""Run many mutants over worker processes that can be killed: a hung or bloated bake costs one
worker, not the run.

Each worker is a forked process with an address-space limit; it draws the mutant from its seed,
runs the oracle in a fresh temporary folder and sends back the :class:`~fuzz.oracle.Outcome`.
A worker that outlives the hard deadline is killed (a "timeout"); one that dies is a "crash".
Failing mutants are regenerated from their seed and saved, with a description, for triage.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import resource
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from fuzz.file_mutant import FileMutant
from fuzz.mutate import Mutant, make_mutant, materialize
from fuzz.oracle import DEFAULT_MEMORY, DEFAULT_TIMEOUT, Outcome, cleanup, prepare, run_api, run_cli

#: A worker's resident memory above this after a mutant means the mutant needed absurd memory.
RSS_LIMIT = 1536 << 20
#: Bases whose unmutated bake alone takes seconds (RobotExpressive ≈ 11 s on one free core) get
#: their time limit multiplied, so that a slow machine is not reported as a hang.
SLOW_BASES = {"Soldier": 2.0, "RobotExpressive": 4.0}
#: Workers are replaced after this many mutants, so that slow leaks do not add up.
TASKS_PER_WORKER = 150


@dataclass(frozen=True)
class Task:
    """One mutant to run. mode: "api" (in the worker) or "cli" (a subprocess)."""

    seed: int
    mode: str = "api"
    bases: tuple[str, ...] | None = None
    verify: bool = False
    #: a file to run as it is instead of a drawn mutant (the regression cases)
    case: str = ""
    #: which mutator draws it: "gltf" (fuzz.mutate), "fbx" (fuzz.fbx_mutate), "usd" (fuzz.usd_mutate)
    family: str = "gltf"

    def source(self) -> Mutant | FileMutant | Path:
        if self.case:
            return Path(self.case)
        if self.family == "fbx":
            from fuzz.fbx_mutate import make_fbx_mutant

            return make_fbx_mutant(self.seed, self.bases)
        if self.family == "usd":
            from fuzz.usd_mutate import make_usd_mutant

            return make_usd_mutant(self.seed, self.bases)
        return make_mutant(self.seed, self.bases)


def run_task(task: Task, timeout: float = DEFAULT_TIMEOUT, memory: int = DEFAULT_MEMORY) -> Outcome:
    """Run one task in this process (a worker's body)."""
    source = task.source()
    if isinstance(source, Mutant | FileMutant):
        timeout *= SLOW_BASES.get(source.base, 1.0)
    root = Path(tempfile.mkdtemp(prefix=f"bvfuzz-{task.seed}-"))
    try:
        if task.mode == "cli":
            return run_cli(source, root, timeout, memory)
        return run_api(source, root, timeout, inspect=True, verify=task.verify)
    finally:
        cleanup(root)


def _rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _worker(conn, timeout: float, memory: int) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    for _ in range(TASKS_PER_WORKER):
        task = conn.recv()
        if task is None:
            break
        try:
            outcome = run_task(task, timeout, memory)
        except Exception as exc:  # the harness's own fault: reported, never fatal to the run
            outcome = Outcome(task.seed, "?", task.mode, [])
            outcome.fail("harness", f"{type(exc).__name__}: {exc}")
        rss = _rss()
        if rss > RSS_LIMIT:
            outcome.fail("memory", f"the worker's resident memory reached {rss >> 20} MiB")
        conn.send(outcome)
        if rss > RSS_LIMIT:
            break
    conn.close()


class _Slot:
    def __init__(self, ctx, timeout: float, memory: int):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, timeout, memory), daemon=True)
        self.proc.start()
        child.close()
        self.task: Task | None = None
        self.started = 0.0
        self.done = 0

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.proc.kill()
        else:
            try:
                self.conn.send(None)
            except OSError:
                pass
        self.proc.join(5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def _lost(task: Task, kind: str, detail: str) -> Outcome:
    try:
        m = task.source()
    except Exception as exc:
        o = Outcome(task.seed, "?", task.mode, [])
        o.fail("harness", f"cannot draw the mutant: {type(exc).__name__}: {exc}")
        return o
    if isinstance(m, Mutant | FileMutant):
        o = Outcome(task.seed, m.base, task.mode, list(m.mutations))
    else:
        o = Outcome(-1, m.name, task.mode, [f"case {m.name}"])
    o.fail(kind, detail)
    return o


def run_tasks(
    tasks: Iterable[Task],
    jobs: int = 1,
    timeout: float = DEFAULT_TIMEOUT,
    memory: int = DEFAULT_MEMORY,
    grace: float = 20.0,
) -> Iterator[tuple[Task, Outcome]]:
    """Run ``tasks`` over ``jobs`` workers; yields (task, outcome) as they finish (any order).

    timeout : the oracle's limit per run (the alarm, or the subprocess timeout); a worker still
    busy ``grace`` seconds later is killed and the task reported as a timeout.
    """
    ctx = mp.get_context("fork")
    hard_limit = timeout * max(SLOW_BASES.values()) + grace
    pending = list(tasks)[::-1]
    slots = [_Slot(ctx, timeout, memory) for _ in range(max(1, min(jobs, len(pending))))]
    try:
        while pending or any(s.task for s in slots):
            for s in slots:
                if s.task is None and pending:
                    s.task, s.started = pending.pop(), time.monotonic()
                    s.conn.send(s.task)
            busy = [s for s in slots if s.task]
            ready = mp.connection.wait([s.conn for s in busy], timeout=1.0)
            now = time.monotonic()
            for i, s in enumerate(slots):
                if s.task is None:
                    continue
                outcome = None
                if s.conn in ready:
                    try:
                        outcome = s.conn.recv()
                    except (EOFError, OSError):
                        s.proc.join(1)
                        outcome = _lost(s.task, "crash", f"the worker died (exit code {s.proc.exitcode})")
                elif now - s.started > hard_limit:
                    outcome = _lost(s.task, "timeout", f"still running after {hard_limit:g} s; killed")
                    s.stop(kill=True)
                    s.done = TASKS_PER_WORKER
                if outcome is None:
                    continue
                task, s.task = s.task, None
                s.done += 1
                if (
                    s.done >= TASKS_PER_WORKER
                    or not s.proc.is_alive()
                    or any(f.kind in ("memory", "crash") for f in outcome.failures)
                ):
                    s.stop(kill=not s.proc.is_alive())
                    slots[i] = _Slot(ctx, timeout, memory)
                yield task, outcome
    finally:
        for s in slots:
            s.stop(kill=True)


def save_mutant(task: Task, outcome: Outcome, folder: Path) -> Path:
    """Write the failing mutant of ``task`` (regenerated from its seed) with a description into
    ``folder/seed-<seed>-<mode>/``: src/ holds the source, outside/ the canary it must not reach."""
    dest = (
        folder / f"seed-{task.seed}-{task.mode}"
        if task.family == "gltf"
        else folder / f"{task.family}-seed-{task.seed}"
    )
    if dest.exists():
        shutil.rmtree(dest)
    source = task.source()
    if isinstance(source, FileMutant):
        entry = source.materialize(dest)
    elif isinstance(source, Mutant):
        entry = materialize(source, dest)
    else:
        entry, _ = prepare(source, dest)
    (dest / "outcome.json").write_text(json.dumps(outcome.to_dict(), indent=1, default=str))
    (dest / "README.txt").write_text(
        f"{outcome.describe()}\n\nreproduce: bonevat bake {entry.relative_to(dest)} -o out/bake\n"
        f"(from this folder; outside/ holds the canary file the source must never reach)\n"
    )
    return dest


def run_and_collect(
    tasks: list[Task],
    jobs: int = 1,
    timeout: float = DEFAULT_TIMEOUT,
    save_to: Path | None = None,
    per_group: int | None = None,
    progress: Callable[[Outcome], None] | None = None,
) -> list[tuple[Task, Outcome, Path | None]]:
    """Run every task; save failing mutants (at most ``per_group`` for each failure key)."""
    results, saved_per_key = [], {}
    for task, outcome in run_tasks(tasks, jobs=jobs, timeout=timeout):
        path = None
        if outcome.failures and save_to is not None:
            key = outcome.failures[0].key
            if key != "harness" and (per_group is None or saved_per_key.get(key, 0) < per_group):
                saved_per_key[key] = saved_per_key.get(key, 0) + 1
                path = save_mutant(task, outcome, save_to)
        results.append((task, outcome, path))
        if progress:
            progress(outcome)
    return results


def cpu_jobs() -> int:
    """A sensible default for --jobs: the cores this process may use."""
    return max(1, len(os.sched_getaffinity(0)))
