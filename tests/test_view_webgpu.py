"""`bonevat view`'s WebGPU probe: in headless Chromium with WebGPU (SwiftShader's Vulkan), the
viewer runs the bake's shaders/bonevat.wgsl, as shipped, in a compute pass for the compared
instance's clip and time and reports its distance from what three.js (WebGL2, the bake's GLSL)
computes for the same instance, and from the source rig; without WebGPU the panel says so and
nothing from bonevat reaches the console."""

from __future__ import annotations

import socket
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, asset, need_tool

from bonevat.bake import bake
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake

#: Roundings on the longest path of bv_skin's position, per side (lbs, interpolating): weight
#: w3 = 1 - (r + g + b) 3; motion = mix(a, b, u) 3; q = mix 3, dot 4, inverseSqrt 2 ulp + q * s 1,
#: counted twice (the rotation is quadratic in q) 20; position - pivot 1; bv_rotate's two cross
#: products, q.w * t and two sums 8; scale, + pivot, + motion, * w 4; the sum of four influences 3:
#: 45, rounded up to 64 for fused multiply-adds either compiler may or may not use.
ROUNDINGS = 64


def float32_bound(folder) -> float:
    """Largest WebGPU-vs-WebGL2 distance, as a fraction of a mesh's diagonal, that float32
    rounding allows. Both sides evaluate the same expressions from the same inputs (texels,
    attributes, and a clip time and frame fraction that are bit-identical: t = (0 - (-t)) * 1 and
    f = t * rate are single correctly rounded operations either side). Each rounding is at most
    2^-24 of a magnitude no larger than S = max |rest position| + 2 max |texel xyz| (|position -
    pivot| and |pivot + motion| are under it, and the rotation keeps lengths), so each coordinate
    of each side is within ROUNDINGS * 2^-24 * S of the exact value; the two sides differ by twice
    that per coordinate, by sqrt(3) times that in distance."""
    files = read_bake(folder)
    meta = files.meta
    rest = max(
        float(np.linalg.norm(prim.positions, axis=1).max()) for _, prims in files.meshes for prim in prims
    )
    texel = float(np.linalg.norm(np.asarray(files.texture.image, np.float64)[..., :3], axis=-1).max())
    s = rest + 2 * texel
    diag = min(m["diagonal"] for m in meta["meshes"]["items"])  # each mesh's distances over its own
    return 2 * np.sqrt(3) * ROUNDINGS * 2.0**-24 * s / diag


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    from bonevat.web.browser import browser_available

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")
    folder = write_bake(bake(asset("CesiumMan")), tmp_path_factory.mktemp("view-webgpu") / "cesium")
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
    yield f"http://127.0.0.1:{port}/", folder
    proc.terminate()
    proc.wait(timeout=10)


def _open(url, flags=()):
    from bonevat.web.browser import browser_note, run_page

    out = run_page(
        f"{url}?frames=2&count=16&time=0.5&pause=1", size=(480, 270), flags=flags, root=ROOT, timeout_s=45
    )
    assert not [e for e in out["errors"] if "ERR_ABORTED" not in e], out["errors"]
    noisy = [
        c
        for c in out["console"]
        if c["type"] == "error" or (c["type"] == "warning" and not browser_note(c["text"]))
    ]
    assert not noisy, noisy
    assert "error" not in out["result"], out["result"]
    return out["result"]


def test_webgpu_agrees_with_webgl2_to_float32_rounding(viewer):
    from bonevat.web.browser import WEBGPU_FLAGS

    url, folder = viewer
    result = _open(url, WEBGPU_FLAGS)
    probe = result["webgpu"]
    assert probe["offered"] is True and not probe["reason"] and not probe["errors"], probe
    bound = float32_bound(folder)
    assert probe["webgl"] <= bound, (probe, bound)
    # against the source rig, as the compare view measures the bone VAT: within verify's budget
    # and, since WebGPU and WebGL2 agree, the same figure as the compare view's to that rounding
    assert probe["rig"] < 1e-3, probe
    assert abs(probe["rig"] - result["compareError"]) <= bound, (probe, result["compareError"])
    text = result["webgpuText"]
    assert "vs WebGL2:\n  max" in text and "rig vs WebGPU:\n  max" in text, text
    print({"webgl": probe["webgl"], "bound": bound, "rig": probe["rig"], "compare": result["compareError"]})


def test_without_webgpu_the_panel_says_so(viewer):
    url, _ = viewer
    result = _open(url)
    assert result["webgpu"]["offered"] is False, result["webgpu"]
    assert result["webgpuText"].startswith("WebGPU: not offered by this browser"), result["webgpuText"]
    # the WebGL2 compare view goes on as before
    assert isinstance(result["compareError"], float) and result["compareError"] < 1e-3, result
