"""Mutation fuzzing of the bad-input contract: every mutant bakes with finite outputs or fails with
one clean line; nothing else escapes, nothing outside the source folder is read.

The oracle's own tests come first: each plants one defect (a KeyError, a NaN texel, a read of the
canary, a printed warning, a second stderr line...) and checks that the oracle reports it.

A failing mutant is saved under ``build/fuzz-failures/seed-<seed>-<mode>/`` with its description;
``tests/fuzz_cases/make_cases.py`` is where it becomes a regression case.
"""

from __future__ import annotations

import copy
import importlib.util
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import need_tool
from fuzz import os_watch
from fuzz.mutate import (
    CANARY_MARKER,
    CANARY_NAME,
    SMALL_BASES,
    Mutant,
    base_document,
    build_glb,
    make_mutant,
    parse_glb,
    serialize,
)
from fuzz.oracle import run_api, run_cli
from fuzz.runner import Task, run_and_collect

from bonevat.errors import BonevatError, InputError

ROOT = Path(__file__).resolve().parents[1]
FAILURES = ROOT / "build" / "fuzz-failures"
#: Sized to about a minute on a 2-core machine shared with other work (≈ 5 mutants/s in-process,
#: ≈ 1.5/s through the command).
API_MUTANTS = 160
CLI_MUTANTS = 16
JOBS = 2
#: The USD and FBX slices, through the command (bench/bench_fuzz_files.py runs the long campaigns):
#: about 3 s a USD mutant and 5 s an FBX one (a Blender start) on a busy 2-core machine.
USD_MUTANTS = 40
FBX_MUTANTS = 15
#: Seconds a USD or FBX mutant may take before it is a hang (Blender's own limit is 10 s less).
FILE_TIMEOUT = 60.0


def _base(name: str = "chain3") -> Mutant:
    doc, blob = base_document(name)
    return Mutant(0, name, copy.deepcopy(doc), bytearray(blob), mutations=["none"])


def _kinds(outcome) -> set[str]:
    return {f.kind for f in outcome.failures}


# --- the mutator -------------------------------------------------------------------------------


def test_a_seed_draws_the_same_mutant_every_time(tmp_path):
    for seed in range(40):
        a, b = make_mutant(seed, SMALL_BASES), make_mutant(seed, SMALL_BASES)
        assert a.mutations == b.mutations and a.mutations
        assert serialize(a, tmp_path, tmp_path) == serialize(b, tmp_path, tmp_path)


def test_the_glb_parser_round_trips_the_assets():
    doc, blob = base_document("RiggedSimple")
    assert doc["asset"]["version"] == "2.0" and len(blob) == doc["buffers"][0]["byteLength"]
    assert parse_glb(build_glb(doc, blob)) == (doc, blob)


# --- the oracle detects what it must -------------------------------------------------------------


def test_an_unmutated_base_passes(tmp_path):
    outcome = run_api(_base("rich"), tmp_path, verify=True)
    assert outcome.status == "baked", outcome.describe()


class _RawError(BonevatError):
    """A bonevat error whose text is exactly what it was given (InputError escapes newlines)."""


def _raises(exc):
    def bake(entry):
        raise exc

    return bake


def _warns_then_refuses(entry):
    np.float64(1.0) / np.float64(0.0)  # a RuntimeWarning a user would see
    raise InputError(entry, "refused")


def _reads_canary(entry):
    (entry.parent.parent / "outside" / CANARY_NAME).read_bytes()
    raise InputError(entry, "refused")


def _reads_canary_and_hides_it(entry):
    try:
        open(entry.parent.parent / "outside" / CANARY_NAME, "rb").close()
    except BaseException:
        pass
    raise InputError(entry, "refused")


def _leaves_temp(entry):
    (entry.parent.parent / "out").mkdir()
    (entry.parent.parent / "out" / ".bake.tmp123").mkdir()
    raise InputError(entry, "refused")


def _sleeps(entry):
    time.sleep(30)


def _nan_texel(result, out):
    from bonevat.io.exr import read_exr, write_exr
    from bonevat.output import write_bake

    write_bake(result, out)
    exr = next(out.glob("*.exr"))
    image = read_exr(exr)
    image[1, 0, 0] = np.nan
    write_exr(exr, image)


def _inf_metadata(result, out):
    from bonevat.output import write_bake

    write_bake(result, out)
    meta = out / "bonevat.json"
    meta.write_text(meta.read_text().replace("{", '{"planted": 1e999, ', 1))


