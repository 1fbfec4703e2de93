"""bonevat-three in a real browser: headless Chromium (Debian's package, SwiftShader's WebGL2),
driven by npm playwright-core. The GPU's skinned positions, read back one texel per vertex from a
float render target through the shipped module's patched materials, agree with the decoder
(`bonevat eval`) on the repository's characters, for every mode, half and float bakes,
interpolation on and off, at times that include a loop wrap and a clamp."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from conftest import ROOT, asset

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake

MODES = ("lbs", "matrix", "dqs")
PRECISIONS = ("half", "float")
#: As for the shaders on lavapipe (tests/test_shaders.py): the browser's GPU and the decoder do the
#: same float32 arithmetic in another order, a few float32 ulps of the largest coordinate.
POSITION_REL = 1e-5
#: Console lines that come from the browser's GL driver, not from bonevat or three.js: the
#: readback this test does stalls SwiftShader's pipeline, which ANGLE reports once.
DRIVER_NOTES = ("GPU stall due to ReadPixels",)


_BAKED: dict = {}


def _bake(root, name, mode, precision):
    key = (name, mode, precision)
    if key not in _BAKED:
        folder = root / f"{name}-{mode}-{precision}"
        write_bake(bake(asset(name), BakeOptions(mode=mode, precision=precision)), folder)
        _BAKED[key] = folder
    return _BAKED[key]


def _cases(meta):
    """Per clip: the start, a fraction inside, past the end looping (wraps) and clamped (holds)."""
    out = []
    for c in meta["clips"]:
        d = c["duration"]
        past = 1.3 * d + 0.01
        out += [
            (c["name"], 0.0, True),
            (c["name"], 0.37 * d, True),
            (c["name"], past, True),
            (c["name"], past, False),
        ]
    return [{"clip": n, "t": t, "loop": loop} for n, t, loop in out]


def _run(site, runs, tmp_path, name="job", page="parity.html", flags=()):
    from bonevat.web.browser import run_page

    server, root = site
    (root / f"{name}.json").write_text(json.dumps({"runs": runs}))
    out = run_page(f"{server.url}pages/{page}?job=/bakes/{name}.json", root=ROOT, timeout_s=240, flags=flags)
    assert not out["errors"] or all("ERR_ABORTED" in e for e in out["errors"]), out["errors"]
    noisy = [
        c
        for c in out["console"]
        if c["type"] in ("error", "warning") and not any(n in c["text"] for n in DRIVER_NOTES)
    ]
    assert not noisy, noisy
    result = out["result"]
    assert "error" not in result, result["error"]
    return result


def _check(root_folder, run, result_run):
    """Largest distance over every case and vertex, as a fraction of each mesh's diagonal."""
    files = read_bake(root_folder)
    meta = files.meta
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    got = np.concatenate(
        [
            np.frombuffer(base64.b64decode(p["positions"]), np.float32).reshape(
                len(run["cases"]), p["count"], 3
            )
            for p in result_run["parts"]
        ],
        axis=1,
    )
    worst = 0.0
    for k, c in enumerate(run["cases"]):
        want, _ = evaluate(
            files, files.clip_index(c["clip"]), c["t"], loop=c["loop"], interpolate=run["interpolate"]
        )
        rel = float((np.linalg.norm(got[k] - want, axis=1) / diag).max())
        assert rel <= POSITION_REL, (run["id"], c, rel)
        worst = max(worst, rel)
    return worst


@pytest.mark.parametrize("name", ["CesiumMan", "Soldier"])
def test_webgl2_positions_match_eval(browser, site, tmp_path, name):
    """Every mode × precision × interpolation of one character, in one page."""
    _, root = site
    runs, folders = [], {}
    for mode in MODES:
        for precision in PRECISIONS:
            folder = _bake(root, name, mode, precision)
            cases = _cases(read_bake(folder).meta)
            for interpolate in (True, False):
                rid = f"{name}-{mode}-{precision}-{'interp' if interpolate else 'nointerp'}"
                folders[rid] = folder
                url = f"/bakes/{folder.name}/"
                runs.append({"id": rid, "url": url, "interpolate": interpolate, "cases": cases})
    result = _run(site, runs, tmp_path, f"parity-{name}")
    worst = {}
    for run, got in zip(runs, result["runs"], strict=True):
        assert got["id"] == run["id"]
        worst[run["id"]] = _check(folders[run["id"]], run, got)
    print(json.dumps({"renderer": result["renderer"], "max_rel": worst}))


def test_every_material_type_skins_with_uv1_in_use(browser, site, tmp_path):
    """Standard, physical, lambert, phong, basic, toon, depth and distance materials all run the
    bake's skinning (shadows move), and a material reading UV channel 1 (aoMap.channel = 1)
    compiles next to the packed indices."""
    _, root = site
    folder = _bake(root, "CesiumMan", "lbs", "half")
    cases = _cases(read_bake(folder).meta)
    materials = ["basic", "standard", "physical", "lambert", "phong", "toon", "depth", "distance", "aouv1"]
    runs = [
        {"id": m, "url": f"/bakes/{folder.name}/", "interpolate": True, "cases": cases, "material": m}
        for m in materials
    ]
    result = _run(site, runs, tmp_path, "materials")
    for run, got in zip(runs, result["runs"], strict=True):
        _check(folder, run, got)


