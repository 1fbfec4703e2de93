"""verify measures a chunk of times at a time: the figures do not depend on the chunks, and the
memory it holds does not grow with vertices × times."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from rigs import axis_angle

from bonevat.bake import BakeOptions, bake
from bonevat.io.bake_reader import read_bake
from bonevat.io.gltf_builder import GltfBuilder
from bonevat.output import write_bake
from bonevat.verify import verify

#: Means are sums of non-negative float64 samples, pairwise within a chunk and exactly across
#: chunks: each within log2(n) + 1 rounding steps of the true mean (n ≤ 2**20 here), so two
#: chunkings agree within twice that, relative. Every other figure is an order statistic or a
#: maximum: equal.
MEAN_REL = 2 * 21 * np.finfo(np.float64).eps
#: The states are BLAS products (decode.skin_matrices_linear, the linear skinners) whose rounding may
#: depend on the product's width (a chunk's times): each coordinate of a state is a sum of 16
#: weighted terms bounded by the coordinates (≤ 4 scene units in blob_rig), so two chunkings give
#: states within 2 · 32 ulps of 4 of each other, in float32 for the decoded positions (S5, hence the
#: errors, the precision step and the normals) and float64 for the rest. In units of each figure:
#: scene units, mesh diagonals (≥ 1 here), degrees (a unit normal off by 64 eps32 rad), and for
#: velocity, two positions' differences divided by dt = 1/60.
PRODUCT_POS = 64 * float(np.finfo(np.float32).eps) * 4.0
PRODUCT_DEG = np.degrees(2 * 64 * float(np.finfo(np.float32).eps))
PRODUCT_VEL = 2 * PRODUCT_POS * 60.0


def _tolerance(path: str) -> float:
    key = path.rsplit(".", 1)[-1]
    if "velocity" in key:
        return PRODUCT_VEL
    if "deg" in key:
        return PRODUCT_DEG
    return PRODUCT_POS


def blob_rig(vertices: int, bones: int = 6, seconds: float = 2.0, meshes: int = 2) -> bytes:
    """A chain of ``bones`` joints along +y and ``meshes`` meshes of ``vertices`` vertices
    scattered along it, each bound to its 4 nearest joints, with normals; one clip 'sway' of
    ``seconds`` with LINEAR rotation keys every 0.1 s on every joint."""
    rng = np.random.default_rng(3)
    b = GltfBuilder()
    nodes, parent = [], None
    for i in range(bones):
        parent = b.node(f"j{i}", parent, translation=[0, 0 if i == 0 else 0.5, 0])
        nodes.append(parent)
    heights = 0.5 * np.arange(bones)
    for m in range(meshes):
        pos = np.stack(
            [
                rng.normal(0, 0.2, vertices),
                rng.uniform(0, heights[-1], vertices),
                rng.normal(0, 0.2, vertices),
            ],
            1,
        )
        near = np.argsort(np.abs(pos[:, 1:2] - heights[None]), axis=1)[:, :4]
        w = rng.dirichlet([4.0, 2.0, 1.0, 1.0], vertices)
        nrm = pos * [1, 0, 1]
        attrs = {
            "POSITION": b.accessor(pos, bounds=True),
            "NORMAL": b.accessor(nrm / np.linalg.norm(nrm, axis=1, keepdims=True)),
            "JOINTS_0": b.accessor(near, np.uint16),
            "WEIGHTS_0": b.accessor(w),
        }
        b.node(f"body{m}", mesh=b.mesh(f"body{m}", [{"attributes": attrs}]), skin=0)
    bind = np.repeat(np.eye(4)[None], bones, 0)
    bind[:, 1, 3] = heights
    b.skin(nodes, np.linalg.inv(bind))
    t = np.linspace(0.0, seconds, round(seconds * 10) + 1)
    axes = rng.normal(size=(bones, 3))
    b.animation(
        "sway",
        [
            (n, "rotation", "LINEAR", t, axis_angle(axes[i], 0.4 * np.sin(3 * t + i)))
            for i, n in enumerate(nodes)
        ],
    )
    return b.glb()


def _bake(tmp_path, name: str, glb: bytes):
    src = tmp_path / f"{name}.glb"
    src.write_bytes(glb)
    return write_bake(bake(src, BakeOptions()), tmp_path / name)


def _same_figures(a: dict, b: dict, path: str = "") -> None:
    assert type(a) is type(b), path
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            if k != "folder":
                _same_figures(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_figures(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and "mean" in path.rsplit(".", 1)[-1]:
        assert math.isclose(a, b, rel_tol=MEAN_REL, abs_tol=_tolerance(path)), (path, a, b)
    elif isinstance(a, float):
        assert abs(a - b) <= _tolerance(path), (path, a, b)
    else:
        assert a == b, (path, a, b)


def test_one_time_per_chunk_gives_the_figures_of_one_chunk_for_all(tmp_path):
    """The same figures whatever the chunks, within the products' rounding (PRODUCT_POS); the
    figures themselves are far larger, so the comparison has teeth."""
    out = _bake(tmp_path, "blob", blob_rig(300, seconds=1.5))
    small = verify(out, budget=1)  # one time per chunk
    whole = verify(out, budget=10**9)  # every time in one chunk
    _same_figures(small.to_dict(), whole.to_dict())
    assert whole.to_dict()["max_rel_error"] > 5 * PRODUCT_POS
    for cs, cw in zip(small.clips, whole.clips, strict=True):
        for ms, mw in zip(cs.meshes, cw.meshes, strict=True):
            for k in ("per_frame_rel", "per_vertex_rel", "errors_at_worst", "positions_at_worst"):
                np.testing.assert_allclose(getattr(ms, k), getattr(mw, k), rtol=0, atol=PRODUCT_POS)


#: The compiled chain (bonevat.verify_kernel) and the whole-mesh path compute S5 by the same
#: compiled decoder (bit for bit) and the float64 states in another order of their 16-term sums: within
#: 2 · 32 float64 ulps of 4 scene units of each other. Normal angles come from arccos of a cosine
#: within a few ulps of itself, which near 0° moves the angle by up to √(2 · 64 eps64) rad.
BLOCK_POS = 64 * float(np.finfo(np.float64).eps) * 4.0
BLOCK_DEG = float(np.degrees(np.sqrt(2 * 64 * np.finfo(np.float64).eps)))


def test_compiled_chain_gives_the_figures_of_the_whole_mesh_path(tmp_path, monkeypatch):
    """verify's lbs and matrix figures, measured by the compiled chain, against the whole-mesh
    states of _chain: two meshes with normals, weights that the top-4 step renormalises,
    frames (with the velocity pair) and midpoints; and an lbs bake with its root's motion extracted
    (S4, S5 and its normals moved by the curves in both paths)."""
    import bonevat.verify as verify_module
    from bonevat.verify_kernel import MeshChain

    class WholeMesh(MeshChain):
        linear = False

    for mode, root in (("lbs", "keep"), ("matrix", "keep"), ("lbs", "extract")):
        src = tmp_path / "blob.glb"
        src.write_bytes(blob_rig(300, seconds=1.0))
        out = write_bake(
            bake(src, BakeOptions(mode=mode, fps=30, root_motion=root)), tmp_path / f"{mode}-{root}"
        )
        assert (read_bake(out).meta.get("root_motion") or {}).get("mode", "keep") == root
        chain = verify(out)
        with monkeypatch.context() as m:
            m.setattr(verify_module, "MeshChain", WholeMesh)
            whole = verify(out)
        a, b = chain.to_dict(), whole.to_dict()
        assert a["max_rel_error"] > 1e6 * BLOCK_POS  # figures far above the bound: the test has teeth
        flat_a, flat_b = _floats(a), _floats(b)
        assert flat_a.keys() == flat_b.keys()
        for key, x in flat_a.items():
            tol = BLOCK_DEG if "deg" in key else 2 * BLOCK_POS * 60.0 if "velocity" in key else BLOCK_POS
            assert abs(x - flat_b[key]) <= tol * (1 + 2 * 21 * abs(x) if "mean" in key else 1), (mode, key)
        for cs, cw in zip(chain.clips, whole.clips, strict=True):
            for ms, mw in zip(cs.meshes, cw.meshes, strict=True):
                where = [[(w["vertex"], w["time"]) for w in m.worst] for m in (ms, mw)]
                assert where[0] == where[1]
                assert ms.worst_time == mw.worst_time
                np.testing.assert_array_equal(ms.positions_at_worst, mw.positions_at_worst)
                for k in ("per_frame_rel", "per_vertex_rel", "errors_at_worst"):
                    np.testing.assert_allclose(getattr(ms, k), getattr(mw, k), rtol=0, atol=BLOCK_POS)


def _floats(d, path: str = "") -> dict:
    """Every float of a report's dict by its path (the folder left out)."""
    if isinstance(d, dict):
        return {k2: v for k, x in d.items() if k != "folder" for k2, v in _floats(x, f"{path}.{k}").items()}
    if isinstance(d, list):
        return {k2: v for i, x in enumerate(d) for k2, v in _floats(x, f"{path}[{i}]").items()}
    return {path: d} if isinstance(d, float) else {}


