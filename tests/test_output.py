"""Writing a bake is all or nothing: killed at any moment, the output folder holds the complete
earlier bake or the complete new one; a bake that would hold NaN writes nothing."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rigs import chain_rig

from bonevat.bake import bake
from bonevat.errors import InputError
from bonevat.output import TEMP_MARK, write_bake

#: Run inside the killed process: SIGKILL itself just before or just after the N-th call of any
#: step that writes, renames or removes (every file of a bake, the folder swap, the cleanup).
KILLER = r"""
import os, signal, sys, functools, pathlib, shutil, tempfile
import bonevat.output as out
when, nth = sys.argv[1], int(sys.argv[2])
calls = [0]

def wrap(owner, name):
    original = getattr(owner, name)
    @functools.wraps(original)
    def step(*a, **k):
        mine = calls[0]
        calls[0] += 1
        if when == "before" and mine == nth:
            os.kill(os.getpid(), signal.SIGKILL)
        r = original(*a, **k)
        if when == "after" and mine == nth:
            os.kill(os.getpid(), signal.SIGKILL)
        return r
    setattr(owner, name, step)

for name in ("write_exr", "encode_glb", "emit_shaders", "exchange", "remove_stale_temporaries"):
    wrap(out, name)
for name in ("write_text", "write_bytes", "rename", "mkdir", "chmod"):
    wrap(pathlib.Path, name)
wrap(shutil, "rmtree")
wrap(shutil, "copyfile")
wrap(tempfile, "mkdtemp")
from bonevat.cli import main
code = main(sys.argv[3:])
print("steps", calls[0])
sys.exit(code)
"""


def _manifest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _bake(args, when="none", nth=0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", KILLER, when, str(nth), "bake", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rig")
    src = tmp / "rig.glb"
    src.write_bytes(chain_rig(3)[0].glb())
    return src


def test_killed_at_every_step_leaves_the_old_or_the_new_bake(tmp_path, rig):
    # the two complete bakes, each written alone, in a folder of the same name
    ref = {}
    for name in ("old", "new"):
        (tmp_path / name).mkdir()
        done = _bake([rig, "-o", tmp_path / name / "out", "--name", name])
        assert done.returncode == 0, done.stderr
        ref[name] = _manifest(tmp_path / name / "out")
    work = tmp_path / "work"
    work.mkdir()
    out = work / "out"
    shutil.copytree(tmp_path / "old" / "out", out)
    steps = int(_bake([rig, "-o", out, "--name", "new"]).stdout.split()[-1])
    assert steps >= 8  # the wrapper sees every writing step; else the test below proves nothing

    seen = {"old": 0, "new": 0}
    for when in ("before", "after"):
        for nth in range(steps - (when == "after")):
            for left in work.iterdir():  # what an earlier kill left (removing it would add steps)
                shutil.rmtree(left)
            shutil.copytree(tmp_path / "old" / "out", out)
            killed = _bake([rig, "-o", out, "--name", "new"], when, nth)
            assert killed.returncode == -signal.SIGKILL, (when, nth, killed.stderr)
            now = _manifest(out)
            match = [name for name, m in ref.items() if m == now]
            assert match, f"killed {when} step {nth}: the folder holds neither bake: {sorted(now)}"
            seen[match[0]] += 1
    assert seen["old"] and seen["new"]  # the kills landed on both sides of the swap
    # the next bake removes what a killed one left beside the folder
    assert any(TEMP_MARK in p.name for p in work.iterdir())
    assert _bake([rig, "-o", out, "--name", "new"]).returncode == 0
    assert sorted(p.name for p in work.iterdir()) == ["out"]
    assert _manifest(out) == ref["new"]


def test_killed_at_increasing_delays(tmp_path, rig):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "bonevat.cli", "bake", str(rig), "-o", str(out)]
    assert subprocess.run([*cmd, "--name", "old"], capture_output=True).returncode == 0
    old = _manifest(out)
    start = time.perf_counter()
    assert subprocess.run([*cmd, "--name", "new"], capture_output=True).returncode == 0
    duration = time.perf_counter() - start
    new = _manifest(out)
    for k in range(1, 7):
        assert subprocess.run([*cmd, "--name", "old"], capture_output=True).returncode == 0
        proc = subprocess.Popen([*cmd, "--name", "new"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(duration * (0.5 + 0.08 * k))  # the last part of the run is where it writes
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert _manifest(out) in (old, new), k
    leftovers = [p.name for p in tmp_path.iterdir() if TEMP_MARK in p.name]
    assert subprocess.run([*cmd, "--name", "new"], capture_output=True).returncode == 0
    assert not [p for p in tmp_path.iterdir() if TEMP_MARK in p.name], leftovers


def test_nothing_is_written_when_the_bake_holds_nan(tmp_path, rig):
    result = bake(rig)
    result.image = result.image.copy()
    result.image[1, 0, 0] = np.nan
    with pytest.raises(InputError, match="NaN or infinity"):
        write_bake(result, tmp_path / "out")
    assert os.listdir(tmp_path) == []
