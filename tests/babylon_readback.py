"""Babylon.js's own baked vertex animation on a glTF character, its skinned positions read back from
Chromium (tests/browser/babylon_vat.js), and the rig's own positions at the same times
(:func:`bonevat.reference.blender.spec_positions`, the glTF spec in float64): for
tests/test_babylon_vat.py and bench/bench_babylon.py."""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import numpy as np

from bonevat.io.gltf_reader import read_gltf
from bonevat.reference.blender import reference_meshes, spec_positions
from bonevat.web import web_dir
from bonevat.web.browser import run_page
from bonevat.web.server import StaticServer

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "tests" / "browser"


@dataclass
class Readback:
    """What the page measured: Babylon's texture and, per case, one (V, 3) array per mesh."""

    rows: list[dict]
    bytes: int
    width: int
    height: int
    bones: int
    meshes: list[dict]
    positions: list[list[np.ndarray]]
    console: list[dict]


def babylon_clips(meta: dict, rates: dict[str, float] | None = None) -> list[dict]:
    """The bake's clips as the page bakes them: each at the bake's rate and frame count (or at
    ``rates[name]`` fps, frames covering the same duration)."""
    out = []
    for index, c in enumerate(meta["clips"]):
        rate, frames = c["rate"], c["frames"]
        if rates and c["name"] in rates and c["duration"] > 0:
            rate = rates[c["name"]]
            frames = int(np.floor(c["duration"] * rate + 1e-6)) + 1
        out.append({"name": c["name"], "index": index, "rate": rate, "frames": frames})
    return out


def read_babylon(
    glb: Path, clips: list[dict], cases: list[tuple[int, float]], half: bool = False, timeout_s: float = 600
) -> Readback:
    routes = {"/": PAGE, "/babylon/": web_dir() / "babylon", "/asset/": glb.parent}
    with StaticServer(routes) as server:
        q = f"glb=/asset/{quote(glb.name)}&clips={quote(json.dumps(clips))}&cases={quote(json.dumps(cases))}"
        out = run_page(f"{server.url}babylon_vat.html?{q}&half={int(half)}", root=ROOT, timeout_s=timeout_s)
    result = out["result"] or {}
    if out["errors"] or "error" in result:
        raise RuntimeError(f"babylon readback: {out['errors'] or result['error']}")
    positions = [
        [np.frombuffer(base64.b64decode(b), dtype=np.float32).reshape(-1, 3) for b in case]
        for case in result["positions"]
    ]
    keep = ("rows", "bytes", "width", "height", "bones", "meshes")
    return Readback(**{k: result[k] for k in keep}, positions=positions, console=out["console"])


class Rig:
    """The source's skinned positions by the glTF spec, in the order of Babylon's meshes."""

    def __init__(self, glb: Path, babylon_meshes: list[dict]):
        self.scene = read_gltf(glb)
        by_name = {self.scene.nodes[n].name: n for n in reference_meshes(self.scene)}
        order = list(by_name.values())
        self.nodes = [by_name.get(m["name"], order[i]) for i, m in enumerate(babylon_meshes)]

    def positions(self, clip_index: int, times: np.ndarray) -> list[np.ndarray]:
        """(T, V, 3) per mesh at clip-relative ``times`` (s)."""
        clip = self.scene.clips[clip_index]
        t = clip.start + np.asarray(times, dtype=np.float64)
        return [spec_positions(self.scene, node, clip, t) for node in self.nodes]

    def diagonals(self) -> list[float]:
        """Each mesh's rest-pose diagonal (the bake's and verify's unit of relative error)."""
        out = []
        for node in self.nodes:
            p = spec_positions(self.scene, node, None, np.zeros(1))[0]
            out.append(float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))))
        return out
