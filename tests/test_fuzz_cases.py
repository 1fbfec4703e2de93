"""The regression mutants of tests/fuzz_cases/ (see make_cases.py): each bakes or fails cleanly,
in-process and through the command, and none reaches a file outside its folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from fuzz.runner import Task, run_tasks

CASES = Path(__file__).resolve().parent / "fuzz_cases"
MANIFEST = json.loads((CASES / "cases.json").read_text())


@pytest.fixture(scope="module")
def outcomes():
    """Every case in both modes, over two killable workers: {(name, mode): Outcome}."""
    tasks = {
        Task(-1, mode, case=str(CASES / entry["file"])): (name, mode)
        for name, entry in MANIFEST.items()
        for mode in ("api", "cli")
    }
    return {tasks[t]: o for t, o in run_tasks(list(tasks), jobs=2)}


def test_the_manifest_lists_every_case_file():
    files = {p.name for p in CASES.iterdir() if p.suffix in (".glb", ".gltf")}
    assert files == {e["file"] for e in MANIFEST.values()}
    assert all((CASES / e["file"]).stat().st_size < 16384 for e in MANIFEST.values())


@pytest.mark.parametrize("mode", ["api", "cli"])
@pytest.mark.parametrize("name", sorted(MANIFEST))
def test_case_bakes_or_fails_cleanly(outcomes, name, mode):
    outcome = outcomes[name, mode]
    entry = MANIFEST[name]
    assert not outcome.failures, f"{name} ({entry['what']}):\n{outcome.describe()}"
    if entry["expect"] == "clean":
        assert outcome.status == "clean", f"{name} ({entry['what']}) baked; it must be refused"
