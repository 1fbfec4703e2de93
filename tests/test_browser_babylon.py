"""bonevat-babylon in a real browser: headless Chromium (Debian's package, SwiftShader's WebGL2
and, with bonevat.web.browser.WEBGPU_CANVAS_FLAGS, SwiftShader's WebGPU) driving Babylon.js 9 (npm
@babylonjs/core, @babylonjs/loaders) through npm playwright-core.

One page, one browser launch for the whole module and both of Babylon's engines: it loads every
bake through Babylon's own glTF and EXR loaders with every request to another origin blocked (a
bake must play offline: Babylon would fetch fflate from a CDN for the EXR's ZIP compression),
reads back the skinned positions the GPU computes through the shipped module's material plugin
(one point per vertex into a float render target), and builds one scene with two bakes' crowds, a
shadow generator and picking — on the WebGL2 Engine (the bake's GLSL), then on the WebGPUEngine
(the bake's WGSL) for WEBGPU_VARIANTS and the same crowd scene. The tests below each check one
part of that page's answer.

Tolerance: the GPU and the decoder do the same float32 arithmetic (texel fetches of the same
half or float values, the same interpolation, nlerp and skinning sums) in another order and with
fused multiply-adds where the driver chooses. Each skinned coordinate is a sum of a handful of
products whose terms are at most about the mesh's extent; float32 rounds each step by 2^-24
relative, so the difference is a few tens of ulps of the largest coordinate (≈ 3e-6 of the
diagonal at 50 ulps). POSITION_REL = 1e-5 of the diagonal bounds ~170 ulps: a wrong frame, row,
bone, weight or fade moves vertices by 1e-3 of the diagonal or more.
"""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from conftest import ROOT, need_tool

from bonevat.decode import evaluate, evaluate_blend
from bonevat.io.bake_reader import read_bake

POSITION_REL = 1e-5
#: CesiumMan in every mode × precision; Soldier in each mode once, both precisions among them
#: (each bake costs seconds of CI; the shader is the same text for a given mode and layout).
VARIANTS = [("CesiumMan", m, p) for m in ("lbs", "matrix", "dqs") for p in ("half", "float")] + [
    ("Soldier", "lbs", "half"),
    ("Soldier", "matrix", "float"),
    ("Soldier", "dqs", "half"),
]
#: On Babylon's WebGPUEngine (the same page, after the WebGL2 runs): every mode of both characters,
#: both precisions (a float bake's rgba32float texture takes Babylon's unfilterable-float binding,
#: a half one the filterable one) and interpolation on and off among them, every case of _cases —
#: six runs, not VARIANTS × 2: each run compiles Babylon's WGSL PBR shader, seconds on SwiftShader.
WEBGPU_VARIANTS = [
    ("CesiumMan", "lbs", "half", True),
    ("CesiumMan", "matrix", "float", False),
    ("CesiumMan", "dqs", "float", True),
    ("Soldier", "lbs", "half", False),
    ("Soldier", "matrix", "float", True),
    ("Soldier", "dqs", "half", True),
]
#: Console lines of the browser's GL driver, not of bonevat or Babylon (see bonevat.web.browser).
DRIVER_NOTES = ("GPU stall due to ReadPixels", "GL Driver Message (OpenGL, Performance")


def _cases(meta):
    """Per clip: the start, a fraction inside, past the end looping (wraps) and clamped (holds);
    then mid cross-fades: from the last clip into each clip (CesiumMan, one clip: into itself at
    another time), weight 0.3 and 0.75."""
    out = []
    clips = meta["clips"]
    for c in clips:
        d = c["duration"]
        past = 1.3 * d + 0.01
        out += [
            {"clip": c["name"], "t": 0.0, "loop": True},
            {"clip": c["name"], "t": 0.37 * d, "loop": True},
            {"clip": c["name"], "t": past, "loop": True},
            {"clip": c["name"], "t": past, "loop": False},
        ]
    last = clips[-1]
    for c, w in zip(clips[:2], (0.3, 0.75), strict=False):
        out.append(
            {
                "clip": c["name"],
                "t": 0.41 * c["duration"],
                "loop": True,
                "from": last["name"],
                "tFrom": 0.8 * last["duration"],
                "w": w,
            }
        )
    if len(clips) == 1:
        c = clips[0]
        out.append(
            {
                "clip": c["name"],
                "t": 0.61 * c["duration"],
                "loop": True,
                "from": c["name"],
                "tFrom": 0.2 * c["duration"],
                "w": 0.75,
            }
        )
    return out