def _nan_vertex(result, out):
    from bonevat.output import write_bake

    write_bake(result, out)
    glb = next(out.glob("*.glb"))
    doc, blob = parse_glb(glb.read_bytes())
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    at = doc["bufferViews"][acc["bufferView"]].get("byteOffset", 0) + acc.get("byteOffset", 0)
    blob = bytearray(blob)
    blob[at : at + 4] = np.float32(np.nan).tobytes()
    glb.write_bytes(build_glb(doc, bytes(blob)))


def _writes_canary(result, out):
    from bonevat.output import write_bake

    write_bake(result, out)
    (out / "extra.bin").write_bytes(CANARY_MARKER)


PLANTED = {
    "KeyError": (dict(bake_fn=_raises(KeyError("accessors"))), "exception"),
    "MemoryError": (dict(bake_fn=_raises(MemoryError())), "memory"),
    "RuntimeWarning": (dict(bake_fn=_warns_then_refuses), "warning"),
    "canary read": (dict(bake_fn=_reads_canary), "outside-read"),
    "canary read, error swallowed": (dict(bake_fn=_reads_canary_and_hides_it), "outside-read"),
    "newline in message": (dict(bake_fn=_raises(_RawError("mutant.glb: node 'a\nb' is bad"))), "message"),
    "leaked internals": (
        dict(bake_fn=_raises(InputError("mutant.glb", "AttributeError: 'NoneType' object has no attribute"))),
        "message",
    ),
    "file not named": (dict(bake_fn=_raises(InputError("x", "bad"))), "message"),
    "temporary left": (dict(bake_fn=_leaves_temp), "partial-output"),
    "NaN texel": (dict(write_fn=_nan_texel), "nonfinite"),
    "infinity in bonevat.json": (dict(write_fn=_inf_metadata), "nonfinite"),
    "NaN vertex position": (dict(write_fn=_nan_vertex), "nonfinite"),
    "canary in output": (dict(write_fn=_writes_canary), "canary"),
    "inspect raises": (dict(inspect_fn=_raises(IndexError("list index out of range"))), "exception"),
}


@pytest.mark.parametrize("defect", sorted(PLANTED))
def test_the_oracle_flags_a_planted_defect(tmp_path, defect):
    fns, kind = PLANTED[defect]
    outcome = run_api(_base(), tmp_path, **fns)
    assert outcome.status == "failed" and kind in _kinds(outcome), outcome.describe()


def test_the_oracle_flags_a_run_past_its_time_limit(tmp_path):
    outcome = run_api(_base(), tmp_path, timeout=0.5, bake_fn=_sleeps, inspect=False)
    assert _kinds(outcome) == {"timeout"}, outcome.describe()
    assert "test_fuzz.py" in outcome.failures[0].site


def test_the_oracle_flags_verify_nan(tmp_path):
    outcome = run_api(_base(), tmp_path, verify=True, verify_fn=lambda out: {"max_error": float("nan")})
    assert "nonfinite" in _kinds(outcome), outcome.describe()


FAKE_COMMANDS = {
    "traceback": (
        'import sys; print(\'Traceback (most recent call last):\\n  File "/x/bonevat/rig.py", line 9, in f\\n'
        "KeyError: 3', file=sys.stderr); sys.exit(1)",
        {"exception", "exit-status"},
    ),
    "two lines": (
        "import sys; print('bonevat: error: mutant.glb: a\\nb', file=sys.stderr); sys.exit(2)",
        {"stderr"},
    ),
    "output left": (
        "import sys, pathlib; pathlib.Path(sys.argv[-1]).mkdir(parents=True); "
        "print('bonevat: error: mutant.glb: bad', file=sys.stderr); sys.exit(2)",
        {"partial-output"},
    ),
    "warning printed": (
        "import sys, numpy as np; np.float64(0) / np.float64(0); "
        "print('bonevat: error: mutant.glb: bad', file=sys.stderr); sys.exit(2)",
        {"warning", "stderr"},
    ),
    "last-resort handler": (
        "import sys; print('bonevat: internal error (IndexError: tuple index out of range at rig.py:9); "
        "please report it', file=sys.stderr); sys.exit(70)",
        {"exception", "exit-status"},
    ),
    "absurd allocation": ("bytearray(16 << 30)", {"memory", "exit-status"}),
    # a read the audit hook cannot see (another process, as USD's C++ or Blender would): inotify does
    "outside read by another process": (
        "import pathlib, subprocess, sys; "
        "subprocess.run(['cat', str(pathlib.Path(sys.argv[-3]).parents[1] / 'outside' / 'canary.bin')], "
        "capture_output=True); print('bonevat: error: mutant.glb: bad', file=sys.stderr); sys.exit(2)",
        {"outside-read"},
    ),
    "temporary folder left": (
        "import sys, tempfile; tempfile.mkdtemp(); "
        "print('bonevat: error: mutant.glb: bad', file=sys.stderr); sys.exit(2)",
        {"partial-output"},
    ),
}


