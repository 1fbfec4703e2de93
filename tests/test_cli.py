"""The command line: successful bakes, and every class of bad input → one line, exit 2, no output."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import asset
from rigs import chain_rig, strip_mesh

from bonevat.cli import main
from bonevat.io.gltf_builder import GltfBuilder


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _glb(tmp_path, b, name="rig.glb"):
    p = tmp_path / name
    p.write_bytes(b.glb())
    return p


def _no_skin(tmp_path):
    b = GltfBuilder()
    b.node("m", mesh=b.mesh("m", [{"attributes": {"POSITION": b.accessor(np.zeros((3, 3)), bounds=True)}}]))
    return _glb(tmp_path, b, "static.glb")


def _bad_joint(tmp_path):
    b, _ = chain_rig(2, clip=True)
    mesh = b.mesh("bad", [strip_mesh(b, [[9, 0, 0, 0]], [[1, 0, 0, 0]])])
    b.node("bad", mesh=mesh, skin=0)
    return _glb(tmp_path, b, "badjoint.glb")


def _huge(tmp_path):
    b, nodes = chain_rig(2, clip=False)
    b.animation("far", [(nodes[0], "translation", "LINEAR", np.array([0.0, 1.0]), [[0, 0, 0], [1e6, 0, 0]])])
    return _glb(tmp_path, b, "far.glb")


def _nan_keys(tmp_path):
    b, nodes = chain_rig(2, clip=False)
    b.animation(
        "nan", [(nodes[0], "translation", "LINEAR", np.array([0.0, 1.0]), [[0, 0, 0], [np.nan, 0, 0]])]
    )
    return _glb(tmp_path, b, "nan.glb")


def _too_many_bones(tmp_path):
    b, _ = chain_rig(2049, length=0.01)
    return _glb(tmp_path, b, "bones.glb")


def _draco(tmp_path):
    b, _ = chain_rig(2)
    b.doc["extensionsRequired"] = b.doc["extensionsUsed"] = ["KHR_draco_mesh_compression"]
    return _glb(tmp_path, b, "draco.glb")


def _text(name, data):
    def make(tmp_path):
        p = tmp_path / name
        p.write_bytes(data)
        return p

    return make


def _truncated(tmp_path):
    b, _ = chain_rig(3)
    data = b.glb()
    p = tmp_path / "cut.glb"
    p.write_bytes(data[: len(data) // 2])
    return p


BAD_SOURCES = {
    "missing": (lambda tmp: tmp / "nope.glb", "file not found"),
    "obj": (_text("rig.obj", b"v 0 0 0"), "unsupported file type"),
    "not-glb": (_text("junk.glb", b"\x00" * 64), "not a GLB file"),
    "truncated": (_truncated, "truncated|holds|malformed|runs .* past"),
    "bad-json": (_text("bad.gltf", b"{ not json"), "glTF JSON does not parse"),
    "no-skin": (_no_skin, "no skinned mesh"),
    "no-clip": (lambda tmp: _glb(tmp, chain_rig(2, clip=False)[0], "still.glb"), "no animation"),
    "joint-range": (_bad_joint, "joint indices beyond"),
    "nan-keys": (_nan_keys, "NaN or infinity"),
    "too-many-bones": (_too_many_bones, "at most 2048"),
    "draco": (_draco, "KHR_draco_mesh_compression"),
}


@pytest.mark.parametrize("case", sorted(BAD_SOURCES))
def test_bad_source_exits_2_with_one_line_and_no_output(tmp_path, capsys, case):
    make, pattern = BAD_SOURCES[case]
    src = make(tmp_path)
    out_dir = tmp_path / "out" / "bake"
    code, _out, err = run(capsys, "bake", src, "-o", out_dir)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert src.name in lines[0]
    assert __import__("re").search(pattern, lines[0]), lines[0]
    assert "Traceback" not in err
    assert not out_dir.exists()
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


BAD_OPTIONS = {
    "unknown-clip": (["--clips", "Nope"], "no clip named 'Nope'.*clips are: bend"),
    # the root travels 1e6 m: kept in the bones (extracted, the in-place texels would fit float16)
    "half-overflow": (["--precision", "half", "--root-motion", "keep"], "beyond float16"),
    "too-large": (
        ["--max-size", "4", "--fps", "30"],
        "need 192 texels; a 4×4 texture holds 16 .*--max-size 16",
    ),
    "bad-fps": (["--fps", "0"], "--fps"),
    "bad-precision": (["--precision", "double"], "--precision"),
}


@pytest.mark.parametrize("case", sorted(BAD_OPTIONS))
def test_bad_options_exit_2_with_one_line(tmp_path, capsys, case):
    args, pattern = BAD_OPTIONS[case]
    src = _huge(tmp_path) if case == "half-overflow" else _glb(tmp_path, chain_rig(3)[0])
    out_dir = tmp_path / "out"
    code, _, err = run(capsys, "bake", src, "-o", out_dir, *args)
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert __import__("re").search(pattern, err), err
    assert not out_dir.exists()


def test_auto_precision_moves_to_float_and_says_why(tmp_path, capsys):
    # root motion kept in the bones: 1e6 m of translation in the texels (extracted, see test_rootmotion)
    code, _out, err = run(capsys, "bake", _huge(tmp_path), "-o", tmp_path / "out", "--root-motion", "keep")
    assert code == 0
    meta = json.loads((tmp_path / "out" / "bonevat.json").read_text())
    assert meta["precision"] == "float" and meta["texture"]["format"] == "RGBA32F"
    assert "float32" in err


def test_output_folder_with_other_files_is_not_replaced(tmp_path, capsys):
    out_dir = tmp_path / "mine"
    out_dir.mkdir()
    (out_dir / "notes.txt").write_text("keep me")
    code, _, err = run(capsys, "bake", _glb(tmp_path, chain_rig(2)[0]), "-o", out_dir)
    assert code == 2 and "not a bonevat output folder" in err
    assert (out_dir / "notes.txt").read_text() == "keep me"


def test_rebake_replaces_an_earlier_bake(tmp_path, capsys):
    src = _glb(tmp_path, chain_rig(2)[0])
    out_dir = tmp_path / "out"
    assert run(capsys, "bake", src, "-o", out_dir, "--name", "first")[0] == 0
    assert run(capsys, "bake", src, "-o", out_dir, "--name", "second")[0] == 0
    assert sorted(p.name for p in out_dir.iterdir()) == [
        "bonevat.json",
        "second.exr",
        "second.glb",
        "shaders",
    ]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_bake_soldier_prints_the_summary(tmp_path, capsys):
    code, out, err = run(
        capsys, "bake", asset("Soldier"), "-o", tmp_path / "soldier", "--clips", "Run,Walk", "--fps", "24"
    )
    assert code == 0, err
    assert "49 bones" in out and "Run" in out and "Walk" in out and "Idle" not in out
    meta = json.loads((tmp_path / "soldier" / "bonevat.json").read_text())
    assert [c["name"] for c in meta["clips"]] == ["Run", "Walk"]
    assert meta["fps"] == 24


def test_inspect_writes_nothing_and_lists_what_baking_loses(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, _ = run(capsys, "inspect", asset("RobotExpressive"))
    assert code == 0
    assert "skeleton: 43 bones" in out and "morph" in out and "influences per vertex" in out
    assert list(tmp_path.iterdir()) == []


def test_demo_needs_no_files(tmp_path, capsys):
    code, _out, err = run(capsys, "demo", "-o", tmp_path / "demo")
    assert code == 0, err
    meta = json.loads((tmp_path / "demo" / "bonevat.json").read_text())
    assert len(meta["clips"]) >= 2
    assert {"sway", "strike", "nod"} <= {c["name"] for c in meta["clips"]}
    # the built-in creature, the first thing a new user bakes, bakes within every budget: its small
    # eyes riding the head through the fast CUBICSPLINE strike get the frames they need (per-clip
    # sections, docs/frame-rates.md), so nothing warns
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert warnings == [], warnings


def test_console_script_has_no_traceback_on_bad_input(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "bonevat.cli", "bake", tmp_path / "x.glb", "-o", tmp_path / "o"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"bonevat: error: {tmp_path / 'x.glb'}: file not found"]


def test_an_unexpected_exception_is_one_line_and_exit_70(tmp_path, capsys, monkeypatch):
    import bonevat.bake

    def broken(*args, **kwargs):
        raise KeyError("a bug")

    monkeypatch.setattr(bonevat.bake, "bake", broken)
    monkeypatch.delenv("BONEVAT_DEBUG", raising=False)
    code, _, err = run(capsys, "bake", _glb(tmp_path, chain_rig(2)[0]), "-o", tmp_path / "out")
    assert code == 70
    assert err.count("\n") == 1 and "internal error (KeyError: 'a bug' at test_cli.py:" in err
    assert not (tmp_path / "out").exists()


def test_a_command_runs_with_one_blas_thread_unless_the_environment_sets_them(monkeypatch):
    """bonevat's products are small: a command limits BLAS to one thread for its run (restored
    after it), and leaves the threads to a user who sets them through the environment."""
    from threadpoolctl import threadpool_info

    from bonevat import cli as cli_module

    def blas():
        return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]

    before = blas()
    for var in cli_module.BLAS_THREAD_VARIABLES:
        monkeypatch.delenv(var, raising=False)
    with cli_module._blas_threads():
        assert blas() and all(n == 1 for n in blas())
    assert blas() == before
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with cli_module._blas_threads():
        assert blas() == before