@pytest.fixture(scope="module")
def page(baked_variant):
    """Bake, serve, run the page once; {"result", "runs", "folders", "console", "errors"}."""
    from bonevat.web import web_dir
    from bonevat.web.browser import WEBGPU_CANVAS_FLAGS, browser_available, run_page
    from bonevat.web.server import StaticServer

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core (bash tools/install_browser.sh; npm ci): {why}")
    babylon = ROOT / "node_modules" / "@babylonjs"
    need_tool((babylon / "core" / "package.json").exists(), "npm @babylonjs/core (npm ci)")
    folders = {v: baked_variant(*v) for v in VARIANTS}
    runs, by_id = [], {}
    for (name, mode, precision), folder in folders.items():
        cases = _cases(read_bake(folder).meta)
        for interpolate in (True, False):
            rid = f"{name}-{mode}-{precision}-{'interp' if interpolate else 'nointerp'}"
            runs.append(
                {"id": rid, "url": f"/bakes/{folder.name}/", "interpolate": interpolate, "cases": cases}
            )
            by_id[rid] = folder
    # the same bake through PBRMaterial and StandardMaterial made by the page, not the glTF's
    for material in ("pbr", "standard"):
        folder = folders[("Soldier", "lbs", "half")]
        rid = f"Soldier-lbs-half-{material}"
        cases = _cases(read_bake(folder).meta)
        runs.append(
            {
                "id": rid,
                "url": f"/bakes/{folder.name}/",
                "interpolate": True,
                "cases": cases,
                "material": material,
            }
        )
        by_id[rid] = folder
    crowds = [
        {"url": f"/bakes/{folders[('CesiumMan', 'lbs', 'half')].name}/", "clip": "Anim_0"},
        {"url": f"/bakes/{folders[('Soldier', 'lbs', 'half')].name}/", "clip": "Run", "material": "standard"},
    ]
    webgpu = []
    for name, mode, precision, interpolate in WEBGPU_VARIANTS:
        folder = folders[(name, mode, precision)]
        rid = f"webgpu-{name}-{mode}-{precision}-{'interp' if interpolate else 'nointerp'}"
        cases = _cases(read_bake(folder).meta)
        webgpu.append(
            {"id": rid, "url": f"/bakes/{folder.name}/", "interpolate": interpolate, "cases": cases}
        )
        by_id[rid] = folder
    root = baked_variant.root
    job = {"runs": runs, "crowds": crowds, "webgpu": {"runs": webgpu, "crowds": crowds}}
    (root / "babylon-job.json").write_text(json.dumps(job))
    routes = {
        "/pages/": ROOT / "tests" / "browser",
        "/babylon/": babylon,
        "/bonevat-babylon/": web_dir() / "bonevat-babylon",
        "/bakes/": root,
    }
    with StaticServer(routes) as server:
        out = run_page(
            f"{server.url}pages/babylon.html?job=/bakes/babylon-job.json",
            root=ROOT,
            timeout_s=420,
            offline=True,
            flags=WEBGPU_CANVAS_FLAGS,
        )
    result = out["result"] or {}
    gpu = result.get("webgpu") or {}
    print(json.dumps({"page_seconds": result.get("seconds"), "webgpu_seconds": gpu.get("seconds")}))
    return {
        "result": result,
        "runs": runs,
        "webgpu": webgpu,
        "folders": by_id,
        "console": out["console"],
        "errors": out["errors"],
    }


