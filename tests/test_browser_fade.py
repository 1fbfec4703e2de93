"""bonevat-three's cross-fades in headless Chromium (SwiftShader's WebGL2): the pose pass
(bv_pose_fragment into a float32 render target) and the vertex shader that reads its row
(bv_skin_pose), read back one texel per vertex, against the decoder's joint-space blend
(`evaluate_blend(..., space="joint")`); the mesh-space fade (bv_skin_blend) against its mesh-space
blend; a crowd's timed `crossFade` before, during and after the fade; and the one clear error bad
fades throw."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest
from conftest import ROOT, asset

from bonevat.bake import BakeOptions, bake
from bonevat.decode import evaluate, evaluate_blend
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake

#: The GPU and the decoder agree within float32 rounding, not bit for bit: the pass composes up to
#: depth + 1 float32 affine products and an inverse per level (SwiftShader's arithmetic, a few ulps
#: each, in another order than numpy's), then skins as bv_skin does (tests/test_browser.py's
#: bound). Float32's step is 6e-8 of the largest coordinate; 1e-5 of the diagonal (the issue's
#: bound for the pass) leaves ~100 such steps for the chain.
POSITION_REL = 1e-5
WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)
MODES = ("lbs", "dqs", "matrix")
DRIVER_NOTES = ("GPU stall due to ReadPixels",)
#: At w = 0 and 1 the pose is the clip's own to the same bound: the locals compose back to the
#: clip's worlds within float32 rounding, in matrix mode too (its float16 rows are no exact
#: rotation times scale, but R(q)ᵀ M keeps the rest of M in the stretch).


def _bake(root, name, mode):
    folder = root / f"{name}-{mode}"
    if not folder.exists():
        write_bake(bake(asset(name), BakeOptions(mode=mode)), folder)
    return folder


def _joint(f, a, t_a, b, t_b, w, loop=True):
    return evaluate_blend(f, a, t_a, b, t_b, w, loop=loop, space="joint")[0]


# --- the browser ---


def _pairs(meta):
    names = [c["name"] for c in meta["clips"]]
    wanted = [("Idle", "Run"), ("Walk", "Run")]
    pairs = [p for p in wanted if p[0] in names and p[1] in names]
    return pairs or [(names[0], names[-1])]  # one clip: the clip faded into itself at another time


def _fade_cases(meta):
    """Per pair and weight: both clips inside their loop, both past the end looping (a wrap), and
    both past the end clamped (held on the last frame); one mesh-space case per pair."""
    dur = {c["name"]: c["duration"] for c in meta["clips"]}
    cases = []
    for a, b in _pairs(meta):
        for w in WEIGHTS:
            cases.append({"clip": a, "t": 0.37 * dur[a], "to": b, "tTo": 0.61 * dur[b], "w": w, "loop": True})
            wrap = {"t": 1.3 * dur[a] + 0.01, "tTo": 1.7 * dur[b] + 0.02}
            cases.append({"clip": a, **wrap, "to": b, "w": w, "loop": True})
            cases.append(
                {"clip": a, "t": 1.3 * dur[a] + 0.01, "to": b, "tTo": 0.5 * dur[b], "w": w, "loop": False}
            )
        inside = {"t": 0.37 * dur[a], "tTo": 0.61 * dur[b]}
        cases.append({"clip": a, **inside, "to": b, "w": 0.5, "loop": True, "space": "mesh"})
    return cases


def _positions(result_run, n):
    return np.concatenate(
        [
            np.frombuffer(base64.b64decode(p["positions"]), np.float32).reshape(n, p["count"], 3)
            for p in result_run["parts"]
        ],
        axis=1,
    )


def _diag(meta):
    return np.concatenate([np.full(m["vertices"], m["diagonal"]) for m in meta["meshes"]["items"]])


def _rel(got, want, diag):
    return float((np.linalg.norm(got - want, axis=1) / diag).max())


def _run(site, runs, name):
    """Run the fade page on ``runs``; its result, after checking the console is clean."""
    from bonevat.web.browser import run_page

    server, root = site
    (root / f"{name}.json").write_text(json.dumps({"runs": runs}))
    out = run_page(f"{server.url}pages/fade.html?job=/bakes/{name}.json", root=ROOT, timeout_s=240)
    assert not out["errors"] or all("ERR_ABORTED" in e for e in out["errors"]), out["errors"]
    noisy = [
        c
        for c in out["console"]
        if c["type"] in ("error", "warning") and not any(n in c["text"] for n in DRIVER_NOTES)
    ]
    assert not noisy, noisy
    assert "error" not in out["result"], out["result"]["error"]
    return out["result"]


TIMED = {
    "from": {"clip": "Walk", "start": 0, "speed": 1, "loop": True},
    "at": 2.0,
    "fade": {"to": "Run", "duration": 2.0},
    "times": [1.0, 3.0, 4.5],
}


@pytest.fixture(scope="module")
def page(browser, site):
    """One page for every test of this file (one browser start): the parity runs of CesiumMan in
    every bone mode and of Soldier (deeper, two clip pairs) in lbs and dqs — matrix on Soldier
    passes too (4.4e-6 when measured) but costs 20 s of CI —, the timed fade and the bad inputs."""
    _, root = site
    runs, files = [], {}
    for name in ("CesiumMan", "Soldier"):
        for mode in MODES if name == "CesiumMan" else ("lbs", "dqs"):
            folder = _bake(root, name, mode)
            files[(name, mode)] = read_bake(folder)
            cases = _fade_cases(files[(name, mode)].meta)
            runs.append({"id": f"{name}-{mode}", "url": f"/bakes/{folder.name}/", "cases": cases})
    soldier, cesium = (f"/bakes/{_bake(root, n, 'lbs').name}/" for n in ("Soldier", "CesiumMan"))
    runs.append({"id": "timed", "url": soldier, "timed": TIMED})
    runs.append({"id": "bad", "url": soldier, "bad": {"other": cesium}})
    result = _run(site, runs, "fade")
    got = {r["id"]: r for r in result["runs"]}
    assert [r["id"] for r in result["runs"]] == [r["id"] for r in runs]
    return {"runs": runs, "got": got, "files": files, "renderer": result["renderer"]}


@pytest.mark.parametrize("name", ["CesiumMan", "Soldier"])
def test_joint_space_pose_pass_matches_the_decoder(page, name):
    """The bone modes of the page, every weight of WEIGHTS, looping (inside and wrapped) and clamped: the
    pass's pose row skinned by bv_skin_pose against the decoder's joint-space blend, and w = 0 / 1
    against each clip's own pose (`evaluate`); the mesh-space case against the mesh-space blend.
    Soldier's joint-space poses at w = ½ are far (> 100× the bound) from the mesh-space ones: the
    comparison tells the two apart."""
    worst = {}
    for run in page["runs"]:
        if not run["id"].startswith(f"{name}-"):
            continue
        got, mode = page["got"][run["id"]], run["id"].split("-")[1]
        f = page["files"][(name, mode)]
        diag = _diag(f.meta)
        pos = _positions(got, len(run["cases"]))
        assert got["slotsLeft"] == 0, got
        worst[mode] = 0.0
        for k, c in enumerate(run["cases"]):
            a, b, loop = f.clip_index(c["clip"]), f.clip_index(c["to"]), c["loop"]
            if c.get("space") == "mesh":
                want, _ = evaluate_blend(f, a, c["t"], b, c["tTo"], c["w"], loop=loop)
            else:
                want = _joint(f, a, c["t"], b, c["tTo"], c["w"], loop=loop)
                if c["w"] in (0.0, 1.0):  # the clips' own poses at the ends
                    own, _ = evaluate(f, *((a, c["t"]) if c["w"] == 0 else (b, c["tTo"])), loop=loop)
                    assert _rel(pos[k], own, diag) <= POSITION_REL, (run["id"], c)
                elif name == "Soldier" and c["w"] == 0.5:
                    mesh, _ = evaluate_blend(f, a, c["t"], b, c["tTo"], c["w"], loop=loop)
                    assert _rel(pos[k], mesh, diag) > 100 * POSITION_REL, (run["id"], c)
            rel = _rel(pos[k], want, diag)
            assert rel <= POSITION_REL, (run["id"], c, rel)
            worst[mode] = max(worst[mode], rel)
    assert set(worst) == (set(MODES) if name == "CesiumMan" else {"lbs", "dqs"})
    print(json.dumps({"renderer": page["renderer"], "max_rel": worst}))


def test_crossfade_schedules_runs_and_ends_the_fade(page):
    """A Soldier instance walking crossFades to Run at scene time 2 over 2 s: at time 1 it walks,
    at 3 (w = ½ exactly) it is the joint-space blend of Walk at 3 s and Run at 1 s, at 4.5 the
    fade is over: it plays Run from time 2 alone, its slot freed, and no pass runs."""
    steps = page["got"]["timed"]["timed"]
    f = page["files"][("Soldier", "lbs")]
    diag = _diag(f.meta)
    walk, run = f.clip_index("Walk"), f.clip_index("Run")
    want = [evaluate(f, walk, 1.0)[0], _joint(f, walk, 3.0, run, 1.0, 0.5), evaluate(f, run, 2.5)[0]]
    for step, expected in zip(steps, want, strict=True):
        assert _rel(_positions(step, 1)[0], expected, diag) <= POSITION_REL, step["time"]
    assert [s["fading"] for s in steps] == [True, True, False]
    assert [s["slots"] for s in steps] == [1, 1, 0]
    assert steps[2]["playback"] == {"clip": run, "start": 2.0, "speed": 1.0, "loop": True}
    assert steps[1]["playback"]["clip"] == walk


def test_bad_fades_throw_one_clear_error(page):
    """A weight outside [0, 1], a fade into a bake of another skeleton, into another bake of the
    same skeleton, an unknown clip, a zero duration, an unknown space, and a joint-space fade of a
    bake without bones[].bind: each one Error naming the problem, no slot left taken; the
    mesh-space fade of that bake still runs."""
    bad = page["got"]["bad"]["bad"]
    assert all("[0, 1]" in bad[k] for k in ("weight_above", "weight_below", "weight_nan"))
    assert "duration" in bad["duration_zero"]
    assert "NoSuchClip" in bad["unknown_clip"]
    assert "skeletons differ" in bad["other_skeleton"]
    assert "bonevat combine" in bad["same_skeleton_other_bake"]
    assert "space" in bad["space"]
    assert "bones[].bind" in bad["no_bind"] and "bake it again" in bad["no_bind"]
    assert bad["no_bind_mesh"] is None
    assert bad["slots_after_errors"] == 0
