"""`bonevat view`: the page loads in headless Chromium with no console error or warning, draws a
crowd (pixel statistics against a golden image, with a tolerance), moves between two times, and
its rig-vs-bone-VAT comparison measures the bake against three.js's own SkinnedMesh."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, asset, need_tool

from bonevat.bake import bake
from bonevat.output import write_bake

GOLDEN = ROOT / "tests" / "golden" / "view_cesiumman.png"
SIZE = (640, 360)
#: SwiftShader renders the same page to the same pixels here; the tolerance allows another
#: Chromium/SwiftShader build to round differently along edges: mean |Δ| ≤ 4 of 255, and no more
#: than 3% of the pixels off by over 32.
MEAN_DIFF = 4.0
FAR_SHARE = 0.03


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    from bonevat.web.browser import browser_available

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")
    folder = write_bake(bake(asset("CesiumMan")), tmp_path_factory.mktemp("view") / "cesium")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "bonevat.cli", "view", str(folder), "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    line = proc.stdout.readline()
    assert line.startswith(f"bonevat view: http://127.0.0.1:{port}/"), line + proc.stderr.read()
    yield f"http://127.0.0.1:{port}/"
    proc.terminate()
    proc.wait(timeout=10)


def _shot(url, path, t):
    from PIL import Image

    from bonevat.web.browser import BROWSER_NOTES, run_page

    out = run_page(
        f"{url}?frames=2&count=100&time={t}&pause=1&panel=0", screenshot=path, size=SIZE, root=ROOT
    )
    assert not [e for e in out["errors"] if "ERR_ABORTED" not in e], out["errors"]
    # the viewer's WebGPU probe asks for an adapter; without one Chromium warns, and the panel says so
    noisy = [
        c for c in out["console"] if c["type"] in ("error", "warning") and c["text"] not in BROWSER_NOTES
    ]
    assert not noisy, out["console"]
    assert "error" not in out["result"], out["result"]
    return out["result"], np.asarray(Image.open(path).convert("RGB"), dtype=np.float32)


def test_view_draws_a_moving_crowd_and_measures_it(served, tmp_path, request):
    from PIL import Image

    result, a = _shot(served, tmp_path / "a.png", 0.5)
    _, b = _shot(served, tmp_path / "b.png", 0.9)
    assert result["count"] == 100 and result["frames"] == 2
    # the comparison panel: the bone VAT against three.js's SkinnedMesh of the source, within
    # the bake's own accuracy budget (verify's default tolerance, 1e-3 of the diagonal)
    assert isinstance(result["compareError"], float) and result["compareError"] < 1e-3, result
    # the crowd moved between the two times (the crowd's half of the picture)
    crowd = slice(0, int(SIZE[0] * 0.6))
    moved = np.abs(a[:, crowd] - b[:, crowd]).max(axis=2) > 32
    assert moved.mean() > 0.002, moved.mean()
    if request.config.getoption("--regen-golden") or not GOLDEN.exists():
        GOLDEN.parent.mkdir(exist_ok=True)
        Image.fromarray(a.astype(np.uint8)).save(GOLDEN)
        if not request.config.getoption("--regen-golden"):
            pytest.fail(f"wrote a new golden image {GOLDEN}; check it and commit it")
    golden = np.asarray(Image.open(GOLDEN).convert("RGB"), dtype=np.float32)
    diff = np.abs(a - golden)
    far = (diff.max(axis=2) > 32).mean()
    if diff.mean() > MEAN_DIFF or far > FAR_SHARE:
        Image.fromarray(np.clip(diff * 4, 0, 255).astype(np.uint8)).save(tmp_path / "diff.png")
        pytest.fail(
            f"view differs from {GOLDEN.name}: mean {diff.mean():.2f}, {far:.1%} far; diff in {tmp_path}"
        )


def test_view_refuses_a_folder_that_is_not_a_bake(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "bonevat.cli", "view", str(tmp_path), "--port", "0"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    assert "is not a bake folder" in proc.stderr and "Traceback" not in proc.stderr
    time.sleep(0)