def _worst(folder, run, got):
    """Largest distance over every case and vertex, as a fraction of each mesh's diagonal."""
    files = read_bake(folder)
    meta = files.meta
    diag = np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])
    pos = np.concatenate(
        [
            np.frombuffer(base64.b64decode(p["positions"]), np.float32).reshape(
                len(run["cases"]), p["count"], 3
            )
            for p in got["parts"]
        ],
        axis=1,
    )
    worst = {"plain": 0.0, "fade": 0.0}
    for k, c in enumerate(run["cases"]):
        clip = files.clip_index(c["clip"])
        if "from" in c:
            want, _ = evaluate_blend(
                files, files.clip_index(c["from"]), c["tFrom"], clip, c["t"], c["w"],
                loop=c["loop"], interpolate=run["interpolate"],
            )  # fmt: skip
        else:
            want, _ = evaluate(files, clip, c["t"], loop=c["loop"], interpolate=run["interpolate"])
        rel = float((np.linalg.norm(pos[k] - want, axis=1) / diag).max())
        assert rel <= POSITION_REL, (run["id"], c, rel)
        key = "fade" if "from" in c else "plain"
        worst[key] = max(worst[key], rel)
    return worst


def _runs(page, prefix):
    result = page["result"]
    assert "error" not in result, result.get("error")
    got = {r["id"]: r for r in result["runs"]}
    chosen = [r for r in page["runs"] if r["id"].startswith(prefix)]
    assert chosen
    return [(r, got[r["id"]]) for r in chosen]


def test_the_page_loads_offline_with_no_console_error_or_warning(page):
    """Nothing but the local server was asked for (Babylon's default fflate CDN would be blocked
    and reported), fflate came from the bake's own shaders/ folder, and neither Babylon nor
    bonevat printed an error or a warning on either engine."""
    assert not page["errors"], page["errors"]
    noisy = [
        c
        for c in page["console"]
        if c["type"] in ("error", "warning") and not any(n in c["text"] for n in DRIVER_NOTES)
    ]
    assert not noisy, noisy
    result = page["result"]
    assert "error" not in result, result.get("error")
    fflate = result["fflate"]
    assert (
        fflate["loaded"]
        and fflate["url"].startswith("http://127.0.0.1")
        and fflate["url"].endswith("/shaders/fflate.js")
    )
    assert result["version"] == 2  # Babylon's WebGL2 engine


@pytest.mark.parametrize("name", ["CesiumMan", "Soldier"])
def test_webgl2_positions_match_eval(page, name):
    """Every variant of the character, interpolation on and off, at the start, inside, past the
    end looping and clamped, and mid cross-fade (evaluate_blend), through the glTF's own
    materials (PBRMaterial from Babylon's glTF loader): within POSITION_REL of the diagonal."""
    worst = {}
    for run, got in _runs(page, f"{name}-"):
        if "material" in run:
            continue
        assert got["materials"] == ["PBRMaterial"] * len(got["materials"])
        worst[run["id"]] = _worst(page["folders"][run["id"]], run, got)
    print(json.dumps({"renderer": page["result"]["renderer"], "max_rel": worst}))


def test_pbr_and_standard_materials_skin_alike(page):
    """A PBRMaterial and a StandardMaterial made by the user, patched by the plugin, skin as the
    decoder does (the plugin's code points exist in both materials' shaders)."""
    for run, got in _runs(page, "Soldier-lbs-half-"):
        if "material" in run:
            _worst(page["folders"][run["id"]], run, got)


def test_two_bakes_in_one_scene_keep_their_own_programs(page):
    """Every bake loaded into the page's one scene got its own id (a define of its effects, which
    Babylon caches by defines), and each read back its own clip table: the checks above pass for
    all of them in one scene; here, the ids are distinct per (bake, interpolation)."""
    ids = {(r["url"], r["interpolate"]): g["bakeId"] for r, g in _runs(page, "") if "material" not in r}
    assert len(set(ids.values())) == len(ids)


def test_crowds_cast_moving_shadows_and_pick_by_their_clip_bounds(page):
    """Two bakes' crowds (source PBR materials; StandardMaterial) in one scene with a
    ShadowGenerator: the shadow map changes between two scene times (its depth pass runs the
    skinning) and is the same when a time is drawn again; a ray down through instance 1 picks
    instance 1, one beside the crowd picks none; the thin instances' culling box is the per-clip
    bounds of bonevat.json placed at each instance (x mirrored: glTF is right-handed, the scene
    left-handed). After the first frame, the playback and matrix buffers the GL draws every part
    from hold, exactly, what setPlayback and setMatrixAt wrote instance by instance (the crowd
    uploads them once, before the frame: a missed upload leaves the defaults there)."""
    result = page["result"]
    assert "error" not in result, result.get("error")
    _check_crowds(page, result["crowds"])
    uploaded = result["crowds"]["uploaded"]
    assert len(uploaded) == 2 and all(len(parts) > 0 and all(parts) for parts in uploaded), uploaded


