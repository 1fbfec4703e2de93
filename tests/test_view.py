"""`bonevat view`: the page loads in headless Chromium with no console error or warning, draws a
crowd (pixel statistics against a golden image, with a tolerance), moves between two times, and
its rig-vs-bone-VAT comparison measures the bake against three.js's own SkinnedMesh, with nothing
fitted: what it reports for Soldier lies within what `bonevat verify` reports for the same bake."""

from __future__ import annotations

import contextlib
import json
import math
import shutil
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


@contextlib.contextmanager
def _serve(folder):
    """`bonevat view FOLDER` on a free port, for the block; gives its address."""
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
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _need_browser():
    from bonevat.web.browser import browser_available

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")


@pytest.fixture(scope="module")
def cesium(tmp_path_factory):
    _need_browser()
    return write_bake(bake(asset("CesiumMan")), tmp_path_factory.mktemp("view") / "cesium")


@pytest.fixture(scope="module")
def served(cesium):
    with _serve(cesium) as url:
        yield url


def _page(url, query, path=None):
    from bonevat.web.browser import browser_note, run_page

    out = run_page(f"{url}?{query}", screenshot=path, size=SIZE, root=ROOT)
    assert not [e for e in out["errors"] if "ERR_ABORTED" not in e], out["errors"]
    # the viewer's WebGPU probe asks for an adapter; without one Chromium warns, and the panel says so
    noisy = [c for c in out["console"] if c["type"] in ("error", "warning") and not browser_note(c["text"])]
    assert not noisy, out["console"]
    assert "error" not in out["result"], out["result"]
    return out["result"]


def _shot(url, path, t):
    from PIL import Image

    result = _page(url, f"frames=2&count=100&time={t}&pause=1&panel=0", path)
    return result, np.asarray(Image.open(path).convert("RGB"), dtype=np.float32)


def test_view_draws_a_moving_crowd_and_measures_it(served, tmp_path, request):
    from PIL import Image

    result, a = _shot(served, tmp_path / "a.png", 0.5)
    _, b = _shot(served, tmp_path / "b.png", 0.9)
    assert result["count"] == 100 and result["frames"] == 2
    # the comparison panel: the bone VAT against three.js's SkinnedMesh of the source, within
    # the bake's own accuracy budget (1e-3 of the mesh's diagonal) at a sampled frame (t = 0.5)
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


def test_view_says_when_the_source_is_not_the_bake(cesium, tmp_path):
    """Meshes that are not the bake's (here the metadata names another, as a source re-exported
    since the bake would): the panel says which, and nothing is measured or tinted."""
    folder = tmp_path / "renamed"
    shutil.copytree(cesium, folder)
    meta = json.loads((folder / "bonevat.json").read_text())
    meta["meshes"]["items"][0]["name"] = "Renamed"
    (folder / "bonevat.json").write_text(json.dumps(meta))
    with _serve(folder) as url:
        result = _page(url, "frames=1&count=1&time=0.5&pause=1")
    why = "not compared: the source's meshes (Cesium_Man) are not the bake's (Renamed)"
    assert result["compareError"] == why and result["compare"] is None, result
    assert "rig vs bone VAT: not compared" in result["stats"], result["stats"]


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


#: readSkinnedPositions against bonevat's decoder (tests/test_browser.py), of each mesh's diagonal
GPU_VS_DECODER = 1e-5
EPS32 = 2.0**-24


def _depth(bones):
    """Bones on the longest chain from a root."""

    def depth(b):
        return 0 if b < 0 else 1 + depth(bones[b]["parent"])

    return max(depth(b) for b in range(len(bones)))