def _peak_bytes(folder, budget: int) -> int:
    tracemalloc.start()
    try:
        verify(folder, midpoints=False, budget=budget)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("vertices", [1000])
def test_held_memory_grows_with_bones_times_frames_not_vertices_times_frames(tmp_path, vertices):
    """The same character with a 4× longer clip, measured with the same chunks (4 frames of every
    mesh's vertices): what verify allocates at its peak (numpy reports to tracemalloc) may grow
    with the frames only by what bones × frames and the exact p99's largest 1% of the samples need,
    far below one float64 per vertex-frame, which holding any per-vertex array over all the
    frames would cost."""
    short, long_ = (_bake(tmp_path, f"blob{s}", blob_rig(vertices, seconds=s)) for s in (2.0, 8.0))
    budget = 4 * vertices
    grown = _peak_bytes(long_, budget) - _peak_bytes(short, budget)
    added_frames = round(8.0 * 30) - round(2.0 * 30)
    vertex_frames = 2 * vertices * added_frames  # two meshes
    assert grown < 8 * vertex_frames, (grown, 8 * vertex_frames)


def test_midpoints_are_reported_against_the_character_diagonal_too(tmp_path, capsys):
    """Between-frames figures relative to each mesh's diagonal and to the character's (the scene
    diagonal the bake records): the same errors over another length, in --json and the text."""
    import json

    from bonevat.cli import _blas_threads, main
    from bonevat.io.bake_reader import read_bake

    out = _bake(tmp_path, "blob", blob_rig(200, seconds=1.0))
    scene = read_bake(out).meta["accuracy"]["diagonal"]
    with _blas_threads():  # as the command runs it: another BLAS thread count sums in another order
        report = verify(out)
    d = report.to_dict()
    assert d["scene_diagonal"] == scene
    mids = []
    for clip in report.clips:
        for m in clip.meshes:
            f = m.midpoints
            assert f.max_scene_rel == f.max_error / scene and f.p99_scene_rel == f.p99_error / scene
            assert math.isclose(f.max_rel_error * m.diagonal / scene, f.max_scene_rel, rel_tol=1e-12)
            mids.append(f.max_scene_rel)
    assert d["midpoints"]["max_scene_rel"] == max(mids) > 0.0
    assert main(["verify", str(out), "--json"]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["clips"][0]["midpoints"]["max_scene_rel"] == max(mids)
    main(["verify", str(out)])
    text = capsys.readouterr().out
    assert f"max {max(mids):.2e}, p99" in text and "of the character's" in text and "mid scene" in text
