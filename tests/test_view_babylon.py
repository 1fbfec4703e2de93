"""`bonevat view --engine babylon`: the bake's crowd drawn by Babylon.js (the build bonevat ships,
src/bonevat/web/babylon/) through bonevat-babylon, opened in headless Chromium."""

from __future__ import annotations

import base64
import contextlib
import io
import socket
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, asset, need_tool

from bonevat.bake import bake
from bonevat.output import write_bake

SIZE = (640, 360)
#: The page's clear colour (babylon_view.js: Color4(0.114, 0.125, 0.141)) in 8-bit sRGB.
BACKGROUND = np.array([29, 32, 36], dtype=np.float32)


@contextlib.contextmanager
def _serve(folder, *extra):
    """`bonevat view FOLDER --engine babylon` on a free port; gives the address it prints."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "bonevat.cli", "view", str(folder), "--port", str(port), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    line = proc.stdout.readline()
    try:
        yield line
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.fixture(scope="module")
def cesium(tmp_path_factory):
    from bonevat.web.browser import browser_available

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")
    return write_bake(bake(asset("CesiumMan")), tmp_path_factory.mktemp("view_babylon") / "cesium")


def test_view_engine_babylon_draws_the_crowd(cesium, tmp_path):
    """The page the command prints loads the bake through bonevat-babylon on the packaged Babylon
    build, with no error or warning on the console, one draw call for the thin-instanced crowd, and
    the crowd on screen: over 1% of the pixels away from the clear colour by more than 24 of 255
    (50 characters fill far more; an empty or black canvas fails), and over 0.2% of them different
    at another time (the crowd moves; a frozen or static pose fails)."""
    from PIL import Image

    from bonevat.web.browser import browser_note, run_page

    with _serve(cesium, "--engine", "babylon") as line:
        assert line.startswith("bonevat view: http://127.0.0.1:") and "/babylon.html" in line, line
        url = line.split()[2]
        shots = []
        for t in (0.5, 0.9):
            path = tmp_path / f"t{t}.png"
            out = run_page(
                f"{url}?count=50&frames=2&time={t}&pause=1&panel=0", screenshot=path, size=SIZE, root=ROOT
            )
            assert not out["errors"], out["errors"]
            noisy = [
                c for c in out["console"] if c["type"] in ("error", "warning") and not browser_note(c["text"])
            ]
            assert not noisy, noisy
            result = out["result"]
            assert "error" not in result, result
            png = base64.b64decode(result.pop("image").split(",", 1)[1])
            (tmp_path / f"t{t}.png").write_bytes(png)
            shots.append(np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float32))
    assert result["engine"] == "babylon" and result["count"] == 50 and result["drawCalls"] == 1, result
    drawn = np.abs(shots[0] - BACKGROUND).max(axis=2) > 24
    assert drawn.mean() > 0.01, drawn.mean()
    moved = np.abs(shots[0] - shots[1]).max(axis=2) > 32
    assert moved.mean() > 0.002, moved.mean()


def test_view_stadium_is_three_only(cesium):
    proc = subprocess.run(
        [sys.executable, "-m", "bonevat.cli", "view", str(cesium), "--engine", "babylon", "--stadium", "10"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 2 and "three.js only" in proc.stderr, proc.stderr