def _check_crowds(page, crowds):
    a, b, a2 = crowds["shadowSums"]
    assert a != b, "the shadow map did not change with the animation"
    assert a == a2, "the shadow map is not a function of the scene time"
    bakes = [page["folders"]["CesiumMan-lbs-half-interp"], page["folders"]["Soldier-lbs-half-interp"]]
    for k, (crowd, folder) in enumerate(zip(crowds["crowds"], bakes, strict=True)):
        assert all(crowd["plugins"])
        want_class = "PBRMaterial" if k == 0 else "StandardMaterial"
        assert crowd["materials"] == [want_class] * len(crowd["materials"])
        assert crowd["pick"] == 1 and crowd["miss"] is None
        item = read_bake(folder).meta["meshes"]["items"][0]
        lo = np.min([b["min"] for b in item["bounds"]], axis=0)
        hi = np.max([b["max"] for b in item["bounds"]], axis=0)
        want_min = [-hi[0], lo[1], 4 * k + lo[2]]
        want_max = [6 - lo[0], hi[1], 4 * k + hi[2]]
        np.testing.assert_allclose(crowd["boxMin"], want_min, atol=1e-5)
        np.testing.assert_allclose(crowd["boxMax"], want_max, atol=1e-5)


def _webgpu(page):
    gpu = page["result"].get("webgpu")
    assert gpu is not None, page["result"].get("error")
    assert "error" not in gpu, gpu["error"]
    assert gpu["name"] == "WebGPU" and gpu["lost"] is None, gpu
    return gpu


def test_webgpu_engine_positions_match_eval(page):
    """Babylon's WebGPUEngine, in the same page after the WebGL2 runs: the glTF's PBRMaterials
    compiled from Babylon's WGSL (shaderLanguage 1) and patched with the bake's own bonevat.wgsl,
    every WEBGPU_VARIANTS run, every case (start, inside, past the end looping and clamped, mid
    cross-fade), read back through a point draw into a float render target: within POSITION_REL
    of the diagonal, the WebGL2 bound (same float32 arithmetic in another order; see the module
    docstring). The interpolation switch is taken: inside a clip the interpolating and the
    frame-holding decoders differ by far more than POSITION_REL, so a run with the wrong switch
    fails here. CesiumMan's clip is baked in rate sections (bonevat.json clips[].sections: uneven
    frame spacing), so its runs also prove the WGSL's section lookup; the module's clip table
    carries the same sections as bonevat.json."""
    gpu = _webgpu(page)
    got = {r["id"]: r for r in gpu["runs"]}
    worst = {}
    for run in page["webgpu"]:
        g = got[run["id"]]
        clips = read_bake(page["folders"][run["id"]]).meta["clips"]
        assert g["sections"] == [c["sections"]["runs"] if c.get("sections") else None for c in clips]
        assert g["materials"] == ["PBRMaterial"] * len(g["materials"]), g["materials"]
        assert g["languages"] == [1] * len(g["languages"]), g["languages"]
        worst[run["id"]] = _worst(page["folders"][run["id"]], run, g)
    print(json.dumps({"adapter": gpu["adapter"], "webgpu_max_rel": worst}))


def test_webgpu_crowds_cast_moving_shadows_and_pick_by_their_clip_bounds(page):
    """The crowd scene of the WebGL2 test above, on the WebGPUEngine: two bakes (PBR and
    StandardMaterial in WGSL), a ShadowGenerator whose depth pass (Babylon's ShadowDepthWrapper,
    WGSL) runs the plugin's skinning, so the shadow map changes with the scene time and repeats
    at a repeated time; picking and the culling box as on WebGL2."""
    _check_crowds(page, _webgpu(page)["crowds"])