def test_two_bakes_in_one_page_keep_their_own_programs(browser, site, tmp_path):
    """Two bakes in one renderer: each material compiles its own bake's GLSL (its own clip table),
    not the first bake's program from three.js's cache."""
    _, root = site
    a = _bake(root, "CesiumMan", "lbs", "half")
    b = _bake(root, "Soldier", "lbs", "half")
    runs = []
    for folder in (a, b, a):
        runs.append(
            {
                "id": folder.name,
                "url": f"/bakes/{folder.name}/",
                "interpolate": True,
                "cases": _cases(read_bake(folder).meta),
            }
        )
    result = _run(site, runs, tmp_path, "two-bakes")
    assert result["runs"][0]["cacheKey"] != result["runs"][1]["cacheKey"]
    for run, got, folder in zip(runs, result["runs"], (a, b, a), strict=True):
        _check(folder, run, got)


def test_a_bonevat1_bake_still_plays(browser, site, tmp_path):
    """tests/fixtures/bonevat1 (a bake written by bonevat/1 code, its own GLSL beside it): today's
    bonevat-three loads it and skins it like the decoder, within the same bound."""
    import shutil

    _, root = site
    folder = root / "bonevat1"
    if not folder.exists():
        shutil.copytree(ROOT / "tests" / "fixtures" / "bonevat1" / "RiggedSimple", folder)
    assert json.loads((folder / "bonevat.json").read_text())["schema"] == "bonevat/1"
    run = {
        "id": "bonevat1",
        "url": "/bakes/bonevat1/",
        "interpolate": True,
        "cases": _cases(read_bake(folder).meta),
    }
    result = _run(site, [run], tmp_path, "bonevat1")
    _check(folder, run, result["runs"][0])


@pytest.mark.parametrize("name", ["CesiumMan", "Soldier"])
def test_webgpu_runs_the_emitted_wgsl_like_eval(browser, site, tmp_path, name):
    """The bake's shaders/bonevat.wgsl in Chromium's WebGPU (SwiftShader's Vulkan here), every mode,
    half and float, interpolation on and off, through a compute pass, against the decoder."""
    from bonevat.web.browser import WEBGPU_FLAGS

    _, root = site
    runs, folders = [], {}
    for mode in MODES:
        for precision in PRECISIONS:
            folder = _bake(root, name, mode, precision)
            cases = _cases(read_bake(folder).meta)
            for interpolate in (True, False):
                rid = f"webgpu-{name}-{mode}-{precision}-{'interp' if interpolate else 'nointerp'}"
                folders[rid] = folder
                runs.append(
                    {"id": rid, "url": f"/bakes/{folder.name}/", "interpolate": interpolate, "cases": cases}
                )
    result = _run(site, runs, tmp_path, f"webgpu-{name}", page="webgpu.html", flags=WEBGPU_FLAGS)
    assert not result["errors"], result["errors"]
    worst = {}
    for run, got in zip(runs, result["runs"], strict=True):
        worst[run["id"]] = _check(folders[run["id"]], run, got)
    print(json.dumps({"adapter": result["adapter"], "max_rel": worst}))


def test_the_documented_three_js_page_works_as_written(browser, tmp_path):
    """docs/shaders.md's three.js steps, as written: `bonevat bake` into site/bakes/soldier, three
    from npm beside it, the page from the doc, served over HTTP: it loads with no console error
    or warning and draws a crowd that moves."""
    import re
    import subprocess
    import sys

    from PIL import Image

    from bonevat.web.browser import run_page
    from bonevat.web.server import StaticServer

    doc = (ROOT / "docs" / "shaders.md").read_text()
    section = doc[doc.index("## three.js (bonevat-three)") :]
    page = re.search(r"```html\n(.*?)```", section, flags=re.S).group(1)
    site = tmp_path / "site"
    (site / "bakes").mkdir(parents=True)
    cmd = [
        sys.executable,
        "-m",
        "bonevat.cli",
        "bake",
        str(asset("Soldier")),
        "-o",
        str(site / "bakes" / "soldier"),
    ]
    subprocess.run(cmd, check=True, capture_output=True)
    # the doc's page, and a probe that reports once the canvas is in the page
    probe = (
        "<script>window.__bonevat = new Promise((ok) => { const poll = () => "
        "document.querySelector('canvas') ? setTimeout(() => ok({ canvas: true }), 6000) "
        ": setTimeout(poll, 100); poll(); });</script>"
    )
    # SwiftShader draws on the CPU: a frame every 400 ms leaves the page time to answer the driver
    throttle = (
        "<script>const bvRaf = window.requestAnimationFrame.bind(window); "
        "window.requestAnimationFrame = (cb) => setTimeout(() => bvRaf(cb), 400);</script>"
    )
    page = page.replace("<head>", "<head>\n" + throttle).replace("</body>", probe + "\n</body>")
    (site / "index.html").write_text(page)
    routes = {"/": site, "/node_modules/three/": ROOT / "node_modules" / "three"}
    with StaticServer(routes) as server:
        out = run_page(
            server.url,
            screenshot=tmp_path / "a.png",
            screenshot2=(tmp_path / "b.png", 1500),
            size=(480, 270),
            root=ROOT,
        )
    assert not [e for e in out["errors"] if "ERR_ABORTED" not in e], out["errors"]
    # the browser asks every site for /favicon.ico; the doc's page has none, which is not an error of it
    noisy = [c for c in out["console"] if c["type"] in ("error", "warning") and "favicon.ico" not in c["url"]]
    assert not noisy, noisy
    a = np.asarray(Image.open(tmp_path / "a.png").convert("RGB"), dtype=np.float32)
    b = np.asarray(Image.open(tmp_path / "b.png").convert("RGB"), dtype=np.float32)
    assert a.std() > 10, "the page drew nothing"
    assert (np.abs(a - b).max(axis=2) > 32).mean() > 0.001, "the crowd did not move"