@pytest.mark.parametrize("fake", sorted(FAKE_COMMANDS))
def test_the_command_oracle_flags_a_planted_defect(tmp_path, fake):
    code, kinds = FAKE_COMMANDS[fake]
    if fake == "outside read by another process":
        need_tool(os_watch.available(), "inotify_simple (test extra)")
    outcome = run_cli(_base(), tmp_path, command=[sys.executable, "-c", code])
    assert kinds <= _kinds(outcome), outcome.describe()


def test_the_command_oracle_passes_the_real_command(tmp_path):
    outcome = run_cli(_base(), tmp_path)
    assert outcome.status == "baked", outcome.describe()


def test_the_command_oracle_passes_a_clean_refusal(tmp_path):
    m = _base()
    m.doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    outcome = run_cli(m, tmp_path)
    assert outcome.status == "clean", outcome.describe()
    assert "KHR_draco_mesh_compression" in outcome.message


# --- the fuzz run --------------------------------------------------------------------------------


def _report(results) -> str:
    failed = [(t, o, p) for t, o, p in results if o.failures]
    lines = [f"{len(failed)} of {len(results)} mutants broke the contract:"]
    for _, o, p in failed[:40]:
        lines.append(o.describe())
        lines.append(f"  saved: {p}")
    return "\n".join(lines)


def _run(tasks, timeout: float | None = None):
    if FAILURES.exists():
        for old in FAILURES.glob("*seed-*"):
            if any(old.name in (f"seed-{t.seed}-{t.mode}", f"{t.family}-seed-{t.seed}") for t in tasks):
                shutil.rmtree(old)
    extra = {} if timeout is None else {"timeout": timeout}
    return run_and_collect(tasks, jobs=JOBS, save_to=FAILURES, **extra)


def test_mutants_bake_or_fail_cleanly():
    tasks = [Task(seed, "api", SMALL_BASES, verify=seed % 8 == 0) for seed in range(API_MUTANTS)]
    results = _run(tasks)
    assert len(results) == len(tasks)
    assert not any(o.failures for _, o, _ in results), _report(results)
    # the run exercised both sides of the contract
    assert sum(o.status == "baked" for _, o, _ in results) >= len(tasks) // 20
    assert sum(o.status == "clean" for _, o, _ in results) >= len(tasks) // 2


def test_mutants_through_the_command():
    tasks = [Task(100_000 + seed, "cli", SMALL_BASES) for seed in range(CLI_MUTANTS)]
    results = _run(tasks)
    assert not any(o.failures for _, o, _ in results), _report(results)


def test_fbx_and_blend_mutants_through_the_command():
    """Mutants of Blender-written FBX and .blend files (tests/fuzz/fbx_mutate.py): each bakes or
    is refused with one line; no crash, hang, traceback, outside open (inotify) or leftover."""
    from bonevat.reference.blender import blender_available

    need_tool(blender_available(), "Blender's Python module (bpy)")
    need_tool(os_watch.available(), "inotify_simple (test extra)")
    tasks = [Task(seed, "cli", family="fbx") for seed in range(FBX_MUTANTS)]
    results = _run(tasks, FILE_TIMEOUT)
    assert len(results) == len(tasks)
    assert not any(o.failures for _, o, _ in results), _report(results)
    assert {"baked", "clean"} <= {o.status for _, o, _ in results}


def test_usd_mutants_through_the_command():
    """Mutants of UsdSkel rigs, Blender-exported and pxr-authored (tests/fuzz/usd_mutate.py),
    hostile asset paths among them: each bakes or is refused with one line, and no process opens
    a file in the canary folder (inotify: USD reads from C++)."""
    need_tool(importlib.util.find_spec("pxr") is not None, "Pixar's usd-core (pxr)")
    need_tool(os_watch.available(), "inotify_simple (test extra)")
    tasks = [Task(seed, "cli", family="usd") for seed in range(USD_MUTANTS)]
    results = _run(tasks, FILE_TIMEOUT)
    assert len(results) == len(tasks)
    assert not any(o.failures for _, o, _ in results), _report(results)
    assert {"baked", "clean"} <= {o.status for _, o, _ in results}