def test_the_documented_babylon_page_works_as_written(baked_variant, tmp_path):
    """docs/engines/babylon.md's page, as written, served over HTTP beside a Soldier bake (lbs,
    half: what `bonevat bake Soldier.glb` writes by default) and npm's @babylonjs packages, every
    other origin blocked: no console error or warning, and a crowd that moves."""
    import re

    from PIL import Image

    from bonevat.web.browser import browser_available, run_page
    from bonevat.web.server import StaticServer

    ok, why = browser_available(ROOT)
    need_tool(ok, f"headless chromium + npm playwright-core: {why}")
    doc = (ROOT / "docs" / "engines" / "babylon.md").read_text()
    page = re.search(r"```html\n(.*?)```", doc, flags=re.S).group(1)
    # the page's render loop starts once the crowd is loaded: answer after its sixth frame
    probe = (
        "<script>window.__bonevat = new Promise((ok) => { const poll = () => "
        "(window.bvFrames ?? 0) >= 6 ? ok({ frames: window.bvFrames }) : setTimeout(poll, 100); "
        "poll(); });</script>"
    )
    # SwiftShader draws on the CPU: a frame every 400 ms leaves the page time to answer the driver
    throttle = (
        "<script>const bvRaf = window.requestAnimationFrame.bind(window); window.bvFrames = 0; "
        "window.requestAnimationFrame = (cb) => "
        "setTimeout(() => bvRaf((t) => { window.bvFrames++; cb(t); }), 400);"
        "</script>"
    )
    page = page.replace("<head>", "<head>\n" + throttle).replace("</body>", probe + "\n</body>")
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text(page)
    routes = {
        "/": site,
        "/bakes/soldier/": baked_variant("Soldier", "lbs", "half"),
        "/node_modules/@babylonjs/": ROOT / "node_modules" / "@babylonjs",
    }
    with StaticServer(routes) as server:
        out = run_page(
            server.url,
            screenshot=tmp_path / "a.png",
            screenshot2=(tmp_path / "b.png", 1500),
            size=(480, 270),
            root=ROOT,
            offline=True,
        )
    assert not out["errors"], out["errors"]
    noisy = [
        c
        for c in out["console"]
        if c["type"] in ("error", "warning")
        and "favicon.ico" not in c["url"]
        and not any(n in c["text"] for n in DRIVER_NOTES)
    ]
    assert not noisy, noisy
    a = np.asarray(Image.open(tmp_path / "a.png").convert("RGB"), dtype=np.float32)
    b = np.asarray(Image.open(tmp_path / "b.png").convert("RGB"), dtype=np.float32)
    assert a.std() > 10, "the page drew nothing"
    assert (np.abs(a - b).max(axis=2) > 32).mean() > 0.001, "the crowd did not move"


def test_every_bake_ships_the_module_and_the_pinned_fflate(baked_variant):
    """A bake's shaders/ holds bonevat-babylon as shipped and fflate.js, the packaged copy of npm
    fflate at the version package-lock.json pins (tools/vendor_fflate.py --check), which is the
    version Babylon's EXR loader asks its CDN for by default (fflate@0.8.2)."""
    import subprocess
    import sys

    from bonevat.web import babylon_module_text, fflate_text

    folder = baked_variant("CesiumMan", "lbs", "half")
    meta = read_bake(folder).meta
    shaders = folder / meta["shaders"]["folder"]
    assert (shaders / meta["shaders"]["babylon"]).read_text() == babylon_module_text()
    assert (shaders / "fflate.js").read_text() == fflate_text()
    lock = json.loads((ROOT / "package-lock.json").read_text())
    assert lock["packages"]["node_modules/fflate"]["version"] == "0.8.2"
    if (ROOT / "node_modules" / "fflate").exists():
        check = [sys.executable, str(ROOT / "tools" / "vendor_fflate.py"), "--check"]
        assert subprocess.run(check, capture_output=True, text=True).returncode == 0
    babylon = next(e for e in meta["engines"] if e["name"] == "babylon")
    assert babylon["files"] == [
        "shaders/bonevat.glsl",
        "shaders/bonevat.wgsl",
        "shaders/bonevat_babylon.js",
        "shaders/fflate.js",
    ]
    assert babylon["row_origin"] == "bottom"
