"""bonevat-three's sockets in headless Chromium (SwiftShader's WebGL2): the prop vertices the GPU
moves through the socket material (the bake's bv_bone_transform), and the CPU matrices of
``boneTransform``, ``crowd.boneMatrixAt`` and ``bake.boneMatrixAt`` (an instance's matrix of a
bone), against ``bonevat.decode.bone_transform``; ``crowd.attach`` adds to the crowd a prop sharing
its instance matrices and playback. One bake is played through the modules its folder ships
(``shaders/bonevat_three.js`` and the ``bonevat-sockets.js`` and ``bonevat-lod.js`` beside it),
its LodCrowd's ``boneMatrixAt`` included.

Tolerance: the GPU and the decoder do the same float32 arithmetic in another order, within 1e-5 of
the diagonal as for skinned positions (tests/test_browser.py); the CPU module computes in float64
from the same texels, so it differs from the float32 decoder by its float32 rounding, also within
1e-5 of the diagonal (positions) and 1e-5 per unit column (linear part)."""

from __future__ import annotations

import base64
import json

import numpy as np
from conftest import asset
from test_browser import _run

from bonevat.bake import BakeOptions, bake
from bonevat.decode import bone_transform
from bonevat.io.bake_reader import read_bake
from bonevat.output import write_bake

REL = 1e-5
POINTS = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, -0.3]]


def _offset() -> np.ndarray:
    c, s = np.cos(0.4), np.sin(0.4)
    return np.array([[c, -s, 0, 0.05], [s, c, 0, -0.02], [0, 0, 1, 0.1], [0, 0, 0, 1]])


def test_props_follow_the_bone_on_the_gpu_and_the_cpu_matrices_are_the_decoders(browser, site, tmp_path):
    _, root = site
    runs, files = [], {}
    rng = np.random.default_rng(3)
    for mode, precision in (("lbs", "half"), ("matrix", "float"), ("dqs", "half")):
        folder = write_bake(
            bake(asset("CesiumMan"), BakeOptions(mode=mode, precision=precision)), root / f"sk-{mode}"
        )
        f = read_bake(folder)
        clip = f.meta["clips"][0]
        d, rate = clip["duration"], clip["rate"]
        cases = [
            {"clip": clip["name"], "t": t, "loop": loop}
            for t, loop in (
                (0.0, True),
                (2.5 / rate, True),
                (0.37 * d, True),
                (1.3 * d + 0.31 / rate, True),
                (1.3 * d, False),
            )
        ]
        instances = []
        for _ in range(5):
            m = np.eye(4)
            m[:3, 3] = rng.uniform(-5, 5, 3)
            instances.append(
                {
                    "clip": 0,
                    "start": float(rng.uniform(-2, 2)),
                    "speed": float(rng.uniform(0.5, 1.5)),
                    "loop": bool(rng.uniform() < 0.7),
                    "matrix": m.T.reshape(-1).tolist(),
                }
            )
        bone = f.meta["sockets"]["bones"][len(f.meta["bones"]) // 2]
        runs.append(
            {
                "id": mode,
                "url": f"/bakes/{folder.name}/",
                "interpolate": True,
                "bone": bone,
                "cases": cases,
                "points": POINTS,
                "offset": _offset().T.reshape(-1).tolist(),
                "instances": instances,
                "time": 1.7,
                "shipped": mode == "dqs",
            }
        )
        files[mode] = f
    result = _run(site, runs, tmp_path, "sockets", page="sockets.html")
    offset = _offset()
    pts = np.c_[np.array(POINTS), np.ones(len(POINTS))]
    for run, got in zip(runs, result["runs"], strict=True):
        f = files[run["id"]]
        diag = f.meta["accuracy"]["diagonal"]
        ci = f.clip_index(run["cases"][0]["clip"])
        gpu = np.frombuffer(base64.b64decode(got["gpu"]), np.float32).reshape(
            len(run["cases"]), len(POINTS), 3
        )
        for k, c in enumerate(run["cases"]):
            g = bone_transform(f, run["bone"], ci, c["t"], loop=c["loop"]).astype(np.float64)
            want = (g @ offset @ pts.T).T[:, :3]
            assert np.linalg.norm(gpu[k] - want, axis=1).max() / diag <= REL, (run["id"], c, "gpu")
            cpu = np.array(got["cpu"][k]).reshape(4, 4).T
            assert np.abs(cpu[:3, :3] - g[:3, :3]).max() <= REL * np.linalg.norm(g[:3, :3], axis=0).max(), (
                run["id"],
                c,
            )
            assert np.linalg.norm(cpu[:3, 3] - g[:3, 3]) / diag <= REL, (run["id"], c)
        for i, p in enumerate(run["instances"]):
            m = np.array(p["matrix"]).reshape(4, 4).T
            t = (run["time"] - p["start"]) * np.float32(p["speed"])
            want = m @ bone_transform(f, run["bone"], 0, t, loop=p["loop"]).astype(np.float64) @ offset
            ways = ["world", "worldBake"] + (["lodWorld"] if run["shipped"] else [])
            for way in ways:
                world = np.array(got[way][i]).reshape(4, 4).T
                scale = np.linalg.norm(want[:3, :3], axis=0).max()
                assert np.abs(world[:3, :3] - want[:3, :3]).max() <= REL * scale, (run["id"], way, i)
                assert np.linalg.norm(world[:3, 3] - want[:3, 3]) / diag <= REL, (run["id"], way, i)
        assert got["sharesCrowd"] and got["propCount"] == len(run["instances"]), got
        assert got["packaged"] == (not run["shipped"]), (run["id"], "which modules ran")
        if run["shipped"]:
            assert got["lodWorld"] is not None
    print(json.dumps({"runs": len(runs)}))