def test_view_measures_soldier_as_verify_does(tmp_path):
    """The viewer's rig-vs-bone-VAT figure for Soldier (0.01 root scale, a rotated root: a bind
    frame M far from identity) against `bonevat verify --json` of the same default bake.

    The viewer reports V(t) = max_v |gpu_v(t) − three_v(t)| / d_mesh; verify, at its sampled
    frames and midpoints, E(t) = max_v |dec_v(t) − ref_v(t)| / d_mesh, where dec is bonevat's
    float32 decoder and ref the source skinned per the glTF spec in float64. Both sides are in
    the source's glTF scene space (the viewer takes the placement of the rig back out, exactly),
    so by the triangle inequality |V(t) − E(t)| ≤ max|gpu − dec| / d + max|three − ref| / d:

    * gpu − dec: the shaders against the decoder, GPU_VS_DECODER (tests/test_browser.py);
    * three − ref: three.js evaluates the same spec from the same float32 inputs (positions,
      inverse binds, keyframes) in doubles, except that its interpolants return each animated
      local translation, rotation and scale in a Float32Array (relative rounding ≤ 2⁻²⁴ per
      component) and it renormalises the weights (their float32 sum is 1 within 4·2⁻²⁴). With
      R the largest distance from the origin of any posed vertex or joint (√3 × the largest
      coordinate of the clip's bounds and of the bone pivots), a rounded quaternion turns its
      subtree by ≤ 4·2⁻²⁴ rad, moving a vertex by ≤ 4·2⁻²⁴·2R, a rounded translation or scale
      moves it by ≤ 2⁻²⁴·2R each: ≤ 12·2⁻²⁴·R per animated level, over the chain's depth (+2
      for animated nodes above the root bone), + 4·2⁻²⁴·R for the weights.

    So at the frame where verify found its largest error V must be that error within the slack
    (a mistake of frame, scale, time or vertex order moves it far more), and at a midpoint V must
    stay under verify's largest midpoint error plus the slack, and above the slack on some mesh (nothing
    fitted it away). verify runs while the page measures the midpoint.
    """
    _need_browser()
    folder = write_bake(bake(asset("Soldier")), tmp_path / "soldier")
    verify = subprocess.Popen(
        [sys.executable, "-m", "bonevat.cli", "verify", str(folder), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    meta = json.loads((folder / "bonevat.json").read_text())
    rows = next(c for c in meta["clips"] if c["name"] == "Run")
    query = "frames=1&count=1&clip=Run&pause=1&offsets=0&time="
    try:
        with _serve(folder) as url:
            mid = (rows["frames"] // 3 + 0.5) / rows["rate"]
            at_mid = _page(url, f"{query}{mid!r}")
            out, err = verify.communicate(timeout=90)
            assert verify.returncode in (0, 1), err
            report = json.loads(out)
            clip = next(c for c in report["clips"] if c["name"] == "Run")
            worst = max(clip["meshes"], key=lambda m: m["max_rel_error"])
            frame = round(worst["worst"][0]["time"] * rows["rate"])  # verify's worst time, as a frame
            at_frame = _page(url, f"{query}{frame / rows['rate']!r}")
    finally:
        if verify.poll() is None:
            verify.kill()
            verify.wait()

    coords = rows["bounds"]["min"] + rows["bounds"]["max"] + [x for b in meta["bones"] for x in b["pivot"]]
    r = math.sqrt(3) * max(abs(x) for x in coords)
    three = (12 * (_depth(meta["bones"]) + 2) + 4) * EPS32 * r
    slack = {m["name"]: GPU_VS_DECODER + three / m["diagonal"] for m in meta["meshes"]["items"]}

    got = at_frame["compare"]
    assert got["clip"] == "Run" and not got["wrap"], got
    shown = f"{at_frame['compareError']:.2e}".replace("e-0", "e-")  # as JavaScript's toExponential(2)
    assert f"rig vs bone VAT: max {shown} of the mesh's diagonal" in at_frame["stats"], at_frame["stats"]
    # the worst mesh at verify's worst frame: verify's figure, within the slack
    v = got["perMesh"][worst["name"]]
    assert math.isclose(v, worst["max_rel_error"], abs_tol=slack[worst["name"]]), (v, worst, slack)
    # every mesh at that frame: no more than verify's largest over the frames
    for m in clip["meshes"]:
        assert got["perMesh"][m["name"]] <= m["max_rel_error"] + slack[m["name"]], (m["name"], got)
    # at the midpoint: no more than verify's largest over the midpoints, and not fitted away (above
    # the slack on some mesh: the visor, whose weights now sit on w0's 1/1020 grid, may fall below
    # its own, which its small diagonal makes large)
    got = at_mid["compare"]
    assert got["clip"] == "Run" and not got["wrap"], got
    for m in clip["meshes"]:
        e = got["perMesh"][m["name"]]
        assert e <= m["midpoints"]["max_rel_error"] + slack[m["name"]], (m["name"], got)
    assert any(got["perMesh"][m["name"]] > slack[m["name"]] for m in clip["meshes"]), (got, slack)
