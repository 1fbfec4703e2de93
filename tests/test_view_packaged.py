"""`bonevat view` after `pip install` alone: the package ships the part of three.js the viewer
imports (src/bonevat/web/three, copied by tools/vendor_three.py at the version package-lock.json
pins, with three.js's MIT LICENSE), a wheel built from this tree carries it, and the viewer page
loads from that wheel's copy in Chromium with no node_modules in reach of the server. And
`bonevat demo` ends with the command that shows what it baked, which serves that bake."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import socket
import subprocess
import sys
import urllib.request
import zipfile

import pytest
from conftest import ROOT, asset, need_tool

sys.path.insert(0, str(ROOT / "tools"))
import vendor_three

from bonevat.errors import InputError
from bonevat.web import PACKAGED_THREE, find_three, web_dir
from bonevat.web.view import view_routes

PACKAGED = ROOT / "src" / "bonevat" / "web" / PACKAGED_THREE


def test_packaged_three_holds_every_module_the_pages_import():
    """Every module the viewer and bonevat-three import (bare ``three``, ``three/addons/...``),
    followed through the relative imports of three.js's own files, is in the packaged copy, which
    names the version package-lock.json pins and carries three.js's MIT licence. A page that starts
    importing another addon fails here until `python tools/vendor_three.py` copies it."""
    files = vendor_three.three_files(PACKAGED)  # raises FileNotFoundError naming a missing module
    needed = {"build/three.module.js", "build/three.core.js", "examples/jsm/loaders/GLTFLoader.js"}
    assert needed <= set(files)
    meta = json.loads((PACKAGED / "package.json").read_text())
    assert meta["version"] == vendor_three.pinned_version()
    licence = (PACKAGED / "LICENSE").read_text()
    assert licence.startswith("The MIT License") and "three.js authors" in licence


def test_packaged_three_is_the_npm_files_unchanged():
    """Byte for byte the files of the pinned npm package (node_modules/three), nothing more."""
    npm = ROOT / "node_modules" / "three"
    need_tool((npm / "package.json").exists(), "npm three (npm ci)")
    assert vendor_three.differences(npm, PACKAGED) == []


def test_view_serves_the_packaged_three_unless_told_otherwise(tmp_path, monkeypatch):
    folder = tmp_path / "bake"
    assert subprocess.run([sys.executable, "-m", "bonevat.cli", "demo", "-o", str(folder)]).returncode == 0
    monkeypatch.delenv("BONEVAT_THREE", raising=False)
    assert find_three() == web_dir() / "three"
    assert view_routes(folder)["/three/"] == web_dir() / "three"
    npm = tmp_path / "npm-three"
    shutil.copytree(PACKAGED, npm)
    assert view_routes(folder, npm)["/three/"] == npm
    monkeypatch.setenv("BONEVAT_THREE", str(npm))
    assert view_routes(folder)["/three/"] == npm
    with pytest.raises(InputError, match=r"three\.js not found"):
        view_routes(folder, tmp_path)


def test_view_refuses_a_three_folder_without_the_build(tmp_path):
    folder = tmp_path / "bake"
    assert subprocess.run([sys.executable, "-m", "bonevat.cli", "demo", "-o", str(folder)]).returncode == 0
    proc = subprocess.run(
        [sys.executable, "-m", "bonevat.cli", "view", str(folder), "--port", "0", "--three", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(tmp_path) in lines[0] and "three.js not found" in lines[0], lines


def _wheel(tmp_path):
    """A wheel of this tree (pyproject.toml, README.md, src/ without caches), built by pip."""
    tree = tmp_path / "tree"
    tree.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, tree / name)
    shutil.copytree(ROOT / "src", tree / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"), str(tree)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("bonevat-*.whl")
    return wheel


def test_a_wheel_carries_three_and_its_viewer_loads_from_it(tmp_path):
    """The wheel holds every packaged three.js file; unpacked on its own (PYTHONPATH, run from a
    folder with no node_modules above it, BONEVAT_THREE unset), its `bonevat view` serves a page
    that loads three.js, GLTFLoader and EXRLoader from that copy and draws the bake: the page's
    rig-vs-bone-VAT figure, which needs three.js's SkinnedMesh of the source and bonevat-three on
    the EXR bone texture, is within the bake's accuracy budget (1e-3 of the diagonal)."""
    from bonevat.bake import bake
    from bonevat.output import write_bake
    from bonevat.web.browser import browser_available, browser_note, run_page

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")
    wheel = _wheel(tmp_path)
    shipped = [*vendor_three.three_files(PACKAGED), "LICENSE", "package.json"]
    want = {f"bonevat/web/three/{f}" for f in shipped}
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        assert want <= names, sorted(want - names)
        site = tmp_path / "site"
        z.extractall(site)
    assert not any((p / "node_modules").exists() for p in [tmp_path, *tmp_path.parents])
    env = {k: v for k, v in os.environ.items() if k not in ("BONEVAT_THREE", "PYTHONPATH")}
    env["PYTHONPATH"] = str(site)
    where = subprocess.run(
        [sys.executable, "-c", "import bonevat.web as w; print(w.find_three())"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        check=True,
    )
    assert where.stdout.strip() == str(site / "bonevat" / "web" / "three")

    folder = write_bake(bake(asset("CesiumMan")), tmp_path / "cesium")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "bonevat.cli", "view", str(folder), "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"bonevat view: http://127.0.0.1:{port}/"), line + proc.stderr.read()
        out = run_page(f"http://127.0.0.1:{port}/?frames=1&count=4&time=0.5&pause=1", root=ROOT)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    # as in tests/test_view.py: the loader aborts a request it no longer needs (not a failure)
    assert not [e for e in out["errors"] if "ERR_ABORTED" not in e], out["errors"]
    noisy = [c for c in out["console"] if c["type"] in ("error", "warning") and not browser_note(c["text"])]
    assert not noisy, out["console"]
    result = out["result"]
    assert "error" not in result, result
    assert result["count"] == 4 and result["frames"] == 1
    assert isinstance(result["compareError"], float) and result["compareError"] < 1e-3, result


def test_demo_ends_with_the_command_that_shows_the_bake(tmp_path):
    """The demo's last line (after its warnings on stderr) is a shell command; run as printed
    (from the same folder, a path with a space quoted), it serves the viewer page, the bake's own
    bonevat.json and three.js."""
    proc = subprocess.run(
        [sys.executable, "-m", "bonevat.cli", "demo", "-o", "my demo"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("see it: "), last
    argv = shlex.split(last.removeprefix("see it: ").split("  (")[0])
    assert argv == ["bonevat", "view", "my demo"], argv
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    view = subprocess.Popen(
        [sys.executable, "-m", "bonevat.cli", *argv[1:], "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        line = view.stdout.readline()
        assert line.startswith(f"bonevat view: http://127.0.0.1:{port}/"), line + view.stderr.read()
        url = f"http://127.0.0.1:{port}/"
        page = urllib.request.urlopen(url, timeout=30).read().decode()
        meta = urllib.request.urlopen(url + "bake/bonevat.json", timeout=30).read()
        three = urllib.request.urlopen(url + "three/build/three.module.js", timeout=30).read()
    finally:
        view.terminate()
        view.wait(timeout=10)
    assert "<title>bonevat view</title>" in page
    assert meta == (tmp_path / "my demo" / "bonevat.json").read_bytes()
    assert three == (PACKAGED / "build" / "three.module.js").read_bytes()
